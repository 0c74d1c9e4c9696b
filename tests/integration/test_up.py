"""`lab up` with real processes on loopback: lockstep runs, recordings, parity, bad input, stops.

Every `lab up` listens on its own free port with its own rig name, so runs never hear each
other. Waits are on process exit, stdout, or bus samples, never fixed sleeps; each `lab up`
runs in its own process group, which is killed at teardown (its daemons included).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from lab.bus import BusConfig, Fifo, Presence, joiner
from lab.cli import app
from lab.core import messages as msgs
from lab.core.loop import simulate
from lab.core.metrics import tracking
from lab.plugins import resolve
from lab.recording import Summary, is_unfinished
from lab.runplan import plan, summary

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from conftest import Child, Children, OpenBus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

CONTROLLERS = ("pid", "fpid", "fn")
TRAJECTORIES = ("steps", "circle")
DURATION_S = 0.5  # of sim: 501 samples
RUN_TIMEOUT_S = 180.0  # a lockstep run: generous, a cold numba cache compiles for tens of seconds
STOP_TIMEOUT_S = 15.0  # from a stop (Ctrl-C, a crash) to `lab up`'s exit
SIM_KEYS = {
    "controller",
    "trajectory",
    "model",
    "plant",
    "mode",
    "samples",
    "sim_time_s",
    "wall_s",
    "realtime_factor",
    "metrics",
}
METRIC_KEYS = {"max_abs_error_deg", "rms_error_deg", "iae_deg_s", "p2p_error_deg"}
LOOP_KEYS = {
    "samples",
    "late_commands",
    "missing_commands",
    "latency_p50_us",
    "latency_p99_us",
    "host_steal",
    "path",
    "cycle",
}
CDR_TYPES = tuple(c for c in msgs.TYPES if c.ENCODING == "cdr")


def run_types(controller: str, cdr: bool = False) -> tuple[type[msgs.Message], ...]:
    """The types of a run's topics: the fixed ones and its controller's telemetry."""
    fixed = CDR_TYPES if cdr else msgs.TYPES
    return (*fixed, msgs.telemetry_of(resolve(controller).cls))


def up_argv(rig: str, endpoint: str, *args: str) -> list[str]:
    """`lab up` on its own rig and hub endpoint, with ``args``."""
    return [sys.executable, "-m", "lab", "up", "--rig", rig, "--listen", endpoint, *args]


def stderr_lines(child: Child) -> list[str]:
    """Every non-blank line of an exited child's stderr."""
    assert child.proc.stderr is not None and child.proc.returncode is not None
    return [line for line in child.proc.stderr.read().splitlines() if line.strip()]


def json_out(child: Child) -> dict[str, Any]:
    """The one JSON object an exited `lab up --json` printed on stdout."""
    return json.loads(child.expect("{", 10.0))


# ---- processes, from /proc ---------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Proc:
    """A process as it was seen: PID, start time (clock ticks since boot), command line."""

    pid: int
    start: int
    argv: tuple[str, ...]


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, start time) of ``pid``, or None if there is no such process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return fields[0], int(fields[19])


def daemons_of(pid: int) -> dict[str, Proc]:
    """The running `lab daemon NAME` children of ``pid``, by NAME."""
    out = {}
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        for child in map(int, children.read_text().split()):
            stat = _stat(child)
            try:
                argv = Path(f"/proc/{child}/cmdline").read_bytes().decode().split("\0")
            except FileNotFoundError:
                continue
            if stat is not None and "daemon" in argv[:-1]:
                out[argv[argv.index("daemon") + 1]] = Proc(child, stat[1], tuple(argv))
    return out


def running(proc: Proc) -> bool:
    """Whether ``proc`` (that very process, not a reuse of its PID) still runs."""
    stat = _stat(proc.pid)
    return stat is not None and stat[1] == proc.start and stat[0] != "Z"


# ---- waiting on the bus ------------------------------------------------------------------


def wait_state(
    session: Any, rig: str, child: Child, at_least: int, timeout: float
) -> msgs.RigState:
    """Wait for a ``rig/state`` of ``rig`` with sample >= ``at_least``; fail if ``child`` exits."""
    states = Fifo(session, msgs.key(msgs.RigState, rig))
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            received = states.get(0.5)
            if received is not None:
                state = msgs.decode(msgs.RigState, received.payload)
                if state.sample >= at_least:
                    return state
            elif child.proc.poll() is not None:
                pytest.fail(
                    f"lab up exited ({child.proc.returncode}) before a state: {child.stderr_tail()}"
                )
        pytest.fail(f"no state sample {at_least} within {timeout:.0f} s")
    finally:
        states.close()


@dataclass(frozen=True, slots=True)
class LiveRun:
    """A `lab up` seen running: the process, a state it published, its daemons, the run's events."""

    child: Child
    seen: msgs.RigState
    daemons: dict[str, Proc]
    events: Fifo

    def device_finished(self, timeout: float = 10.0) -> dict[str, Any]:
        """The detail of the device's ``finished`` event (its loop statistics)."""
        deadline = time.monotonic() + timeout
        while (received := self.events.get(max(deadline - time.monotonic(), 0.0))) is not None:
            event = msgs.decode(msgs.Event, received.payload)
            if (event.daemon, event.kind) == ("device", msgs.EventKind.FINISHED):
                return event.detail
        pytest.fail(f"no finished event from the device within {timeout:.0f} s")


IGNORING_SIGINT = [  # exec the rest with SIGINT ignored, as a script's background job starts
    sys.executable,
    "-c",
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "os.execv(sys.argv[1], sys.argv[1:])",
]


def started_run(
    children: Children,
    sessions: OpenBus,
    hub: BusConfig,
    mode: str,
    path: Path,
    *args: str,
    at_least: int = 0,
    ignoring_sigint: bool = False,
) -> LiveRun:
    """Start a 30 s `lab up` in ``mode`` on ``hub``, recorded to ``path``, with ``args``
    (``ignoring_sigint``: with SIGINT ignored, as the shell gives it); return once it
    published state ``at_least``."""
    session = sessions(joiner(hub))
    events = Fifo(session, msgs.key(msgs.Event, hub.rig))
    run = ("--mode", mode, "--duration", "30", "--record", str(path))
    argv = up_argv(hub.rig, hub.listen[0], *run, *args)
    child = children.run(IGNORING_SIGINT + argv if ignoring_sigint else argv)
    seen = wait_state(session, hub.rig, child, at_least, RUN_TIMEOUT_S)
    daemons = daemons_of(child.pid)
    assert set(daemons) == {"device", "controller", "trajectory", "recorder"}, daemons
    return LiveRun(child, seen, daemons, events)


# ---- reading recordings ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Recorded:
    """What the plain ``mcap`` reader sees in a recording."""

    schemas: dict[
        str, tuple[str, str, str]
    ]  # topic: (message encoding, schema name, schema encoding)
    sequences: dict[str, list[int]]  # topic: MCAP sequence of each message, in file order
    payloads: dict[str, list[bytes]]
    metadata: dict[str, dict[str, str]]

    def summary(self) -> Summary:
        return Summary.from_metadata(self.metadata["summary"])


def read_recording(path: Path) -> Recorded:
    with open(path, "rb") as f:
        reader = make_reader(f)
        info = reader.get_summary()
        assert info is not None, f"{path} has no summary section"
        schemas = {
            ch.topic: (
                ch.message_encoding,
                info.schemas[ch.schema_id].name,
                info.schemas[ch.schema_id].encoding,
            )
            for ch in info.channels.values()
        }
        sequences: dict[str, list[int]] = {t: [] for t in schemas}
        payloads: dict[str, list[bytes]] = {t: [] for t in schemas}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            sequences[channel.topic].append(message.sequence)
            payloads[channel.topic].append(message.data)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return Recorded(schemas, sequences, payloads, metadata)


# ---- lockstep runs, shared by the tests that inspect them ---------------------------------


@dataclass(frozen=True, slots=True)
class UpRun:
    """One finished `lab up --mode lockstep --json` run."""

    controller: str
    trajectory: str
    rig: str
    out: dict[str, Any]
    path: Path


@pytest.fixture(scope="module")
def lockstep(
    module_children: Children,
    tmp_path_factory: pytest.TempPathFactory,
    free_port: Callable[[str], int],
) -> Callable[[str, str], UpRun]:
    """``lockstep(controller, trajectory)``: a lockstep run of DURATION_S, run once per module."""
    runs: dict[tuple[str, str], UpRun] = {}

    def run(controller: str, trajectory: str) -> UpRun:
        if (controller, trajectory) not in runs:
            rig = f"t{uuid.uuid4().hex[:10]}"
            path = tmp_path_factory.mktemp(f"up-{controller}-{trajectory}") / "run.mcap"
            hub = f"tcp/127.0.0.1:{free_port('127.0.0.1')}"
            child = module_children.run(
                up_argv(
                    rig,
                    hub,
                    "--controller",
                    controller,
                    "--trajectory",
                    trajectory,
                    "--mode",
                    "lockstep",
                    "--duration",
                    str(DURATION_S),
                    "--record",
                    str(path),
                    "--json",
                )
            )
            code = child.proc.wait(timeout=RUN_TIMEOUT_S)
            assert code == 0, f"lab up exited with {code}: {child.stderr_tail()}"
            runs[controller, trajectory] = UpRun(controller, trajectory, rig, json_out(child), path)
        return runs[controller, trajectory]

    return run


def every_case() -> list[tuple[str, str]]:
    return [(c, t) for t in TRAJECTORIES for c in CONTROLLERS]


# ---- 1. lockstep runs and their recordings ------------------------------------------------


@pytest.mark.parametrize(("controller", "trajectory"), every_case())
def test_lockstep_summary_has_the_keys_of_lab_sim_and_the_loop(
    lockstep: Callable[[str, str], UpRun], controller: str, trajectory: str
) -> None:
    run = lockstep(controller, trajectory)
    out = run.out
    assert SIM_KEYS | {"record", "drops", "loop"} <= out.keys()
    n = out["samples"]
    assert (out["controller"], out["trajectory"], out["mode"], out["model"]) == (
        controller,
        trajectory,
        "lockstep",
        "full",
    )
    assert n == round(DURATION_S / 1e-3) + 1
    assert out["sim_time_s"] == pytest.approx(n * 1e-3)
    assert out["wall_s"] > 0 and out["realtime_factor"] == pytest.approx(
        out["sim_time_s"] / out["wall_s"]
    )
    assert set(out["metrics"]) == {"boom", "arm"}
    for joint in out["metrics"].values():
        assert set(joint) == METRIC_KEYS and all(np.isfinite(v) and v >= 0 for v in joint.values())
    assert out["record"] == str(run.path)
    assert out["drops"] == {msgs.key(c, run.rig): 0 for c in run_types(controller, cdr=True)}
    loop = out["loop"]
    assert loop.keys() == LOOP_KEYS
    assert (loop["samples"], loop["late_commands"], loop["missing_commands"]) == (n, 0, 0)
    assert 0 < loop["latency_p50_us"] <= loop["latency_p99_us"]
    assert 0 <= loop["host_steal"] < 1  # of the CPUs' time over the run (/proc/stat)
    cycle = loop["cycle"]  # lockstep: no ticks, but every step and latency counted
    assert cycle["wake_p50_us"] is None and cycle["period_p50_us"] is None
    assert 0 < cycle["step_p50_us"] <= cycle["step_p99_us"] <= cycle["step_max_us"]
    assert sum(cycle["histograms"]["step"]) == sum(cycle["histograms"]["latency"]) == n
    assert "faults" not in out


@pytest.mark.parametrize(("controller", "trajectory"), every_case())
def test_lockstep_recording_has_six_topics_and_every_sample_once(
    lockstep: Callable[[str, str], UpRun], controller: str, trajectory: str
) -> None:
    run = lockstep(controller, trajectory)
    n = run.out["samples"]
    assert not is_unfinished(run.path)
    recorded = read_recording(run.path)
    expected = {}
    for cls in run_types(controller):
        s = msgs.schema(cls)
        expected[msgs.key(cls, run.rig)] = (s.message_encoding, s.name, s.encoding)
    assert recorded.schemas == expected
    assert recorded.schemas[msgs.key(msgs.Event, run.rig)] == (
        "json",
        "lab_msgs/msg/Event",
        "jsonschema",
    )
    state = msgs.key(msgs.RigState, run.rig)
    assert recorded.sequences[state] == list(range(n))
    samples = msgs.decode_many(msgs.RigState, recorded.payloads[state])["sample"]
    np.testing.assert_array_equal(samples, np.arange(n))
    stats = recorded.summary()
    assert stats.rejected == {}
    for cls in run_types(controller, cdr=True):
        topic = stats.topics[msgs.key(cls, run.rig)]
        assert (topic.missing, topic.gaps, topic.backwards, topic.malformed) == (0, 0, 0, 0), (
            cls.NAME
        )
    assert stats.topics[state].count == n
    assert (recorded.metadata["run"]["controller"], recorded.metadata["run"]["mode"]) == (
        controller,
        "lockstep",
    )


@pytest.mark.parametrize(("controller", "trajectory"), every_case())
def test_lockstep_recording_decodes_with_mcap_ros2(
    lockstep: Callable[[str, str], UpRun], controller: str, trajectory: str
) -> None:
    """An independent decoder (mcap_ros2) reads every CDR message as lab wrote it."""
    run = lockstep(controller, trajectory)
    cdr_topics = {msgs.key(c, run.rig): c for c in run_types(controller, cdr=True)}
    counts = dict.fromkeys(cdr_topics, 0)
    with open(run.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(cdr_topics)):
            ours = msgs.decode(cdr_topics[channel.topic], message.data)
            assert decoded.sample == ours.sample == message.sequence
            assert (decoded.stamp.sec, decoded.stamp.nanosec) == ours.stamp
            for field in ("angle", "duty", "counts", "error", "p", "i"):
                if hasattr(ours, field):
                    assert tuple(getattr(decoded, field)) == getattr(ours, field)
            counts[channel.topic] += 1
    assert counts == dict.fromkeys(cdr_topics, run.out["samples"])


# ---- 2. parity with lab sim -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("controller", "trajectory"), [(c, "circle") for c in CONTROLLERS] + [("fpid", "steps")]
)
def test_lockstep_up_equals_lab_sim_bit_for_bit(
    lockstep: Callable[[str, str], UpRun], controller: str, trajectory: str
) -> None:
    run = lockstep(controller, trajectory)
    assert_equals_lab_sim(run.path, run.rig, controller, trajectory, DURATION_S, run.out)


def assert_equals_lab_sim(
    path: Path,
    rig: str,
    controller: str,
    trajectory: str,
    duration_s: float,
    out: dict[str, Any],
    config: Path | None = None,
    plant: str | None = None,
) -> None:
    """The recording at ``path`` and the summary ``out`` of a lockstep run are `lab sim`'s."""
    p = plan(controller, trajectory, None, duration_s, config, plant=plant)
    sim = simulate(p.make_plant(), p.controller.make(), p.reference, p.dt)
    recorded = read_recording(path)
    state = msgs.decode_many(msgs.RigState, recorded.payloads[msgs.key(msgs.RigState, rig)])
    command = msgs.decode_many(msgs.Command, recorded.payloads[msgs.key(msgs.Command, rig)])
    reference = msgs.decode_many(msgs.Reference, recorded.payloads[msgs.key(msgs.Reference, rig)])
    n = len(p.reference)
    assert len(state) == len(command) == len(reference) == n
    np.testing.assert_array_equal(command["sample"], np.arange(n))
    np.testing.assert_array_equal(reference["angle"], p.reference.angle)
    np.testing.assert_array_equal(state["counts"], sim.counts)
    np.testing.assert_array_equal(
        state["angle"], sim.measured
    )  # exact: assert_array_equal has no tolerance
    np.testing.assert_array_equal(command["duty"], sim.duty)
    sim_out = summary(p, "sim", tracking(sim.error_deg, p.dt), 1.0).as_dict()
    assert sim_out.keys() == SIM_KEYS <= out.keys()
    assert out["metrics"] == sim_out["metrics"]  # JSON floats round-trip exactly
    assert out["samples"] == sim_out["samples"]


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
def test_a_pid_recording_as_the_reference_of_fn_equals_fn_on_the_original_bit_for_bit(
    lockstep: Callable[[str, str], UpRun], trajectory: str
) -> None:
    recording = str(lockstep("pid", trajectory).path)
    original = plan("fn", trajectory, None, DURATION_S).reference
    recorded = plan("fn", recording).reference
    for name in ("t", "angle", "rate", "x", "y"):
        np.testing.assert_array_equal(getattr(recorded, name), getattr(original, name))
    runner = CliRunner()
    again = runner.invoke(app, ["sim", "-c", "fn", "--trajectory", recording, "--json"])
    first = runner.invoke(
        app, ["sim", "-c", "fn", "-t", trajectory, "--duration", str(DURATION_S), "--json"]
    )
    assert again.exit_code == first.exit_code == 0, again.output
    assert json.loads(again.stdout)["metrics"] == json.loads(first.stdout)["metrics"]


def compiled_after_ready(path: Path) -> dict[str, Any]:
    """``compiled_after_ready`` of each daemon's ``exited`` event in the recording at ``path``."""
    events = read_recording(path).payloads[msgs.key(msgs.Event, read_rig(path))]
    exits = [msgs.decode(msgs.Event, p) for p in events]
    return {
        e.daemon: e.detail.get("compiled_after_ready")
        for e in exits
        if e.kind == msgs.EventKind.EXITED
    }


def read_rig(path: Path) -> str:
    return read_recording(path).metadata["run"]["rig"]


def test_the_loop_reports_each_stage_of_state_to_command(
    lockstep: Callable[[str, str], UpRun],
) -> None:
    path = lockstep("fn", "circle").out["loop"]["path"]
    stages = ("state_transport", "controller", "command_transport")
    assert set(path) == {f"{s}_{q}_us" for s in stages for q in ("p50", "p99")}
    for s in stages:
        assert 0 <= path[f"{s}_p50_us"] <= path[f"{s}_p99_us"], path


def test_warm_runs_compile_nothing_after_ready(lockstep: Callable[[str, str], UpRun]) -> None:
    run = lockstep("fpid", "circle")
    compiled = compiled_after_ready(run.path)
    assert {"device", "controller", "trajectory"} <= compiled.keys()
    assert all(n == 0 for n in compiled.values()), compiled


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="placement needs 2 CPUs")
def test_the_loop_pair_runs_on_its_own_cpu_and_the_rest_on_the_others(
    lockstep: Callable[[str, str], UpRun],
) -> None:
    placed = lockstep("fpid", "circle").out["placement"]
    cpus = sorted(os.sched_getaffinity(0))
    assert set(placed) == {"up", *msgs.DAEMONS}
    for name, where in placed.items():
        loop = name in ("device", "controller")
        assert where["cpus"] == (cpus[-1:] if loop else cpus[:-1]), (name, where)
        assert where["priority"] == 0


def test_a_first_run_compiles_every_kernel_before_ready(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    """On an empty kernel cache each daemon compiles before it is ready, never mid-run."""
    record = tmp_path / "run.mcap"
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    argv = up_argv(hub.rig, hub.listen[0], "--mode", "lockstep", "--duration", "0.05")
    child = children.run(["env", f"NUMBA_CACHE_DIR={cache}", *argv, "--record", str(record)])
    code = child.proc.wait(timeout=RUN_TIMEOUT_S * 2)
    assert code == 0, f"lab up exited with {code}: {child.stderr_tail()}"
    assert any(cache.rglob("*.nbi")), "the run did not use the empty cache"
    compiled = compiled_after_ready(record)
    assert {"device", "controller", "trajectory"} <= compiled.keys()
    assert all(n == 0 for n in compiled.values()), compiled


# ---- 3. bad input -------------------------------------------------------------------------


def _config(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (lambda tmp: ["--controller", "nope"], "unknown controller 'nope'"),
        (lambda tmp: ["--config", str(tmp / "missing.toml")], "not found"),
        (lambda tmp: ["--config", _config(tmp, "[rig\nmodel =")], "invalid TOML"),
        (lambda tmp: ["--config", _config(tmp, "[nosuch]\nx = 1\n")], "nosuch"),
        (lambda tmp: ["--config", _config(tmp, "[run]\nsample_time_s = -1\n")], "sample_time_s"),
        (lambda tmp: ["--trajectory", str(tmp / "missing.csv")], "missing.csv"),
        (lambda tmp: ["--only", "bogus"], "bogus"),
        (lambda tmp: ["--only", "device,bogus"], "bogus"),
    ],
    ids=[
        "controller",
        "config-missing",
        "config-syntax",
        "config-key",
        "config-range",
        "trajectory",
        "only",
        "only-some",
    ],
)
def test_bad_input_is_one_line_and_exit_2_before_any_process(
    children: Children,
    hub: BusConfig,
    tmp_path: Path,
    args: Callable[[Path], list[str]],
    message: str,
) -> None:
    record = tmp_path / "out" / "run.mcap"
    child = children.run(
        up_argv(hub.rig, hub.listen[0], *args(tmp_path), "--record", str(record), "--json")
    )
    assert child.proc.wait(timeout=60) == 2
    lines = stderr_lines(child)
    assert len(lines) == 1 and lines[0].startswith("lab: ") and message in lines[0], lines
    assert child.proc.stdout is not None and child.proc.stdout.read() == ""
    assert not record.parent.exists()  # no recorder ever ran


def test_an_unwritable_record_path_is_one_line_and_exit_2(
    children: Children, hub: BusConfig
) -> None:
    child = children.run(
        up_argv(hub.rig, hub.listen[0], "--record", "/proc/no/such/run.mcap", "--duration", "0.1")
    )
    assert child.proc.wait(timeout=60) == 2
    lines = stderr_lines(child)
    assert len(lines) == 1 and lines[0].startswith("lab: --record: cannot create /proc/no/such"), (
        lines
    )


HANGS_ONCE = """
import os
import sys
from pathlib import Path

from lab.core.pid import Pid
from lab.runtime.daemon import REJOIN_EXIT

MARK = Path({mark!r})
if sys.argv[1:3] == ["daemon", "controller"] and not MARK.exists():
    MARK.write_text(str(os.getpid()))
    os._exit(REJOIN_EXIT)  # what the controller daemon does when its zenoh hangs as it joins


class Once(Pid):
    name = "once"
"""


def test_a_daemon_whose_zenoh_hung_as_it_joined_is_started_again(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    mark = tmp_path / "exited"
    path = tmp_path / "once.py"
    path.write_text(HANGS_ONCE.format(mark=str(mark)))
    args = ("--controller", f"{path}:Once", "--mode", "lockstep", "--duration", "0.3")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--no-record", "--json"))
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    assert mark.exists()  # the first controller exited as a hung one does
    told = [line for line in stderr_lines(up) if "starting the daemons again" in line]
    hung = "zenoh hung in controller as it joined the run"
    assert told == [f"lab: {hung}; starting the daemons again"]
    assert json_out(up)["loop"]["samples"] == 301


def test_a_daemon_that_dies_before_the_start_fails_the_run(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    """The recorder is expected elsewhere, so the run waits; the controller is killed meanwhile."""
    here = ("device", "controller", "trajectory")
    child = children.run(
        up_argv(
            hub.rig,
            hub.listen[0],
            "--mode",
            "lockstep",
            "--duration",
            "30",
            "--only",
            ",".join(here),
            "--record",
            str(tmp_path / "run.mcap"),
            "--json",
        )
    )
    session = sessions(joiner(hub))
    with Presence(session, hub.rig) as presence:
        missing = presence.wait_alive(here, RUN_TIMEOUT_S)
        ended = child.proc.poll() is not None  # e.g. it could not take the hub's port
        told = child.stderr_tail() if ended else "still running"
        assert not missing, f"not alive: {missing}; lab up: {told}"
        assert "recorder" not in presence.alive
    daemons = daemons_of(child.pid)
    assert set(daemons) == set(here)
    os.kill(daemons["controller"].pid, signal.SIGKILL)
    assert child.proc.wait(timeout=STOP_TIMEOUT_S) != 0
    lines = stderr_lines(child)
    assert len(lines) == 1 and lines[0].startswith("lab: ") and "controller" in lines[0], lines
    assert not [d for d in daemons.values() if running(d)]


def test_a_daemon_that_dies_mid_run_fails_the_run_and_the_rest_stop(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    run = started_run(children, sessions, hub, "lockstep", path, "--json")
    os.kill(run.daemons["controller"].pid, signal.SIGKILL)
    assert run.child.proc.wait(timeout=STOP_TIMEOUT_S) == 1
    out = json_out(run.child)
    assert out["daemons"] == {
        "device": 0,
        "controller": -signal.SIGKILL,
        "trajectory": 0,
        "recorder": 0,
    }
    assert any("controller" in fault for fault in out["faults"]), out["faults"]
    assert not [d for d in run.daemons.values() if running(d)]
    assert not is_unfinished(path)
    state = read_recording(path).sequences[msgs.key(msgs.RigState, hub.rig)]
    assert len(state) > run.seen.sample and state == list(range(len(state)))


# ---- 4. Ctrl-C and SIGTERM -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("signum", "to_group", "code"),
    [(signal.SIGINT, False, 130), (signal.SIGINT, True, 130), (signal.SIGTERM, False, 143)],
    ids=["lab-up", "process-group", "sigterm"],
)
def test_ctrl_c_or_sigterm_stops_every_process_and_finishes_the_recording(
    children: Children,
    sessions: OpenBus,
    hub: BusConfig,
    tmp_path: Path,
    signum: int,
    to_group: bool,
    code: int,
) -> None:
    """SIGINT to `lab up` alone, or to its whole process group as a terminal's Ctrl-C does;
    SIGTERM to `lab up` alone, as a service manager stops it.

    The recording is closed properly and holds every state the device published, up to the
    last one its ``finished`` event counts.
    """
    path = tmp_path / "run.mcap"
    run = started_run(children, sessions, hub, "realtime", path, at_least=200)
    if to_group:
        os.killpg(run.child.pid, signum)
    else:
        os.kill(run.child.pid, signum)
    assert run.child.proc.wait(timeout=STOP_TIMEOUT_S) == code
    assert not [line for line in stderr_lines(run.child) if "Traceback" in line]
    assert not [d for d in run.daemons.values() if running(d)]
    published = run.device_finished()["samples"]
    assert run.seen.sample < published < 30_000
    assert not is_unfinished(path)
    recorded = read_recording(path)
    state = recorded.sequences.get(msgs.key(msgs.RigState, hub.rig), [])
    assert state == list(range(published)), f"recorded {len(state)} of {published} states"
    assert recorded.summary().topics[msgs.key(msgs.RigState, hub.rig)].missing == 0


def test_a_run_started_with_sigint_ignored_ignores_ctrl_c_in_every_process(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    """A script's background job (a shell without job control) starts with SIGINT ignored:
    a Ctrl-C in its terminal reaches it and must not stop it, in `lab up` or any daemon
    (before, the daemons stopped and `lab up` ended as if the run had finished). SIGTERM
    still stops the run, recorded to its end."""
    path = tmp_path / "run.mcap"
    run = started_run(children, sessions, hub, "realtime", path, at_least=200, ignoring_sigint=True)
    os.killpg(run.child.pid, signal.SIGINT)
    later = wait_state(
        sessions(joiner(hub)), hub.rig, run.child, run.seen.sample + 2000, RUN_TIMEOUT_S
    )
    assert not [d for d in run.daemons.values() if not running(d)]
    os.kill(run.child.pid, signal.SIGTERM)
    assert run.child.proc.wait(timeout=STOP_TIMEOUT_S) == 143
    assert run.device_finished()["samples"] > later.sample
    assert not [d for d in run.daemons.values() if running(d)]
    assert not is_unfinished(path)
