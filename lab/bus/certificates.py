"""A rig's TLS certificates (``lab certificates``), made with the ``openssl`` command.

One certificate authority per rig signs one certificate that every session of the rig shows
(``[bus.tls]``, lab.bus.session): like the rig's password, it is copied to each host of the
rig. The CA's key signs nothing else and may then be kept off the rig's hosts. Keys are
EC P-256, every file 0600; the certificates are valid ``DAYS`` days.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from lab.errors import ConfigError

DAYS = 3650
FILES = ("ca.pem", "ca.key", "rig.pem", "rig.key")
_KEY = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
_USE = (
    "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
)


def make(folder: Path, rig: str) -> dict[str, Path]:
    """Write the CA and the rig's certificate into ``folder``; their paths by file name.

    ConfigError (one line) if ``openssl`` is missing or fails, or a file would be replaced.
    """
    openssl = shutil.which("openssl")
    if openssl is None:
        raise ConfigError("lab certificates needs the openssl command (not found on PATH)")
    paths = {name: folder / name for name in FILES}
    taken = [str(p) for p in paths.values() if p.exists()]
    if taken:
        raise ConfigError(f"{taken[0]} exists: choose another folder, or remove the old files")
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    private = os.umask(0o077)  # the keys are never readable by others, not even at first
    try:
        _openssl(openssl, paths, rig)
    finally:
        os.umask(private)
    return paths


def _openssl(openssl: str, paths: dict[str, Path], rig: str) -> None:
    with tempfile.TemporaryDirectory() as scratch:
        request, use = Path(scratch) / "rig.csr", Path(scratch) / "use.cnf"
        use.write_text(_USE)
        ca, ca_key, cert, key = (str(paths[n]) for n in FILES)
        days, serial = ["-days", str(DAYS)], ["-CAserial", str(Path(scratch) / "ca.srl")]
        make_ca = ["req", "-x509", *_KEY, "-keyout", ca_key, "-out", ca, *days]
        ask = ["req", *_KEY, "-keyout", key, "-out", str(request)]
        sign = ["x509", "-req", "-in", str(request), "-CA", ca, "-CAkey", ca_key, "-out", cert]
        for argv in (
            [*make_ca, "-subj", f"/CN=lab rig {rig} CA"],
            [*ask, "-subj", f"/CN=lab rig {rig}"],
            [*sign, "-CAcreateserial", *serial, *days, "-extfile", str(use)],
        ):
            done = subprocess.run([openssl, *argv], capture_output=True, text=True, check=False)
            if done.returncode != 0:
                why = (done.stderr.strip().splitlines() or ["no message"])[-1]
                raise ConfigError(f"openssl {argv[0]} failed: {why}")
