"""Triggered capture and snapshots between real processes: a realtime run recorded twice at
once, as windows around triggers by `lab up --trigger` and whole by a second recorder; the
windows hold exactly the samples within --pre/--post of those where the trigger held, as the
whole recording has them, and a `lab snapshot` mid-run holds its newest 5000 samples as the
whole recording has them too. A limit trigger gives a window per joint's limit event."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from conftest import Children, OpenBus
from test_live_params import operator
from test_up import RUN_TIMEOUT_S, json_out, up_argv
from test_viewer import wait_running

import lab
from lab.bus import BusConfig
from lab.core import messages as msgs
from lab.recording.reader import Recording
from lab.recording.segments import segment_paths

CONDITION = "abs(arm_err_deg) > 0.5"
PLAN = ("-c", "fpid", "-t", "circle", "--duration", "20")


def _messages(paths: list[Path], lo: int = 0, hi: int = 1 << 62) -> dict[str, dict[int, bytes]]:
    """Each sampled topic's payloads by sample index within ``lo`` .. ``hi``, from files."""
    out: dict[str, dict[int, bytes]] = {}
    for path in paths:
        for topic, data in Recording(path).by_topic().items():
            if not topic.endswith(msgs.Event.SUFFIX):
                got = out.setdefault(topic, {})
                for s, p in zip(np.asarray(data.sequence).tolist(), data.payloads):
                    if lo <= s <= hi:
                        got[s] = p
    return out


def test_windows_and_a_snapshot_hold_what_a_full_recording_has(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    full, windows, snap = tmp_path / "full.mcap", tmp_path / "win.mcap", tmp_path / "snap.mcap"
    joining = ("--rig", hub.rig, "--connect", hub.listen[0], "--mode", "realtime", *PLAN)
    second = children.run([sys.executable, "-m", "lab", "daemon", "recorder", *joining,
                           "--record", str(full)])  # fmt: skip
    args = ("--mode", "realtime", *PLAN, "--record", str(windows), "--json")
    triggers = ("--trigger", CONDITION, "--trigger", "watchdog", "--pre", "1", "--post", "1")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, *triggers))
    wait_running(sessions, hub, msgs.DAEMONS, sample=8000, up=up)
    asked = operator(hub, "snapshot", "--seconds", "5", "--out", str(snap))
    assert asked.exit_code == 0, asked.output
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    assert second.proc.wait(timeout=RUN_TIMEOUT_S) == 0, second.stderr_tail()

    whole = lab.load(full)
    assert whole["sample"].iloc[0] == 0, "the second recorder joined after the start"
    held = whole["sample"][whole["arm_err_deg"].abs() > 0.5].to_numpy()
    watchdogs = [e for e in lab.load_topics(full)[msgs.key(msgs.Event, hub.rig)].itertuples()
                 if e.kind == "watchdog"]  # fmt: skip
    held = np.union1d(held, [e.sample for e in watchdogs]).astype(np.int64)
    assert len(held), "the trigger never held: choose a lower threshold"
    keep = np.zeros(int(whole["sample"].iloc[-1]) + 1, bool)
    for t in held:
        keep[max(0, t - 1000) : t + 1001] = True
    parts = segment_paths(windows)
    assert json_out(up)["windows"] == len(parts) > 0
    got, want = _messages(parts), _messages([full])
    assert got.keys() == want.keys()
    for topic, by_sample in want.items():
        kept = {s: p for s, p in by_sample.items() if keep[s]}
        assert got[topic] == kept, (topic, len(got[topic]), len(kept))
    spans = [Recording(p).metadata["window"] for p in parts]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(np.int8), [0]])))
    assert [(int(w["first_sample"]), int(w["last_sample"])) for w in spans] == [
        (int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])
    ]

    span = Recording(snap).metadata["snapshot"]
    first, last = int(span["first_sample"]), int(span["last_sample"])
    assert last - first + 1 == 5000 and last >= 8000
    shot = _messages([snap])
    assert shot == _messages([full], first, last)
    assert len(shot[msgs.key(msgs.RigState, hub.rig)]) == 5000


def test_a_limit_trigger_keeps_a_window_around_each_joints_limit_event(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    path = tmp_path / "limits.mcap"
    config = Path(__file__).parents[2] / "configs" / "reversed_gain.toml"
    args = ("-c", "pid", "--config", str(config), "--duration", "6", "--mode", "lockstep")
    triggers = ("--trigger", "limit", "--pre", "0.02", "--post", "0.02", "--json")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path), *triggers))
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    parts = segment_paths(path)
    assert json_out(up)["windows"] == len(parts) == 2
    joints = []
    for part in parts:
        window = Recording(part).metadata["window"]
        events = lab.load_topics(part)[msgs.key(msgs.Event, hub.rig)]
        limits = events[events["kind"] == "limit"]
        assert len(limits) == 1 and window["triggers"] == '["limit"]'
        (at,) = limits["sample"]
        assert int(window["first_sample"]) == at - 20 and int(window["last_sample"]) == at + 20
        assert int(window["trigger_sample"]) == at
        joints.append(limits["detail"].iloc[0]["joint"])
        frame = lab.load(part)
        assert frame["sample"].tolist() == list(range(at - 20, at + 21))
    assert sorted(joints) == ["arm", "boom"]
