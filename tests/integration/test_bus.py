"""lab.bus over real zenoh sessions on loopback: delivery, liveliness, schemas, errors,
authentication, the access policy and the viewers' relay.

Waits are on events with timeouts, never sleeps. Absence (a denied write) is checked
behind a fence: once a later, allowed message on the same link has been answered, the
denied one would have arrived had it passed.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import struct
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
import zenoh

from lab.bus import (
    BusConfig,
    Fifo,
    Flow,
    Latest,
    Presence,
    Publisher,
    Relay,
    Tap,
    TlsConfig,
    alive,
    credentials,
    declare_alive,
    fetch_schemas,
    joiner,
    open_session,
    override,
    serve_schemas,
    viewer_endpoints,
    watcher,
    with_rig,
    zenoh_config,
)
from lab.config import build
from lab.core.messages import Schema, rig_key
from lab.errors import BusError, ConfigError

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from conftest import Children, OpenBus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

CDR = "application/cdr"
WAIT = 10.0  # s: generous upper bound for anything that should take milliseconds
NO_TLS = TlsConfig("", "", "")

CHILD_PUBLISHER = """
import sys
from lab.bus import BusConfig, Flow, Publisher, TlsConfig, joiner, open_session
from lab.core.messages import rig_key
rig, hub, keys, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
cfg = joiner(BusConfig(rig, (hub,), (), keys, "auto", TlsConfig("", "", "")))
state = rig_key(rig, "rig/state")
with open_session(cfg) as session, Publisher(session, state, Flow.LOOP, "application/cdr") as pub:
    if not pub.wait_matched(10.0):
        sys.exit("no subscriber matched")
    for i in range(n):
        pub.put(i.to_bytes(8, "little") * 4, seq=i)
    print("sent", flush=True)
    sys.stdin.read()  # stay until the parent closes stdin
"""

CHILD_ALIVE = """
import sys
from lab.bus import BusConfig, TlsConfig, declare_alive, joiner, open_session
rig, hub, keys = sys.argv[1], sys.argv[2], sys.argv[3]
cfg = joiner(BusConfig(rig, (hub,), (), keys, "auto", TlsConfig("", "", "")))
with open_session(cfg) as session, declare_alive(session, rig, "device"):
    print("alive", flush=True)
    sys.stdin.read()
"""


def payload(i: int) -> bytes:
    return i.to_bytes(8, "little") * 4


def test_fifo_receives_a_burst_without_loss_in_order(hub: BusConfig, sessions: OpenBus) -> None:
    a, b = sessions(hub), sessions(joiner(hub))
    n = 5000
    with (
        Fifo(b, rig_key(hub.rig, "**")) as fifo,
        Publisher(a, rig_key(hub.rig, "rig/state"), Flow.LOOP, CDR) as pub,
    ):
        assert pub.wait_matched(WAIT)
        for i in range(n):
            pub.put(payload(i), seq=i)
        got = [fifo.get(WAIT) for _ in range(n)]
        assert fifo.get(0) is None
    assert all(r is not None for r in got)
    assert [r.seq for r in got if r] == list(range(n))
    assert all(
        r.payload == payload(r.seq) and r.key == rig_key(hub.rig, "rig/state")
        for r in got
        if r and r.seq is not None
    )
    first = got[0]
    assert first is not None and first.sent_ns is not None
    assert abs(first.received_ns - first.sent_ns) < 5e9  # both UNIX-epoch ns on one clock


def test_a_block_arrives_as_its_samples_at_every_subscriber(
    hub: BusConfig, sessions: OpenBus
) -> None:
    a, b = sessions(hub), sessions(joiner(hub))
    key = rig_key(hub.rig, "rig/truth")
    with (
        Fifo(b, rig_key(hub.rig, "**")) as fifo,
        Tap(b, key) as tap,
        Latest(b, key) as latest,
        Publisher(a, key, Flow.TELEMETRY, CDR, block=20) as pub,
        Publisher(a, rig_key(hub.rig, "fence"), Flow.TELEMETRY, CDR) as fence_pub,
    ):
        assert pub.wait_matched(WAIT) and fence_pub.wait_matched(WAIT)
        before = time.time_ns()
        for i in range(50):  # two whole blocks; ten samples wait for a flush
            pub.put(payload(i) * (i % 3 + 1), seq=i)
        fence_pub.put(b"")  # same link and priority: arrives after both blocks
        got = [fifo.get(WAIT) for _ in range(41)]
        assert got[-1] is not None and got[-1].key == rig_key(hub.rig, "fence")
        newest = latest.poll()
        assert newest is not None and newest.seq == 39
        pub.close()  # flushes the ten
        rest = [fifo.get(WAIT) for _ in range(10)]
        assert fifo.get(0) is None
        taken, deadline = tap.take(), time.monotonic() + WAIT
        while len(taken) < 50 and time.monotonic() < deadline:  # zenoh queued them with the rest
            taken += tap.take()
    samples = [r for r in got[:-1] + rest if r is not None]
    assert [r.seq for r in samples] == list(range(50)) == [r.seq for r in taken]
    assert all(r.payload == payload(r.seq) * (r.seq % 3 + 1) for r in samples if r.seq is not None)
    stamps = [r.sent_ns for r in samples if r.sent_ns is not None]
    assert len(stamps) == 50 and stamps == sorted(stamps) and before <= stamps[0]


def test_a_cut_block_gives_the_samples_it_holds_whole(hub: BusConfig, sessions: OpenBus) -> None:
    a, b = sessions(hub), sessions(joiner(hub))
    key = rig_key(hub.rig, "rig/truth")
    whole = struct.pack("<QQI", 7, 1, 3) + b"abc"
    with Fifo(b, key) as fifo, Publisher(a, key, Flow.TELEMETRY, CDR) as pub:
        assert pub.wait_matched(WAIT)
        pub._pub.put(whole + struct.pack("<QQI", 8, 1, 99) + b"de", attachment=b"\x00block")
        pub.put(b"after", seq=9)
        first, after = fifo.get(WAIT), fifo.get(WAIT)
    assert first is not None and (first.seq, first.payload) == (7, b"abc")
    assert after is not None and (after.seq, after.payload) == (9, b"after")


def test_latest_in_lockstep_round_trips_loses_nothing(hub: BusConfig, sessions: OpenBus) -> None:
    device, controller = sessions(hub), sessions(joiner(hub))
    state_key, command_key = rig_key(hub.rig, "rig/state"), rig_key(hub.rig, "controller/command")
    with (
        Latest(controller, state_key) as states,
        Latest(device, command_key) as commands,
        Publisher(device, state_key, Flow.LOOP, CDR) as state_pub,
        Publisher(controller, command_key, Flow.LOOP, CDR) as command_pub,
    ):
        assert state_pub.wait_matched(WAIT) and command_pub.wait_matched(WAIT)
        for k in range(2000):
            state_pub.put(payload(k), seq=k)
            state = states.get(WAIT)
            assert state is not None and state.seq == k
            command_pub.put(state.payload[::-1], seq=k)
            command = commands.get(WAIT)
            assert command is not None and command.seq == k and command.payload == payload(k)[::-1]
        assert states.poll() is None and commands.poll() is None


def test_latest_keeps_only_the_newest(hub: BusConfig, sessions: OpenBus) -> None:
    a, b = sessions(hub), sessions(joiner(hub))
    with (
        Latest(b, rig_key(hub.rig, "rig/state")) as latest,
        Fifo(b, rig_key(hub.rig, "fence")) as fence,
        Publisher(a, rig_key(hub.rig, "rig/state"), Flow.LOOP, CDR) as pub,
        Publisher(a, rig_key(hub.rig, "fence"), Flow.LOOP, CDR) as fence_pub,
    ):
        assert pub.wait_matched(WAIT) and fence_pub.wait_matched(WAIT)
        for i in range(100):
            pub.put(payload(i), seq=i)
        fence_pub.put(b"")  # same link and priority: arrives after all 100
        assert fence.get(WAIT) is not None
        newest = latest.poll()
        assert newest is not None and newest.seq == 99 and newest.payload == payload(99)
        assert latest.poll() is None
        pub.put(payload(100), seq=100)
        newest = latest.get(WAIT)
        assert newest is not None and newest.seq == 100


def test_latest_get_times_out_and_stale_wakes_do_not_end_later_gets(
    hub: BusConfig, sessions: OpenBus
) -> None:
    a, b = sessions(hub), sessions(joiner(hub))
    with (
        Latest(b, rig_key(hub.rig, "controller/command")) as latest,
        Fifo(b, rig_key(hub.rig, "**")) as everything,  # must not see the wake samples
        Publisher(a, rig_key(hub.rig, "controller/command"), Flow.LOOP, CDR) as pub,
    ):
        for _ in range(20):
            started = time.monotonic()
            assert latest.get(0.005) is None
            assert time.monotonic() - started >= 0.005
        assert pub.wait_matched(WAIT)
        pub.put(b"", seq=10_000)
        assert latest.get(WAIT) is not None  # the watchdog now sleeps towards a 10 s deadline
        started = time.monotonic()
        assert latest.get(0.01) is None  # a shorter timeout is still honoured
        assert 0.01 <= time.monotonic() - started < WAIT / 2
        for k in range(200):  # short timeouts racing real samples
            pub.put(payload(k), seq=k)
            got = latest.get(WAIT if k % 2 else 0.0001)
            if got is None:
                got = latest.get(WAIT)
            assert got is not None and got.seq == k
        seqs = [r.seq for r in (everything.get(WAIT) for _ in range(201)) if r is not None]
        assert seqs == [10_000, *range(200)]
        period, tick = 0.002, time.monotonic()  # the device's pattern: a deadline a period
        for _ in range(50):  # none comes: each get ends at its deadline, foretold or not
            tick += period
            assert latest.get(max(tick - time.monotonic(), 0.0)) is None
            assert time.monotonic() >= tick
        pub.put(payload(7), seq=7)
        got = latest.get(WAIT)  # and a sample after them is not lost to a stale wake
        assert got is not None and got.seq == 7 and everything.get(WAIT) is not None
        assert everything.get(0) is None
    with pytest.raises(ValueError, match="one key"):
        Latest(b, rig_key(hub.rig, "rig/*"))


def test_liveliness_appears_and_vanishes(hub: BusConfig, sessions: OpenBus) -> None:
    watcher, daemon = sessions(hub), sessions(joiner(hub))
    early = declare_alive(daemon, hub.rig, "recorder")  # before the watcher: seen through history
    with Presence(watcher, hub.rig) as presence:
        assert presence.wait_alive({"recorder"}, WAIT) == frozenset()
        with declare_alive(daemon, hub.rig, "controller"):
            assert presence.wait_alive({"recorder", "controller"}, WAIT) == frozenset()
            assert alive(watcher, hub.rig, WAIT) == {"recorder", "controller"}
        assert presence.wait_gone({"controller"}, WAIT) == frozenset()
        assert presence.alive == {"recorder"}
        assert presence.wait_alive({"device"}, 0.05) == {"device"}  # a timeout names the missing
        early.undeclare()
        assert presence.wait_gone({"recorder"}, WAIT) == frozenset()
    with pytest.raises(ValueError, match="daemon name"):
        declare_alive(daemon, hub.rig, "a/b")


def test_schemas_round_trip_from_several_servers(hub: BusConfig, sessions: OpenBus) -> None:
    client, device, controller = sessions(hub), sessions(joiner(hub)), sessions(joiner(hub))
    state = Schema("lab_msgs/msg/RigState", "ros2msg", b"builtin_interfaces/Time stamp\n", "cdr")
    event = Schema("lab_msgs/msg/Event", "jsonschema", b'{"type": "object"}', "json")
    command = Schema("lab_msgs/msg/Command", "ros2msg", b"float64[2] duty\n", "cdr")
    with (
        serve_schemas(device, hub.rig, {"rig/state": state, "events": event}),
        serve_schemas(controller, hub.rig, {"controller/command": command}),
        declare_alive(device, hub.rig, "device"),  # after the queryable: alive means it is known
        declare_alive(controller, hub.rig, "controller"),
        Presence(client, hub.rig) as presence,
    ):
        assert presence.wait_alive({"device", "controller"}, WAIT) == frozenset()
        assert fetch_schemas(client, hub.rig, WAIT) == {
            "rig/state": state,
            "events": event,
            "controller/command": command,
        }
    assert fetch_schemas(client, hub.rig, 0.5) == {}


@pytest.mark.parametrize(
    ("listen", "connect", "message"),
    [
        (["tcp/127.0.0.1"], None, "expected host:port"),
        (["nonsense"], None, "expected <protocol>/<address>"),
        (["tcp/127.0.0.1:70000"], None, "port must be in 0..65535"),
        (None, ["tcp/127.0.0.1:0"], "port must be in 1..65535"),
        (
            ["foo/bar"],
            None,
            "cannot open the zenoh session: Unicast not supported for foo protocol",
        ),
        (
            ["tcp/192.0.2.254:7448"],
            None,
            "cannot listen on tcp/192.0.2.254:7448: cannot assign requested address",
        ),
    ],
)
def test_bad_endpoint_is_a_one_line_bus_error(
    hub: BusConfig, listen: list[str] | None, connect: list[str] | None, message: str
) -> None:
    with pytest.raises(BusError) as info:
        open_session(hub, listen=listen, connect=connect).close()
    assert (
        message in str(info.value) and "\n" not in str(info.value) and ".rs:" not in str(info.value)
    )


def test_port_in_use_is_a_one_line_bus_error(hub: BusConfig) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        with pytest.raises(
            BusError, match=f"^cannot listen on {endpoint}: address already in use"
        ) as info:
            open_session(hub, listen=[endpoint]).close()
    assert "\n" not in str(info.value)
    assert str(info.value).endswith(  # what a user can type, no internal name
        f"(another lab hub on this port? give another --listen, or join its run:"
        f" lab daemon NAME --listen {endpoint})"
    )


def test_bad_endpoint_in_config_file_is_a_config_error() -> None:
    table = {"rig": "r", "listen": ["tcp/localhost"], "connect": [], "credentials": ""}
    table |= {"viewers": "auto", "tls": {"ca": "", "certificate": "", "key": ""}}
    with pytest.raises(ConfigError, match=r"^bus: endpoint 'tcp/localhost': expected host:port"):
        build(BusConfig, table, "bus")
    with pytest.raises(ConfigError, match="rig name"):
        build(BusConfig, {**table, "listen": [], "rig": "a/*"}, "bus")
    with pytest.raises(ConfigError, match=r"^bus: endpoint 'tcp/h': expected host:port"):
        build(BusConfig, {**table, "listen": [], "viewers": ["tcp/h"]}, "bus")
    with pytest.raises(ConfigError, match=r"^bus\.tls: give ca, certificate and key together"):
        build(
            BusConfig,
            {**table, "listen": [], "tls": {"ca": "ca.pem", "certificate": "", "key": ""}},
            "bus",
        )
    missing = build(
        BusConfig,
        {**table, "listen": [], "tls": dict.fromkeys(("ca", "certificate", "key"), "/nowhere.pem")},
        "bus",
    )
    with pytest.raises(
        ConfigError, match=r"^bus\.tls\.ca: cannot read /nowhere\.pem: No such file"
    ):
        open_session(missing)


def test_listen_overrides_connect_extends_and_joiner_reuses_the_hub_hosts() -> None:
    cfg = BusConfig("r", ("tcp/127.0.0.1:7448", "tcp/[::1]:7448"), ("tcp/h:1",), "", "auto", NO_TLS)
    assert override(cfg, ["tcp/10.0.0.1:9"], ["tcp/h:1", "tcp/g:2"]) == dataclasses.replace(
        cfg, listen=("tcp/10.0.0.1:9",), connect=("tcp/h:1", "tcp/g:2")
    )
    assert override(cfg) == cfg
    assert joiner(cfg) == dataclasses.replace(
        cfg,
        listen=("tcp/127.0.0.1:0", "tcp/[::1]:0"),
        connect=("tcp/h:1", "tcp/127.0.0.1:7448", "tcp/[::1]:7448"),
    )
    open_hub = BusConfig(
        "r", ("tcp/0.0.0.0:7448",), (), "", "auto", NO_TLS
    )  # a hub open to the network
    assert joiner(open_hub) == dataclasses.replace(
        open_hub, listen=("tcp/0.0.0.0:0",), connect=("tcp/127.0.0.1:7448",)
    )


def test_viewers_join_the_next_port_or_the_configured_endpoints() -> None:
    cfg = BusConfig("r", ("tcp/0.0.0.0:7448", "tcp/[::1]:9000"), ("tcp/h:1",), "", "auto", NO_TLS)
    assert viewer_endpoints(cfg) == ("tcp/0.0.0.0:7449", "tcp/[::1]:9001")
    assert watcher(cfg) == dataclasses.replace(
        cfg, listen=(), connect=("tcp/127.0.0.1:7449", "tcp/[::1]:9001")
    )  # not [bus] connect: those are authenticated peers
    tls = dataclasses.replace(cfg, listen=("tls/0.0.0.0:7448",))
    assert viewer_endpoints(tls) == ("tcp/0.0.0.0:7449",)  # viewers need no certificate
    chosen = dataclasses.replace(cfg, viewers=("tcp/10.0.0.1:80",))
    assert viewer_endpoints(chosen) == ("tcp/10.0.0.1:80",)
    with pytest.raises(BusError, match=r"no port after tcp/127\.0\.0\.1:65535"):
        viewer_endpoints(dataclasses.replace(cfg, listen=("tcp/127.0.0.1:65535",)))


def test_a_renamed_rig_keeps_the_configured_rigs_credentials() -> None:
    cfg = BusConfig("excavator", ("tcp/127.0.0.1:7448",), (), "", "auto", NO_TLS)
    renamed = with_rig(cfg, "t1")
    assert renamed.rig == "t1" and renamed.credentials == str(credentials.default_path(cfg.rig))
    chosen = dataclasses.replace(cfg, credentials="/etc/rig.credentials")
    assert with_rig(chosen, "t1") == dataclasses.replace(chosen, rig="t1")
    with pytest.raises(ValueError, match="rig name"):
        with_rig(cfg, "a/b")


def _client(cfg: BusConfig, usrpwd: dict[str, str] | None) -> zenoh.Session:
    """A plain zenoh client of ``cfg.connect``, no access policy, with these credentials."""
    conf: dict[str, object] = {
        "mode": "client",
        "connect": {"endpoints": list(cfg.connect)},
        "scouting": {"multicast": {"enabled": False}},
    }
    if usrpwd is not None:
        conf["transport"] = {"auth": {"usrpwd": usrpwd}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def test_only_the_rigs_credentials_link_to_its_sessions(
    hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    server = sessions(hub)
    rig = credentials.load(hub.credentials, hub.rig)  # made by the server, on first use
    assert rig.path.stat().st_mode & 0o777 == 0o600
    cfg = joiner(hub)
    for usrpwd in (None, {"user": rig.user, "password": "guess"}, {"user": "x", "password": "y"}):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):  # refused at the handshake
            _client(cfg, usrpwd).close()
    with (
        Fifo(server, rig_key(hub.rig, "**")) as inbox,
        _client(cfg, {"user": rig.user, "password": rig.password}) as member,
    ):
        member.put(rig_key(hub.rig, "controller/command"), b"move")
        received = inbox.get(WAIT)
        assert received is not None and received.payload == b"move"
    other = tmp_path / "other"  # another rig's credentials, configured for this one
    other.write_text(f"{rig.user}:another-password\n")
    other.chmod(0o600)
    stranger = sessions(dataclasses.replace(cfg, credentials=str(other)))  # a peer: retries
    with (
        Presence(server, hub.rig) as presence,
        declare_alive(stranger, hub.rig, "controller"),
        _client(cfg, {"user": rig.user, "password": rig.password}) as member,
        declare_alive(member, hub.rig, "recorder"),  # linked after the stranger tried
    ):
        assert presence.wait_alive({"recorder"}, WAIT) == frozenset()
        assert presence.alive == {"recorder"}
        assert stranger.info.peers_zid() == [] and stranger.info.routers_zid() == []


def test_only_the_accepting_side_of_a_link_learns_the_user_name(
    hub: BusConfig, sessions: OpenBus
) -> None:
    """Why a session that connects also grants the links it opened: zenoh names no user on
    them, so a policy of the rig's user alone lets nothing through them, either way."""
    server = sessions(hub)  # accepts only: its policy names the rig's user alone
    rig = credentials.load(hub.credentials, hub.rig)
    conf = zenoh_config(joiner(hub), rig)
    conf["access_control"]["subjects"] = [{"id": "rig", "usernames": [rig.user]}]
    conf["access_control"]["policies"][0]["subjects"] = ["rig"]
    strict = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    member = sessions(joiner(hub))  # as lab opens it: grants the link it opened
    state, command = rig_key(hub.rig, "rig/state"), rig_key(hub.rig, "controller/command")
    with (
        strict,
        Fifo(server, command) as server_inbox,
        Fifo(strict, state) as strict_inbox,
        Fifo(member, state) as member_inbox,
        Publisher(member, command, Flow.LOOP, CDR) as member_pub,
        Publisher(server, state, Flow.LOOP, CDR) as server_pub,
    ):
        assert member_pub.wait_matched(WAIT) and server_pub.wait_matched(WAIT)
        strict.put(command, b"strict")
        member_pub.put(b"member")
        received = server_inbox.get(WAIT)
        assert received is not None and received.payload == b"member"
        server_pub.put(b"state")
        received = member_inbox.get(WAIT)
        assert received is not None and received.payload == b"state"
        assert server_inbox.get(0) is None and strict_inbox.get(0) is None


def test_credentials_are_made_once_private_and_checked(tmp_path: Path) -> None:
    made = credentials.load("", "rig-a")  # under XDG_CONFIG_HOME: the test session's folder
    assert made == credentials.load("", "rig-a") and made.user == "lab-rig-a"
    assert made.path == credentials.default_path("rig-a") and "password" not in repr(made)
    assert made.path.stat().st_mode & 0o777 == 0o600
    assert made.path.parent.stat().st_mode & 0o777 == 0o700
    copy = tmp_path / "copy"
    copy.write_text(made.path.read_text())
    copy.chmod(0o644)
    with pytest.raises(ConfigError, match=f"^credentials file {copy} is open to others"):
        credentials.load(str(copy), "rig-b")
    copy.chmod(0o600)
    assert credentials.load(str(copy), "rig-b") == dataclasses.replace(made, path=copy)
    for text in ("nouser\n", ":pw\n", "a:\n", "a:b\nc:d\n", ""):
        copy.write_text(text)
        with pytest.raises(ConfigError, match="expected one line user:password"):
            credentials.load(str(copy), "rig-b")
    with pytest.raises(ConfigError, match=r"^credentials file not found: .*missing"):
        credentials.load(str(tmp_path / "missing"), "rig-b")


def test_the_relay_gives_viewers_the_bus_one_way(hub: BusConfig, sessions: OpenBus) -> None:
    server, daemon = sessions(hub, router=True), sessions(joiner(hub))
    public = sessions(hub, listen=viewer_endpoints(hub), public=True)
    schema = Schema("lab_msgs/msg/RigState", "ros2msg", b"uint64 k\n", "cdr")
    viewer = sessions(watcher(hub), read_only=True, wait_s=WAIT)
    with (
        declare_alive(daemon, hub.rig, "device"),
        Presence(viewer, hub.rig) as presence,  # watches on past the relay's close
    ):
        with (
            Relay(server, public, {"rig/state": schema}),
            Fifo(server, rig_key(hub.rig, "controller/**")) as server_inbox,
            Fifo(public, rig_key(hub.rig, "controller/**")) as public_inbox,
            Fifo(viewer, rig_key(hub.rig, "rig/**")) as viewer_inbox,
            Publisher(daemon, rig_key(hub.rig, "rig/state"), Flow.LOOP, CDR) as state_pub,
            Presence(server, hub.rig) as server_presence,
        ):
            assert presence.wait_alive({"device"}, WAIT) == frozenset()  # the token, mirrored
            assert state_pub.wait_matched(WAIT)
            received = None
            while received is None:  # the relay subscribes once it sees the viewer's subscription
                state_pub.put(b"state", seq=7)
                received = viewer_inbox.get(0.1)
            assert (received.payload, received.seq, received.key) == (
                b"state",
                7,
                rig_key(hub.rig, "rig/state"),
            )
            assert received.sent_ns is not None  # the daemon's timestamp, relayed
            with _client(watcher(hub), None) as stranger:  # no access policy of its own
                stranger.put(rig_key(hub.rig, "controller/command"), b"move!")
                token = stranger.liveliness().declare_token(rig_key(hub.rig, "alive/controller"))
                assert fetch_schemas(stranger, hub.rig, WAIT) == {"rig/state": schema}  # the fence
                assert public_inbox.get(0) is None and server_inbox.get(0) is None
                assert presence.alive == {"device"} and server_presence.alive == {"device"}
                token.undeclare()
        # The relay closed with the daemon's token still declared: its mirror is gone.
        assert presence.wait_gone({"device"}, WAIT) == frozenset()


def test_read_only_session_cannot_write(hub: BusConfig, sessions: OpenBus) -> None:
    public = sessions(hub, listen=viewer_endpoints(hub), public=True)
    viewer = sessions(watcher(hub), read_only=True, wait_s=WAIT)
    schema = Schema("lab_msgs/msg/Command", "ros2msg", b"float64[2] duty\n", "cdr")
    with (
        Fifo(public, rig_key(hub.rig, "controller/**")) as public_inbox,
        Fifo(viewer, rig_key(hub.rig, "rig/**")) as viewer_inbox,
        Publisher(public, rig_key(hub.rig, "rig/state"), Flow.LOOP, CDR) as state_pub,
        Publisher(viewer, rig_key(hub.rig, "controller/command"), Flow.LOOP, CDR) as command_pub,
        serve_schemas(public, hub.rig, {"controller/command": schema}),
        Presence(public, hub.rig) as presence,
    ):
        assert state_pub.wait_matched(WAIT)
        state_pub.put(b"state")
        received = viewer_inbox.get(WAIT)
        assert received is not None and received.payload == b"state"
        command_pub.put(b"move!")  # denied at the viewer's egress
        with declare_alive(viewer, hub.rig, "controller"):
            assert fetch_schemas(viewer, hub.rig, WAIT) == {"controller/command": schema}
            assert public_inbox.get(0) is None
            assert presence.alive == frozenset() and alive(public, hub.rig, WAIT) == frozenset()


def test_child_process_publishes_to_this_one(
    hub: BusConfig, sessions: OpenBus, children: Children
) -> None:
    session = sessions(hub)
    n = 3000
    with Fifo(session, rig_key(hub.rig, "**")) as fifo:
        child = children.python(CHILD_PUBLISHER, hub.rig, hub.listen[0], hub.credentials, str(n))
        got = [fifo.get(WAIT) for _ in range(n)]
        child.expect("sent", WAIT)
        assert child.finish(WAIT) == 0
    assert [r.seq for r in got if r is not None] == list(range(n))
    assert all(r.payload == payload(r.seq) for r in got if r is not None and r.seq is not None)


def test_killed_child_token_vanishes(hub: BusConfig, sessions: OpenBus, children: Children) -> None:
    session = sessions(hub)
    with Presence(session, hub.rig) as presence:
        child = children.python(CHILD_ALIVE, hub.rig, hub.listen[0], hub.credentials)
        child.expect("alive", WAIT)
        assert presence.wait_alive({"device"}, WAIT) == frozenset()
        child.kill()
        assert presence.wait_gone({"device"}, WAIT) == frozenset()
