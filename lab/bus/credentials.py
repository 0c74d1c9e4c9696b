"""A rig's credentials: the one user name and password its sessions authenticate with.

They live in a file readable only by its owner, one ``user:password`` line: the form of
zenoh's user/password dictionary, so the same file is the ``dictionary_file`` every listening
session checks links against. ``[bus] credentials = ""`` (the default) means the rig's own
file, ``$XDG_CONFIG_HOME/lab/credentials/<rig>`` (``~/.config`` without it), made on first
use; another host of the rig uses a copy of it, at the same place or named by
``[bus] credentials = FILE``. A rig renamed by ``--rig`` keeps the configured rig's
(``bus.config.with_rig``). No zenoh here.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from dataclasses import dataclass, field
from pathlib import Path

from lab.errors import ConfigError

PASSWORD_BYTES = 32  # of randomness; written URL-safe base64 (43 characters, no ':')


@dataclass(frozen=True, slots=True)
class Credentials:
    """A user name and password, and the file that holds them (zenoh's dictionary)."""

    user: str
    password: str = field(repr=False)
    path: Path


def default_path(rig: str) -> Path:
    """Where the credentials of ``rig`` are kept when ``[bus] credentials`` names no file."""
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "lab" / "credentials" / rig


def load(configured: str, rig: str) -> Credentials:
    """The credentials of ``rig``: from ``configured`` (a path), or the rig's own file. A rig's
    own file (``default_path``, also when configured by that path) is made if absent.

    ConfigError (one line) if another file is missing, or the file is unreadable, readable by
    others, or not one ``user:password`` line.
    """
    path = Path(configured).expanduser() if configured else default_path(rig)
    if not path.exists() and path == default_path(path.name):  # a rig's own file: make it
        _make(path, f"lab-{path.name}")
    try:
        mode = path.stat().st_mode
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(
            f"credentials file not found: {path} (copy the rig's from its first host)"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read credentials file {path}: {exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"credentials file {path} is open to others: chmod 600 {path}")
    return _parse(text, path)


def _parse(text: str, path: Path) -> Credentials:
    """The one entry of a zenoh dictionary file (blank lines ignored, as zenoh does)."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    user, sep, password = lines[0].partition(":") if len(lines) == 1 else ("", "", "")
    user, password = user.strip(), password.strip()
    if not (sep and user and password):
        raise ConfigError(f"credentials file {path}: expected one line user:password")
    return Credentials(user, password, path)


def _make(path: Path, user: str) -> None:
    """Write new credentials for ``user`` at ``path`` (0600, its folder 0700), atomically.

    Another process making them at the same moment wins or loses the link: either way the
    file is complete once it exists.
    """
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    draft = path.with_name(f".{path.name}.{os.getpid()}")
    fd = os.open(draft, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(f"{user}:{secrets.token_urlsafe(PASSWORD_BYTES)}\n")
        with contextlib.suppress(FileExistsError):
            os.link(draft, path)
    finally:
        draft.unlink()
