"""The bare zenoh ping-pong, the transport limit of the loop (``lab latency``, bench/).

Two zenoh peers over tcp/127.0.0.1 (multicast scouting off): the "controller" listens and
answers each ping on another key; the "device" connects and puts a 56-byte ping every
1/rate s on absolute deadlines (rate 0: back to back), recording each round trip (ns). Both
publish with CongestionControl.BLOCK and Priority.REAL_TIME and read with a RingChannel and a
blocking ``recv()``: the loop's path with none of its work. With a credentials file the
sessions are those lab opens (``lab.bus.session.zenoh_config``), authenticated or not; with
``lowlatency``, over zenoh's lowlatency links, as lab's are by default (``[bus] lowlatency``).
"""

from __future__ import annotations

import json
import socket
import struct
import sys
import time
from typing import Any

import zenoh

PING = struct.Struct("<Bxxxxxxxq40x")  # phase, sequence number: 56 bytes
WARM, MEASURE, STOP = 0, 1, 2
WARMUP_ROUND_TRIPS = 200
KEY_PING, KEY_PONG = "bench/pingpong/ping", "bench/pingpong/pong"
READY_TIMEOUT_S = 20.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing uses now, nor the next one (a lab hub's viewers
    listen there)."""
    while True:
        with socket.socket() as s, socket.socket() as after:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
            try:
                after.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
            return port


def _session(port: int, listen: bool, credentials: str | None, auth: bool, lowlatency: bool) -> Any:
    """A bare zenoh peer, or (``credentials`` given) one as lab opens it, authenticated or not."""
    endpoint = f"tcp/127.0.0.1:{port}"
    if credentials is None:
        endpoints = {"listen" if listen else "connect": {"endpoints": [endpoint]}}
        conf: dict[str, Any] = {"mode": "peer", "scouting": {"multicast": {"enabled": False}}}
        conf |= endpoints
        if not listen:  # a peer's default listener is tcp/[::]:0, every interface
            conf["listen"] = {"endpoints": ["tcp/127.0.0.1:0"]}
        if lowlatency:
            from lab.bus.session import LOWLATENCY

            conf["transport"] = {"unicast": LOWLATENCY}
    else:
        from lab.bus import BusConfig, TlsConfig, zenoh_config
        from lab.bus.credentials import load

        listen_at = (endpoint,) if listen else ("tcp/127.0.0.1:0",)
        connect = () if listen else (endpoint,)
        no_tls = TlsConfig("", "", "")
        cfg = BusConfig("bench", listen_at, connect, credentials, "auto", no_tls, lowlatency)
        conf = zenoh_config(cfg, load(credentials, "bench"))
        if not auth:
            del conf["transport"]["auth"], conf["access_control"]
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def _publisher(session: Any, key: str) -> Any:
    return session.declare_publisher(
        key, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME
    )


def _wait_matching(pub: Any) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not pub.matching_status.matching:
        if time.monotonic() > deadline:
            sys.exit("latency: the other process never subscribed")
        time.sleep(0.005)


def controller(
    port: int, credentials: str | None, auth: bool, lowlatency: bool = False
) -> dict[str, Any]:
    with _session(port, True, credentials, auth, lowlatency) as session:
        pub = _publisher(session, KEY_PONG)
        _wait_matching(pub)  # the device reads pongs before we take pings
        sub = session.declare_subscriber(KEY_PING, zenoh.handlers.RingChannel(1))
        cpu0 = wall0 = None
        while True:
            ping = sub.recv().payload.to_bytes()
            if ping[0] == MEASURE and cpu0 is None:
                cpu0, wall0 = time.process_time_ns(), time.monotonic_ns()
            pub.put(ping)
            if ping[0] == STOP:  # answered too: the device closes only once we have it
                break
        cpu, wall = time.process_time_ns(), time.monotonic_ns()
        sub.undeclare()
        pub.undeclare()
    return {"cpu_share": (cpu - cpu0) / (wall - wall0) if cpu0 is not None and wall0 else None}


def device(
    port: int,
    seconds: float,
    rate: float,
    credentials: str | None,
    auth: bool,
    lowlatency: bool = False,
) -> dict[str, Any]:
    period = round(1e9 / rate) if rate > 0 else 0
    with _session(port, False, credentials, auth, lowlatency) as session:
        sub = session.declare_subscriber(KEY_PONG, zenoh.handlers.RingChannel(1))
        pub = _publisher(session, KEY_PING)
        _wait_matching(pub)
        rtts: list[int] = []
        k = -WARMUP_ROUND_TRIPS
        t0 = time.monotonic_ns() + WARMUP_ROUND_TRIPS * period
        t_end = cpu0 = wall0 = None
        while True:
            if k == 0:  # re-anchor the deadlines after the warm-up
                cpu0, t0 = time.process_time_ns(), time.monotonic_ns()
                wall0, t_end = t0, t0 + int(seconds * 1e9)
            if period and (pause := t0 + k * period - time.monotonic_ns()) > 0:
                time.sleep(pause / 1e9)
            sent = time.monotonic_ns()
            if t_end is not None and sent >= t_end:
                break
            pub.put(PING.pack(MEASURE if k >= 0 else WARM, k))
            pong = sub.recv().payload.to_bytes()
            if k >= 0:
                rtts.append(time.monotonic_ns() - sent)
            if PING.unpack(pong)[1] != k:
                sys.exit(f"latency: pong {PING.unpack(pong)[1]} answered ping {k}")
            k += 1
        cpu, wall = time.process_time_ns(), time.monotonic_ns()
        pub.put(PING.pack(STOP, k))
        sub.recv()
        sub.undeclare()
        pub.undeclare()
    assert cpu0 is not None and wall0 is not None
    return {"rtt_ns": rtts, "wall_ns": wall - wall0, "cpu_share": (cpu - cpu0) / (wall - wall0)}
