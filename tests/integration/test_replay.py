"""`lab replay` of a real `lab up` recording, recorded again by a second recorder.

The test's session is the hub; the second recorder (`lab daemon recorder` on the replay's
rig) joins it first, then `lab replay` joins it and plays. Timing is not asserted (the
machine is shared): BENCHMARKS.md has `--rate 1` against the recorded span.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from lab.bus import Presence, watcher
from lab.core import messages as msgs
from lab.recording import Recording

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from conftest import Children, OpenBus

    from lab.bus import BusConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

LAB = (sys.executable, "-m", "lab")
RUN_S = 180.0  # s: a lockstep run, generous (a cold numba cache compiles for tens of seconds)
EXIT_S = 60.0


def payloads(path: Path, rig: str) -> dict[str, list[bytes]]:
    """Every payload of the recording by topic suffix, in file order."""
    out: dict[str, list[bytes]] = {}
    for m in Recording(path).messages():
        suffix = m.topic.removeprefix(msgs.rig_key(rig, ""))
        out.setdefault(suffix, []).append(m.payload)
    return out


def test_replay_at_max_recorded_again_gives_the_same_payloads_in_the_same_order(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    original = tmp_path / "first" / "run.mcap"
    up = children.run(
        [
            *LAB,
            "up",
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--rig",
            hub.rig,
            "--json",
            "--listen",
            hub.listen[0],
            "--record",
            str(original),
        ]
    )
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()

    replayed = f"replay-{hub.rig}"
    session = sessions(hub)  # the hub of the replay and the second recorder
    again = tmp_path / "again" / "run.mcap"
    recorder = children.run(
        [
            *LAB,
            "daemon",
            "recorder",
            "--rig",
            replayed,
            "--expect",
            "recorder",
            "--listen",
            hub.listen[0],
            "--record",
            str(again),
        ]
    )
    with Presence(session, replayed) as presence:
        assert not presence.wait_alive(["recorder"], RUN_S), "the second recorder is not alive"
    play = children.run([*LAB, "replay", str(original), "--max", "--listen", hub.listen[0]])
    line = play.expect("replayed", EXIT_S)
    assert play.proc.wait(timeout=EXIT_S) == 0, play.stderr_tail()
    assert f"on rig {replayed}" in line
    assert recorder.proc.wait(timeout=EXIT_S) == 0, recorder.stderr_tail()  # drained on finished

    first, second = payloads(original, hub.rig), payloads(again, replayed)
    assert len(first["rig/state"]) == 1001
    own_ready = json.loads(second["events"][0])  # the second recorder's, before the replay
    assert (own_ready["daemon"], own_ready["kind"]) == ("recorder", "ready")
    second["events"] = second["events"][1:]
    assert second.keys() == first.keys()
    for suffix, recorded in first.items():
        assert second[suffix] == recorded, suffix  # the same bytes in the same order


def test_replay_refuses_a_rig_with_live_daemons(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    recording = tmp_path / "run.mcap"
    up = children.run(
        [
            *LAB,
            "up",
            "--mode",
            "lockstep",
            "--duration",
            "0.2",
            "--rig",
            hub.rig,
            "--json",
            "--listen",
            hub.listen[0],
            "--record",
            str(recording),
        ]
    )
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()
    live = children.run(
        [
            *LAB,
            "up",
            "--mode",
            "realtime",
            "--duration",
            "120",
            "--rig",
            hub.rig,
            "--no-record",
            "--listen",
            hub.listen[0],
        ]
    )  # killed at teardown
    session = sessions(watcher(hub), read_only=True, wait_s=RUN_S)
    with Presence(session, hub.rig) as presence:
        assert not presence.wait_alive(["device"], RUN_S)
    play = children.run(
        [*LAB, "replay", str(recording), "--rig", hub.rig, "--listen", hub.listen[0]]
    )
    assert play.proc.wait(timeout=EXIT_S) == 2
    assert play.proc.stderr is not None
    err = play.proc.stderr.read().strip()
    assert err.startswith(f"lab: rig {hub.rig!r} has live daemons") and "\n" not in err, err
    assert live.proc.poll() is None
