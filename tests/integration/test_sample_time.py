"""2 kHz: `lab up --sample-time 0.0005` runs the whole lab, and lockstep equals `lab sim`
with `[run] sample_time_s = 0.0005` bit for bit (the rig's 50 us substeps divide it)."""

from __future__ import annotations

from pathlib import Path

from conftest import Children
from test_up import RUN_TIMEOUT_S, assert_equals_lab_sim, json_out, up_argv

from lab.bus import BusConfig

DURATION_S = 1.0  # 2001 samples


def test_lockstep_at_2_khz_equals_lab_sim_bit_for_bit(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    half = tmp_path / "2khz.toml"
    half.write_text("[run]\nsample_time_s = 0.0005\n")
    path = tmp_path / "run.mcap"
    path.write_bytes(b"an older recording")  # replaced, as asked
    args = ("--controller", "fn", "--mode", "lockstep", "--duration", str(DURATION_S))
    args += ("--sample-time", "0.0005", "--record", str(path), "--overwrite")
    argv = up_argv(hub.rig, hub.listen[0], *args)
    up = children.run([*argv, "--json"])
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    out = json_out(up)
    assert out["samples"] == 2001
    assert_equals_lab_sim(path, hub.rig, "fn", "circle", DURATION_S, out, half)
