"""`lab sim` through typer's CliRunner: the JSON contract and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lab.cli import app

runner = CliRunner()
METRIC_KEYS = {"max_abs_error_deg", "rms_error_deg", "iae_deg_s", "p2p_error_deg"}


def test_sim_json_prints_one_object_with_the_contract() -> None:
    result = runner.invoke(
        app, ["sim", "--controller", "fn", "--trajectory", "circle", "--duration", "1", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["controller"] == "fn" and out["trajectory"] == "circle" and out["mode"] == "sim"
    assert out["model"] == "full" and out["samples"] == 1001
    assert out["sim_time_s"] == pytest.approx(1.001)
    assert out["realtime_factor"] == pytest.approx(out["sim_time_s"] / out["wall_s"])
    assert set(out["metrics"]) == {"boom", "arm"}
    for m in out["metrics"].values():
        assert set(m) == METRIC_KEYS and all(v >= 0 for v in m.values())


def test_sim_table_names_the_joints() -> None:
    result = runner.invoke(
        app, ["sim", "-c", "pid", "-t", "steps", "--model", "reduced", "--duration", "1"]
    )
    assert result.exit_code == 0, result.output
    assert "boom" in result.stdout and "arm" in result.stdout and "max |e|" in result.stdout


def _one_line_error(args: list[str], needle: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert "Traceback" not in result.output


def test_bad_controller() -> None:
    _one_line_error(["sim", "--controller", "lqr"], "lqr")


def test_a_kernel_that_does_not_compile(tmp_path: Path) -> None:
    plugin = tmp_path / "broken.py"
    plugin.write_text(
        "import lab\n\n"
        "@lab.kernel\n"
        "def _step(p, s, measured_deg, reference_deg, dt, duty, terms):\n"
        "    duty[0] = 'one' + p[0]\n\n"
        "class Broken(lab.KernelController):\n"
        "    name = 'broken'\n\n"
        "    kernel = _step\n\n"
        "    def reset(self, duty0):\n"
        "        self.state[:] = 0.0\n"
    )
    _one_line_error(["sim", "-c", f"{plugin}:Broken"], "Broken.kernel does not compile")


def test_bad_model() -> None:
    _one_line_error(["sim", "--model", "tiny"], "tiny")


def test_missing_config_file(tmp_path: Path) -> None:
    _one_line_error(["sim", "--config", str(tmp_path / "nope.toml")], "not found")


def test_config_with_unknown_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[controllers.pid]\nkp = 2.0\n")
    _one_line_error(["sim", "--config", str(bad)], f"lab: {bad}: controllers.pid.kp: unknown")
    bad.write_text("[run]\nblok = 3\n")  # the file, then the key, each whole
    _one_line_error(["sim", "--config", str(bad)], f"lab: {bad}: run.blok: unknown key")


def test_config_out_of_range(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[controllers.pid]\nti_s = -1.0\n")
    _one_line_error(["sim", "--config", str(bad)], "controllers.pid.ti_s = -1 is outside")


def test_invalid_toml(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[controllers\n")
    _one_line_error(["sim", "--config", str(bad)], "invalid TOML")


def test_missing_trajectory_file(tmp_path: Path) -> None:
    _one_line_error(["sim", "--trajectory", str(tmp_path / "path.csv")], "path.csv")


def test_trajectory_outside_the_workspace(tmp_path: Path) -> None:
    far = tmp_path / "far.csv"
    far.write_text("t,x,y\n0,0.6,0.5\n1,2.0,0.5\n")
    _one_line_error(["sim", "--trajectory", str(far)], "far.csv")


def test_non_positive_duration() -> None:
    _one_line_error(["sim", "--duration", "0"], "--duration")


def test_config_override_changes_the_run(tmp_path: Path) -> None:
    soft = tmp_path / "soft.toml"
    soft.write_text("[controllers.pid]\nkp_v_per_deg = 0.2\n")
    base = runner.invoke(app, ["sim", "-c", "pid", "--duration", "2", "--json"])
    changed = runner.invoke(
        app, ["sim", "-c", "pid", "--duration", "2", "--json", "--config", str(soft)]
    )
    a, b = json.loads(base.stdout)["metrics"], json.loads(changed.stdout)["metrics"]
    assert b["arm"]["max_abs_error_deg"] > a["arm"]["max_abs_error_deg"]


def _events(path: Path, *events: tuple[int, str, dict]) -> Path:
    """A recording of the controller daemon's ``events`` (sample, kind, detail)."""
    from lab.core import messages as msgs
    from lab.recording import RecordingWriter

    with RecordingWriter(path) as writer:
        writer.start({"sample_time_s": repr(1e-3)}, time_ns=1)
        for k, kind, detail in events:
            event = msgs.Event(msgs.stamp_from_ns(10 + k), k, "controller", kind, detail)
            writer.write(msgs.key(msgs.Event, "r"), msgs.encode(event), 10 + k)
    return path


def test_events_are_taken_at_their_samples(tmp_path: Path) -> None:
    path = _events(
        tmp_path / "session.mcap",
        (200, "params", {"changed": {"pid": {"kp_v_per_deg": {"old": 1.0, "new": 4.0}}}}),
        (600, "switched", {"controller": "fn"}),
    )
    base = ["sim", "-c", "pid", "-t", "circle", "--duration", "1"]
    plain = runner.invoke(app, [*base, "--json"])
    replayed = runner.invoke(app, [*base, "--events", str(path), "--json"])
    assert plain.exit_code == replayed.exit_code == 0, replayed.output
    out = json.loads(replayed.stdout)
    assert out["events"] == {"path": str(path), "switches": 1, "sets": 1}
    assert out["metrics"] != json.loads(plain.stdout)["metrics"]
    table = runner.invoke(app, [*base, "--events", str(path)])
    assert f"with 1 switches and 1 parameter sets of {path}" in table.stdout


def test_events_the_run_cannot_take(tmp_path: Path) -> None:
    _one_line_error(["sim", "--events", str(tmp_path / "no.mcap")], "no.mcap: recording not found")
    path = _events(tmp_path / "s.mcap", (40, "switched", {"controller": "lqr"}))
    _one_line_error(["sim", "--events", str(path)], "sample 40: unknown controller 'lqr'")


def test_sample_time_sets_t_as_the_config_key_does(tmp_path: Path) -> None:
    half = tmp_path / "half.toml"
    half.write_text("[run]\nsample_time_s = 0.0005\n")
    base = ["sim", "-c", "pid", "--model", "reduced", "--duration", "1", "--json"]
    by_flag = runner.invoke(app, [*base, "--sample-time", "0.0005"])
    by_key = runner.invoke(app, [*base, "--config", str(half)])
    assert by_flag.exit_code == 0 and by_key.exit_code == 0, by_flag.output + by_key.output
    flag, key = json.loads(by_flag.stdout), json.loads(by_key.stdout)
    assert flag["samples"] == 2001 and flag["metrics"] == key["metrics"]


@pytest.mark.parametrize("value", ["0", "-0.001", "0.5"])
def test_a_sample_time_out_of_range_is_one_line(value: str) -> None:
    _one_line_error(["sim", "--sample-time", value], "--sample-time: sample_time_s must be in")


def test_up_refuses_to_replace_a_recording_before_any_process_starts(tmp_path: Path) -> None:
    kept = tmp_path / "run.mcap"
    kept.write_bytes(b"a user's recording")
    _one_line_error(["up", "--record", str(kept)], "(give --overwrite to replace it)")
    assert kept.read_bytes() == b"a user's recording"
    (tmp_path / "seg-001.mcap").write_bytes(b"a segment")
    _one_line_error(["up", "--record", str(tmp_path / "seg.mcap")], "seg-001.mcap exists")


def test_up_refuses_a_place_it_cannot_write_before_any_process_starts() -> None:
    _one_line_error(["up", "--record", "/proc/x.mcap"], "--record: cannot write in /proc")


@pytest.mark.parametrize("command", [["compare"], ["report", "run.mcap"]])
def test_out_naming_a_file_is_one_line(tmp_path: Path, command: list[str]) -> None:
    taken = tmp_path / "taken"
    taken.write_text("not a folder")
    recording = tmp_path / "run.mcap"  # lab report reads it before it writes
    if command[0] == "report":
        from lab.core import messages as m
        from lab.recording import RecordingWriter

        with RecordingWriter(recording) as w:
            w.start({"controller": "pid", "trajectory": "circle"}, time_ns=0)
            for k in range(10):
                state = m.RigState(m.Time(0, k), k, k * 1e-3, (0.3, 0.9), (0, 0))
                w.write(m.key(m.RigState, "r1"), m.encode(state), k)
        command = ["report", str(recording)]
    _one_line_error([*command, "--out", str(taken)], f"--out: {taken} is a file")
    assert taken.read_text() == "not a folder"
