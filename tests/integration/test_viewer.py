"""`lab echo`, `lab status`, `lab switch` and `lab stop` against real `lab up` runs on loopback.

Each test starts its own run on its own hub port and rig name (conftest's ``hub``), waits on
output, liveliness or samples (never sleeps), and kills every process it started by PID.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from lab.bus import BusConfig, Fifo, Flow, Presence, Publisher, viewer_endpoints, watcher
from lab.cli import app
from lab.core import messages as msgs
from lab.core.fallback import FALLBACKS
from lab.core.messages import rig_key
from lab.errors import NoHub
from lab.plugins import available

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from collections.abc import Callable

    from conftest import Child, Children, OpenBus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

LAB = (sys.executable, "-m", "lab")
OPERATORS = ("switch", "stop")  # commands that authenticate with the rig's credentials
STARTUP_S = 90.0  # s: generous; daemons may compile numba kernels on a cold cache
EXIT_S = 60.0  # s: a short run's end and its daemons' shutdown
MAX_SWITCH_JUMP = 0.05  # duty: bumpless means no step larger than 5 % at the switch
MAX_ERROR_DEG = 5.0  # bounded: a realtime run on a shared 2-core box, not a tuned figure
LINE = re.compile(
    r"lab/\S+/rig/state sample=(?P<sample>\d+) sim_time_s=\S+"
    r" angle_rad=(?P<angle>\[.*?\]) counts=\[.*\]"
)


def lab_up(children: Children, hub: BusConfig, *args: str) -> Child:
    """`lab up` in realtime as this test's hub, printing its summary as JSON."""
    argv = [
        *LAB,
        "up",
        "--mode",
        "realtime",
        "--rig",
        hub.rig,
        "--listen",
        hub.listen[0],
        "--json",
        *args,
    ]
    return children.run(argv)


def lab(children: Children, hub: BusConfig, command: str, *args: str) -> Child:
    """A command of this test's rig connected to its hub: an operator's to the hub itself, a
    viewer's to the hub's viewer endpoint."""
    endpoint = hub.listen[0] if command in OPERATORS else viewer_endpoints(hub)[0]
    return children.run([*LAB, command, *args, "--rig", hub.rig, "--connect", endpoint])


def wait_running(
    sessions: OpenBus,
    hub: BusConfig,
    names: tuple[str, ...],
    sample: int = 0,
    up: Child | None = None,
) -> None:
    """Wait until ``names`` are alive and the rig has published state ``sample``; if not,
    fail saying which were missing and, given the run's ``up``, how it stands and its stderr."""

    def why() -> str:
        if up is None:
            return ""
        ran = up.proc.poll() is None
        if ran:  # SIGTERM: it stops its daemons and says why it waited, if it knows
            up.proc.terminate()
            try:
                up.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                up.kill()
        state = "was running" if ran else f"had exited {up.proc.returncode}"
        return f"; lab up {state}, its stderr: {up.stderr_tail()}"

    try:
        session = sessions(watcher(hub), read_only=True, wait_s=STARTUP_S)
    except NoHub as exc:
        pytest.fail(f"{exc}{why()}")
    with Presence(session, hub.rig) as presence:
        missing = presence.wait_alive(names, STARTUP_S)
        assert not missing, f"daemons not alive: {', '.join(sorted(missing))}{why()}"
    with Fifo(session, msgs.key(msgs.RigState, hub.rig)) as states:
        while (received := states.get(STARTUP_S)) is not None:
            if msgs.decode(msgs.RigState, received.payload).sample >= sample:
                return
    raise AssertionError(f"no state {sample} within {STARTUP_S} s{why()}")


def one_line_error(child: Child, code: int) -> str:
    """Wait for ``child`` to exit with ``code``; return its stderr, checked to be one line."""
    assert child.proc.wait(timeout=EXIT_S) == code
    assert child.proc.stderr is not None
    err = child.proc.stderr.read().strip()
    assert err.startswith("lab: ") and "\n" not in err, err
    return err


def test_echo_with_a_bad_key_fails_with_one_line(children: Children, hub: BusConfig) -> None:
    for bad in ("rig//state", "no/such/topic"):
        err = one_line_error(lab(children, hub, "echo", bad), 2)
        assert repr(bad) in err


def test_echo_notes_undecodable_samples_and_ends_on_ctrl_c(
    children: Children, hub: BusConfig, sessions: OpenBus
) -> None:
    session = sessions(hub, listen=viewer_endpoints(hub), public=True)  # puts what no daemon would
    echo = lab(children, hub, "echo", "**", "--follow")
    for suffix, payload in (("rig/state", b"\x00\x01\x00\x00short"), ("no/such", b"{}")):
        with Publisher(session, rig_key(hub.rig, suffix), Flow.EVENT, "application/cdr") as pub:
            assert pub.wait_matched(STARTUP_S)
            pub.put(payload)
    state = echo.expect(f"lab/{hub.rig}/rig/state ", EXIT_S)
    assert "not decoded (9 bytes)" in state and "expected" in state
    assert "unknown topic" in echo.expect(f"lab/{hub.rig}/no/such ", EXIT_S)
    echo.proc.send_signal(signal.SIGINT)
    assert echo.proc.wait(timeout=EXIT_S) == 0
    assert echo.proc.stderr is not None
    assert echo.proc.stderr.read().startswith(f"lab: waiting for lab/{hub.rig}/** of rig")


def test_echo_that_gets_no_sample_says_what_it_waited_for_and_exits_1(
    children: Children, hub: BusConfig, sessions: OpenBus
) -> None:
    sessions(hub, listen=viewer_endpoints(hub), public=True)  # a hub for viewers, no run
    echo = lab(children, hub, "echo", "rig/state", "--wait", "1")
    assert echo.proc.wait(timeout=EXIT_S) == 1
    assert echo.proc.stderr is not None
    waiting, said = echo.proc.stderr.read().strip().splitlines()
    assert waiting == (
        f"lab: waiting for lab/{hub.rig}/rig/state of rig {hub.rig!r} at"
        f" {viewer_endpoints(hub)[0]}, up to 1 s (--follow: as long as it takes)"
    )  # only the endpoint given: --connect replaces the configured ones
    assert said.startswith(f"lab: no sample of lab/{hub.rig}/rig/state within 1 s")


def test_viewers_given_the_hubs_port_say_it_is_the_hub_in_one_line(
    children: Children, hub: BusConfig, sessions: OpenBus, free_port: Callable[[str], int]
) -> None:
    up = lab_up(children, hub, "--duration", "600", "--no-record")
    wait_running(sessions, hub, ("device", "controller", "trajectory"), up=up)
    viewers = viewer_endpoints(hub)[0]
    at_hub = ["--rig", hub.rig, "--connect", hub.listen[0]]
    port = str(free_port("127.0.0.1"))
    for argv in (["echo", "rig/state", "--follow"], ["status"], ["view", "--port", port]):
        child = children.run([*LAB, *argv, *at_hub])
        assert child.proc.wait(timeout=STARTUP_S) == 2
        assert child.proc.stderr is not None
        said = child.proc.stderr.read().strip().splitlines()[-1]
        assert said == (
            f"lab: {hub.listen[0]} listens but refused this session: it is a rig's hub, which"
            " takes only sessions with the rig's credentials; viewers connect to its viewer"
            f" port (--connect {viewers})"
        ), argv
    assert up.proc.poll() is None
    stop = lab(children, hub, "stop")
    assert stop.proc.wait(timeout=STARTUP_S) == 0
    assert up.proc.wait(timeout=STARTUP_S) == 0


def test_operators_without_a_run_fail_with_one_line(children: Children, hub: BusConfig) -> None:
    assert "no controller" in one_line_error(lab(children, hub, "switch", "fn"), 1)
    assert "no device" in one_line_error(lab(children, hub, "stop"), 1)


def test_remote_echo_sees_rig_state_while_a_realtime_run_goes(
    children: Children, hub: BusConfig
) -> None:
    up = lab_up(children, hub, "--duration", "5", "--no-record")
    echo = lab(children, hub, "echo", "rig/state", "--count", "20", "--follow")  # joins the hub
    as_csv = lab(children, hub, "echo", "controller/command", "--csv", "--count", "3", "--follow")
    lines = [echo.expect(f"lab/{hub.rig}/rig/state ", STARTUP_S)]
    lines += [echo.expect(f"lab/{hub.rig}/rig/state ", EXIT_S) for _ in range(19)]
    assert echo.proc.wait(timeout=EXIT_S) == 0
    parsed = [LINE.fullmatch(line) for line in lines]
    assert all(parsed), lines
    samples = [int(m["sample"]) for m in parsed if m]
    assert samples == sorted(samples) and len(set(samples)) == 20
    angles = [json.loads(m["angle"]) for m in parsed if m]
    assert all(len(a) == 2 and all(0 < q < np.pi for q in a) for a in angles)  # rad, as on the wire
    header = as_csv.expect("key,", EXIT_S).split(",")
    assert header == [
        "key",
        "stamp_sec",
        "stamp_nanosec",
        "sample",
        "duty_boom",
        "duty_arm",
    ]
    rows = [as_csv.expect(msgs.key(msgs.Command, hub.rig), EXIT_S).split(",") for _ in range(3)]
    assert all(len(r) == len(header) and abs(float(r[-1])) <= 1.0 for r in rows)
    assert as_csv.proc.wait(timeout=EXIT_S) == 0
    summary = json.loads(up.expect('"controller"', EXIT_S))
    assert up.proc.wait(timeout=EXIT_S) == 0, summary.get("faults")


def test_status_lists_the_live_daemons_and_the_state_rate(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    up = lab_up(
        children, hub, "--duration", "60", "--record", str(tmp_path / "run.mcap")
    )  # killed at teardown
    wait_running(sessions, hub, msgs.DAEMONS, up=up)
    as_json, as_table = lab(children, hub, "status", "--json"), lab(children, hub, "status")
    report = json.loads(as_json.expect('"alive"', EXIT_S))
    assert as_json.proc.wait(timeout=EXIT_S) == 0
    assert set(msgs.DAEMONS) <= set(report["alive"])
    state = report["topics"][msgs.key(msgs.RigState, hub.rig)]
    assert state["samples"] > 0 and state["rate_hz"] > 0
    assert "device" in as_table.expect("daemons alive", EXIT_S)
    assert as_table.expect(msgs.key(msgs.RigState, hub.rig), EXIT_S)
    assert as_table.proc.wait(timeout=EXIT_S) == 0
    # the device says how its loop goes every 500 samples: a window misses it only if the
    # host stalls the run, so ask again until one holds it
    while report["loop"] is None and up.proc.poll() is None:
        again = lab(children, hub, "status", "--json")
        report = json.loads(again.expect('"alive"', EXIT_S))
        assert again.proc.wait(timeout=EXIT_S) == 0
    loop = report["loop"]
    assert loop["samples"] > 0 and 0 <= loop["late_commands"] <= loop["samples"]
    assert loop["latency_p99_us"] > 0


def test_switch_during_a_run_is_bumpless_and_the_run_completes(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    record = tmp_path / "run.mcap"
    up = lab_up(children, hub, "--controller", "fpid", "--duration", "5", "--record", str(record))
    wait_running(sessions, hub, msgs.DAEMONS, sample=300, up=up)
    # In process: a fresh `lab` process can take seconds to start on a loaded 2-core box.
    argv = ["switch", "fn", "--rig", hub.rig, "--connect", hub.listen[0]]
    switch = CliRunner().invoke(app, argv)
    assert switch.exit_code == 0 and "switched to fn at sample" in switch.stdout, switch.output
    again = CliRunner().invoke(app, argv)
    assert again.exit_code == 0 and "controller already fn" in again.stdout, again.output
    summary = json.loads(up.expect('"controller"', EXIT_S))
    assert up.proc.wait(timeout=EXIT_S) == 0, summary.get("faults")
    assert all(m["max_abs_error_deg"] < MAX_ERROR_DEG for m in summary["metrics"].values()), (
        summary["metrics"]
    )

    with record.open("rb") as f:  # which controller ran a sample: whose telemetry it has
        ran = {
            m.sequence: channel.topic.rsplit("/", 1)[1]
            for _, channel, m in make_reader(f).iter_messages()
            if channel.topic.startswith(rig_key(hub.rig, msgs.TELEMETRY))
        }
    samples = sorted(ran)
    names = [ran[k] for k in samples]
    changes = [i for i in range(1, len(names)) if names[i] != names[i - 1]]
    assert names[0] == "fpid" and names[-1] == "fn" and len(changes) == 1, set(names)
    with record.open("rb") as f:
        duty = {
            m.sequence: msgs.decode(msgs.Command, m.data).duty
            for _, channel, m in make_reader(f).iter_messages()
            if channel.topic == msgs.key(msgs.Command, hub.rig)
        }
    at = samples[changes[0]]  # the first sample of fn
    before = max(k for k in duty if k < at)  # realtime: a command may be missing
    jump = np.abs(np.subtract(duty[min(k for k in duty if k >= at)], duty[before])).max()
    assert jump <= MAX_SWITCH_JUMP, f"duty jumps by {jump:.3f} at the switch"


def test_a_running_lab_answers_schema_queries(
    children: Children, hub: BusConfig, sessions: OpenBus
) -> None:
    """A viewer without lab's message classes can learn every topic's schema from the run."""
    from lab.bus import fetch_schemas

    run = lab_up(children, hub, "--duration", "5", "--no-record")
    wait_running(sessions, hub, ("device", "controller", "trajectory"), up=run)
    viewer = sessions(watcher(hub), read_only=True)
    with Presence(viewer, hub.rig) as presence:  # a query reaches only the peers linked already
        assert not presence.wait_alive(("device", "controller", "trajectory"), STARTUP_S)
    found = fetch_schemas(viewer, hub.rig, 5.0)
    may_run = [*(f.cls for f in available().values()), *FALLBACKS.values()]
    run_types = [*msgs.TYPES, *(msgs.telemetry_of(c) for c in may_run)]
    assert set(found) == {c.SUFFIX for c in run_types}  # a telemetry of each it may run
    for cls in run_types:
        assert found[cls.SUFFIX] == msgs.schema(cls)  # name, encoding and text
    raw = children.run([sys.executable, "-c", RAW_QUERY, viewer_endpoints(hub)[0]])
    keys = json.loads(raw.expect("[", EXIT_S))  # a client that does not know the rig yet
    assert set(keys) == {f"lab/{hub.rig}/schema/{c.SUFFIX}" for c in run_types}
    assert run.proc.wait(timeout=EXIT_S) == 0


RAW_QUERY = r"""
import json, sys, zenoh
conf = {"mode": "client", "connect": {"endpoints": [sys.argv[1]]},
        "scouting": {"multicast": {"enabled": False}}}
with zenoh.open(zenoh.Config.from_json5(json.dumps(conf))) as session:
    replies = session.get("lab/**/schema/**", timeout=10.0, target=zenoh.QueryTarget.ALL)
    print(json.dumps(sorted({str(r.ok.key_expr) for r in replies if r.ok is not None})))
"""


def test_stop_ends_a_realtime_run_early(
    children: Children, hub: BusConfig, sessions: OpenBus
) -> None:
    up = lab_up(children, hub, "--duration", "60", "--no-record")
    wait_running(sessions, hub, ("device", "controller", "trajectory"), sample=100, up=up)
    stop = lab(children, hub, "stop")
    confirmed = stop.expect("the device stopped at sample", STARTUP_S)
    assert stop.proc.wait(timeout=EXIT_S) == 0
    summary = json.loads(up.expect('"controller"', EXIT_S))
    assert up.proc.wait(timeout=EXIT_S) == 0, summary.get("faults")
    stopped_at = int(confirmed.rsplit(" ", 1)[1])
    assert 100 <= stopped_at < summary["samples"] == 60001
