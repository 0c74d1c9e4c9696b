"""Bare zenoh ping-pong between two processes: the transport baseline of the realtime loop.

Two fresh interpreters (spawned with ``sys.executable``, never forked) are zenoh peers over
tcp/127.0.0.1 (multicast scouting off; the "controller" listens on a free port, the "device"
connects). The device puts a 56-byte ping on one key, paced at ``--rate`` Hz on absolute
deadlines (``t0 + k / rate``; ``--rate 0``: back to back, the lockstep baseline); the
controller answers each ping on another key, and the device records the round trip. Both
publish with CongestionControl.BLOCK and Priority.REAL_TIME and read with a RingChannel and a
blocking ``recv()``: the lab loop's path with none of its work. The lab's state->command
latency is this round trip plus what the lab adds, so its ratio to this one is the lab's cost.

Prints round trips, p50/p99/max (us), the fraction over 0.8 ms, round trips/s and each
process's CPU share of one core over the measured run (its CPU time, all threads).

``--auth`` measures what authentication costs per sample instead: the sessions as lab opens
them (``lab.bus.session.zenoh_config``, peers, gossip, timestamps), with user/password
authentication and the rig's access policy against the same without both, interleaved
``--repeats`` times, and prints each one's round trip and the ratio of their medians.

    python bench/pingpong.py [--seconds 5] [--rate 1000] [--loop-cpus 1] [--json]
    python bench/pingpong.py --auth [--repeats 3] [--seconds 5] [--loop-cpus 1]

``measure(seconds, rate, loop_cpus)`` returns the same figures as a dict.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

PING = struct.Struct("<Bxxxxxxxq40x")  # phase, sequence number: 56 bytes
WARM, MEASURE, STOP = 0, 1, 2
WARMUP_ROUND_TRIPS = 200
OVER_NS = 800_000  # the lab's command deadline, 0.8 ms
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


def _session(port: int, listen: bool, credentials: str | None = None, auth: bool = False):
    """A bare zenoh peer, or (``credentials`` given) one as lab opens it, authenticated or not."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{port}"
    if credentials is None:
        endpoints = {"listen" if listen else "connect": {"endpoints": [endpoint]}}
        conf = {"mode": "peer", "scouting": {"multicast": {"enabled": False}}, **endpoints}
        if not listen:  # a peer's default listener is tcp/[::]:0, every interface
            conf["listen"] = {"endpoints": ["tcp/127.0.0.1:0"]}
    else:
        from lab.bus import BusConfig, TlsConfig, zenoh_config
        from lab.bus.credentials import load

        listen_at = (endpoint,) if listen else ("tcp/127.0.0.1:0",)
        cfg = BusConfig(
            "bench",
            listen_at,
            () if listen else (endpoint,),
            credentials,
            "auto",
            TlsConfig("", "", ""),
        )
        conf = zenoh_config(cfg, load(credentials, "bench"))
        if not auth:
            del conf["transport"], conf["access_control"]
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def _publisher(session, key: str):
    import zenoh

    return session.declare_publisher(
        key, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME
    )


def _wait_matching(pub) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not pub.matching_status.matching:  # a MatchingStatus, not the bool the stub says
        if time.monotonic() > deadline:
            sys.exit("pingpong: the other process never subscribed")
        time.sleep(0.005)


def _controller(port: int, credentials: str | None, auth: bool) -> dict:
    import zenoh

    with _session(port, True, credentials, auth) as session:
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
    return {"cpu_share": (cpu - cpu0) / (wall - wall0) if cpu0 is not None else None}


def _device(port: int, seconds: float, rate: float, credentials: str | None, auth: bool) -> dict:
    import zenoh

    period = round(1e9 / rate) if rate > 0 else 0
    with _session(port, False, credentials, auth) as session:
        sub = session.declare_subscriber(KEY_PONG, zenoh.handlers.RingChannel(1))
        pub = _publisher(session, KEY_PING)
        _wait_matching(pub)
        rtts: list[int] = []
        k = -WARMUP_ROUND_TRIPS
        t0 = time.monotonic_ns() + WARMUP_ROUND_TRIPS * period
        t_end = None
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
                sys.exit(f"pingpong: pong {PING.unpack(pong)[1]} answered ping {k}")
            k += 1
        cpu, wall = time.process_time_ns(), time.monotonic_ns()
        pub.put(PING.pack(STOP, k))
        sub.recv()
        sub.undeclare()
        pub.undeclare()
    return {"rtt_ns": rtts, "wall_ns": wall - wall0, "cpu_share": (cpu - cpu0) / (wall - wall0)}


def measure(
    seconds: float,
    rate: float = 1000.0,
    loop_cpus: list[int] | None = None,
    credentials: str | None = None,
    auth: bool = False,
) -> dict:
    """Run the ping-pong for ``seconds`` (after a warm-up) and return its figures; with a
    ``credentials`` file, between sessions as lab opens them (``auth``: authenticated)."""
    import numpy as np

    port = free_port()
    argv = [sys.executable, str(Path(__file__).resolve()), "--port", str(port)]
    if loop_cpus:
        argv += ["--loop-cpus", ",".join(map(str, loop_cpus))]
    if credentials is not None:
        argv += ["--credentials", credentials, *(["--authenticated"] if auth else [])]
    roles = {"controller": [], "device": ["--seconds", str(seconds), "--rate", str(rate)]}
    procs = {}
    try:
        for role, extra in roles.items():
            procs[role] = subprocess.Popen(
                [*argv, "--role", role, *extra], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE
            )
        timeout = seconds + 2 * READY_TIMEOUT_S + 10
        outs = {}
        for role in ("device", "controller"):
            stdout, _ = procs[role].communicate(timeout=timeout)
            if procs[role].returncode != 0:
                raise RuntimeError(f"pingpong {role} exited with {procs[role].returncode}")
            outs[role] = json.loads(stdout)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    rtt = np.asarray(outs["device"]["rtt_ns"], dtype=np.float64)
    n = len(rtt)
    return {
        "rate_hz": rate,
        "seconds": seconds,
        "loop_cpus": loop_cpus,
        "round_trips": n,
        "p50_us": float(np.percentile(rtt, 50)) / 1e3 if n else None,
        "p99_us": float(np.percentile(rtt, 99)) / 1e3 if n else None,
        "max_us": float(rtt.max()) / 1e3 if n else None,
        "over_0p8ms": float((rtt > OVER_NS).mean()) if n else None,
        "round_trips_per_s": n / (outs["device"]["wall_ns"] / 1e9),
        "cpu_share": {role: out["cpu_share"] for role, out in outs.items()},
    }


def compare_auth(seconds: float, rate: float, loop_cpus: list[int] | None, repeats: int) -> dict:
    """Lab's sessions without and with authentication, interleaved ``repeats`` times."""
    import statistics
    import tempfile

    with tempfile.TemporaryDirectory() as home:
        path = Path(home) / "credentials"
        path.write_text(f"bench:{secrets.token_urlsafe(32)}\n")
        path.chmod(0o600)
        runs: dict[str, list[dict]] = {"open": [], "authenticated": []}
        for _ in range(repeats):
            for name in runs:
                runs[name].append(measure(seconds, rate, loop_cpus, str(path), name != "open"))
    median = {
        name: {k: statistics.median(r[k] for r in rs) for k in ("p50_us", "p99_us")}
        for name, rs in runs.items()
    }
    ratio = {k: median["authenticated"][k] / median["open"][k] for k in ("p50_us", "p99_us")}
    return {"runs": runs, "median": median, "ratio": ratio}


def cpu_list(text: str | None) -> list[int] | None:
    """``"0,1"`` -> [0, 1]; empty or None -> None (no pinning)."""
    cpus = [int(c) for c in (text or "").split(",") if c.strip()]
    return cpus or None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="measured s, after warm-up")
    parser.add_argument("--rate", type=float, default=1000.0, help="pings/s; 0: back to back")
    parser.add_argument("--loop-cpus", default=None, help="pin both processes here, e.g. 1")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--auth", action="store_true", help="authenticated against open, A/B")
    parser.add_argument("--repeats", type=int, default=3, help="--auth: runs of each")
    parser.add_argument("--role", choices=("device", "controller"), help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--credentials", help=argparse.SUPPRESS)
    parser.add_argument("--authenticated", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    cpus = cpu_list(args.loop_cpus)
    if args.role is not None:  # a child: pin before zenoh starts its threads
        if cpus:
            os.sched_setaffinity(0, cpus)
        keys = (args.credentials, args.authenticated)
        out = (
            _controller(args.port, *keys)
            if args.role == "controller"
            else _device(args.port, args.seconds, args.rate, *keys)
        )
        sys.stdout.write(json.dumps(out) + "\n")
        return
    if args.auth:
        ab = compare_auth(args.seconds, args.rate, cpus, args.repeats)
        if args.json:
            sys.stdout.write(json.dumps(ab) + "\n")
            return
        for name, runs in ab["runs"].items():
            trips = ", ".join(f"{r['p50_us']:.0f}/{r['p99_us']:.0f}" for r in runs)
            print(f"{name:>13}: round trip p50/p99 us {trips}")
        print(
            f"authenticated / open, medians: p50 {ab['ratio']['p50_us']:.2f}x, "
            f"p99 {ab['ratio']['p99_us']:.2f}x"
        )
        return
    r = measure(args.seconds, args.rate, cpus)
    if args.json:
        sys.stdout.write(json.dumps(r) + "\n")
        return
    pace = f"{args.rate:g} Hz" if args.rate > 0 else "back to back"
    print(
        f"zenoh ping-pong, 56 B, {pace}, {args.seconds:g} s, "
        f"CPUs {cpus or 'not pinned'}: {r['round_trips']} round trips, "
        f"{r['round_trips_per_s']:.0f}/s"
    )
    if r["round_trips"]:
        print(
            f"round trip p50 {r['p50_us']:.0f} us, p99 {r['p99_us']:.0f} us, "
            f"max {r['max_us']:.0f} us; {100 * r['over_0p8ms']:.2f} % over 0.8 ms"
        )
    print(
        "CPU share of one core: "
        + ", ".join(
            f"{role} {100 * s:.0f} %" for role, s in r["cpu_share"].items() if s is not None
        )
    )


if __name__ == "__main__":
    main()
