"""Optional TLS: `lab certificates` makes the rig's CA and certificate, and a run on tls/
endpoints with ``[bus.tls]`` links only sessions that show a certificate the rig's CA signed.

Every process is real and on loopback; the certificates are made by the `lab certificates`
command (openssl; the tests skip without it).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from test_up import RUN_TIMEOUT_S, STOP_TIMEOUT_S, assert_equals_lab_sim, wait_state

from lab.bus import BusConfig, Fifo, TlsConfig, joiner, with_rig
from lab.config import load_section
from lab.core import messages as msgs

if TYPE_CHECKING:
    from collections.abc import Callable

    from conftest import Children, OpenBus

pytestmark = [
    pytest.mark.integration,
    pytest.mark.timeout(300),
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command"),
]


def certificates(folder: Path) -> TlsConfig:
    """The [bus.tls] table `lab certificates FOLDER` prints, as a TlsConfig."""
    done = subprocess.run(
        [sys.executable, "-m", "lab", "certificates", str(folder)],
        capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    table = dict(line.split(" = ") for line in done.stdout.splitlines()[1:])
    return TlsConfig(**{k: json.loads(v) for k, v in table.items()})


@pytest.fixture
def tls_hub(rig: str, tmp_path: Path, free_port: Callable[[str], int]) -> tuple[BusConfig, Path]:
    """This test's rig on a TLS hub (a free loopback port) with new certificates, and the
    config file that says so."""
    tls = certificates(tmp_path / "rig")
    port = free_port("127.0.0.1")
    path = tmp_path / "tls.toml"
    path.write_text(
        f'[bus]\nrig = "{rig}"\nlisten = ["tls/127.0.0.1:{port}"]\n'
        f'[bus.tls]\nca = "{tls.ca}"\ncertificate = "{tls.certificate}"\nkey = "{tls.key}"\n'
    )
    return with_rig(load_section("bus", BusConfig, path), rig), path


def test_lab_certificates_writes_private_files_and_refuses_to_replace_them(
    tmp_path: Path,
) -> None:
    tls = certificates(tmp_path / "rig")
    for name in ("ca.pem", "ca.key", "rig.pem", "rig.key"):
        assert (tmp_path / "rig" / name).stat().st_mode & 0o077 == 0
    assert Path(tls.key) == tmp_path / "rig" / "rig.key"
    again = subprocess.run(
        [sys.executable, "-m", "lab", "certificates", str(tmp_path / "rig")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert again.returncode == 2 and again.stderr.count("\n") == 1, again.stderr
    assert "exists" in again.stderr


def test_a_lockstep_run_over_tls_equals_lab_sim(
    children: Children, tls_hub: tuple[BusConfig, Path], tmp_path: Path
) -> None:
    hub, config = tls_hub
    record = tmp_path / "run.mcap"
    up = children.run([sys.executable, "-m", "lab", "up", "--config", str(config),
                       "--rig", hub.rig, "--mode", "lockstep", "--duration", "0.5",
                       "--controller", "fpid", "--record", str(record), "--json"])  # fmt: skip
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    out = json.loads(up.expect('"controller"', STOP_TIMEOUT_S))
    assert_equals_lab_sim(record, hub.rig, "fpid", "circle", 0.5, out)


def test_over_tls_only_the_rigs_certificate_links_and_viewers_keep_tcp(
    children: Children, sessions: OpenBus, tls_hub: tuple[BusConfig, Path], tmp_path: Path
) -> None:
    """A session with the rig's password but another CA's certificate gets no link (it hears
    nothing while the rig's own session hears 300 states); plain TCP to the hub gets none;
    a viewer on the relay's TCP port watches; `lab stop` over TLS ends the run."""
    hub, config = tls_hub
    up = children.run([sys.executable, "-m", "lab", "up", "--config", str(config),
                       "--rig", hub.rig, "--mode", "realtime", "--duration", "60",
                       "--no-record", "--json"])  # fmt: skip
    other = dataclasses.replace(hub, tls=certificates(tmp_path / "other"))
    stranger = Fifo(sessions(joiner(other)), msgs.key(msgs.RigState, hub.rig))
    wait_state(sessions(joiner(hub)), hub.rig, up, 300, RUN_TIMEOUT_S)
    assert stranger.get(0) is None  # none came while the rig's session heard 300 states

    port = int(hub.listen[0].rsplit(":", 1)[1])
    bare = subprocess.run(
        [sys.executable, "-c", PLAIN_CLIENT, f"tcp/127.0.0.1:{port}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert bare.returncode == 1, bare.stdout + bare.stderr  # no TCP listener: nothing to reach

    viewers = f"tcp/127.0.0.1:{port + 1}"
    echo = children.run([sys.executable, "-m", "lab", "echo", "rig/state", "--rig", hub.rig,
                         "--connect", viewers, "--count", "3", "--follow"])  # fmt: skip
    assert echo.expect(f"lab/{hub.rig}/rig/state sample=", RUN_TIMEOUT_S)
    assert echo.proc.wait(timeout=STOP_TIMEOUT_S) == 0

    stop = children.run([sys.executable, "-m", "lab", "stop", "--config", str(config),
                         "--rig", hub.rig])  # fmt: skip
    assert "the device stopped at sample" in stop.expect("stopped", RUN_TIMEOUT_S)
    assert up.proc.wait(timeout=STOP_TIMEOUT_S) == 0, up.stderr_tail()


PLAIN_CLIENT = r"""
import json, sys, zenoh
conf = {"mode": "client", "connect": {"endpoints": [sys.argv[1]]},
        "scouting": {"multicast": {"enabled": False}}}
try:
    zenoh.open(zenoh.Config.from_json5(json.dumps(conf))).close()
except zenoh.ZError as exc:
    print(exc)
    sys.exit(1)
"""
