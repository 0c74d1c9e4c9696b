"""How a run is recorded: the recorder's options, resolved once from ``[record]`` and the
command line (`lab up` passes them to `lab daemon recorder`)."""

from __future__ import annotations

import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from lab.config import RecordConfig
from lab.errors import ConfigError
from lab.recording.segments import SegmentedWriter
from lab.recording.writer import RecordingWriter

if TYPE_CHECKING:
    from lab.recording.capture import WindowedWriter
    from lab.runplan import RunPlan

SNAPSHOT = "recorder/snapshot"
"""The key (under ``lab/<rig>/``) the recorder answers `lab snapshot` on."""


@dataclass(frozen=True, slots=True)
class RecordOptions:
    """How the recorder writes ``path``: chunk compression, and numbered segments
    (``segmented``) split every ``split_mb`` MB or ``split_s`` s of log time (0: never); or,
    with ``triggers``, only the windows from ``pre_s`` before to ``post_s`` after each
    sample where one held, a numbered segment each."""

    path: Path
    compression: str
    split_mb: float = 0.0
    split_s: float = 0.0
    segmented: bool = False
    restart: bool = False  # lab up restarts the recorder if it dies (segmented, then)
    triggers: tuple[str, ...] = ()
    pre_s: float = 0.0
    post_s: float = 0.0

    @classmethod
    def resolve(
        cls,
        path: Path,
        cfg: RecordConfig,
        *,
        compression: str | None = None,
        split_mb: float | None = None,
        split_s: float | None = None,
        restart: bool = False,
        triggers: tuple[str, ...] | None = None,
        pre_s: float | None = None,
        post_s: float | None = None,
    ) -> RecordOptions:
        """The config's ``[record]`` with the command line's choices over it (triggers given
        replace the configured ones)."""
        mb = cfg.split_size_mb if split_mb is None else split_mb
        sec = cfg.split_duration_s if split_s is None else split_s
        if not (mb >= 0 and sec >= 0):
            raise ConfigError(f"--split-size and --split-duration must be >= 0, got {mb}, {sec}")
        again = restart or "recorder" in cfg.restart
        when = cfg.triggers.when if not triggers else tuple(triggers)
        pre = cfg.triggers.pre_s if pre_s is None else pre_s
        post = cfg.triggers.post_s if post_s is None else post_s
        if not (pre >= 0 and post >= 0):
            raise ConfigError(f"--pre and --post must be >= 0 s, got {pre}, {post}")
        if when and (again or mb > 0 or sec > 0):
            raise ConfigError(
                "triggers record each window as its own segment: they take no --split-size, "
                "--split-duration or --restart"
            )
        segmented = again or mb > 0 or sec > 0 or bool(when)
        return cls(path, compression or cfg.compression, mb, sec, segmented, again, when, pre, post)

    def argv(self) -> list[str]:
        """These options as ``lab daemon recorder`` arguments."""
        args = ["--record", str(self.path), "--compression", self.compression]
        args += ["--split-size", repr(self.split_mb), "--split-duration", repr(self.split_s)]
        for text in self.triggers:
            args += ["--trigger", text]
        if self.triggers:  # segmented, as windows are
            return [*args, "--pre", repr(self.pre_s), "--post", repr(self.post_s)]
        return args + (["--segmented"] if self.segmented else [])

    def check(self, plan: RunPlan) -> None:
        """ConfigError, one line, if a trigger does not compile for a run of ``plan``."""
        if self.triggers:
            from lab.recording.capture import compile_triggers

            compile_triggers(self.triggers, plan.topics())

    def writer(
        self, plan: RunPlan | None = None
    ) -> RecordingWriter | SegmentedWriter | WindowedWriter:
        """The writer of these options for a run of ``plan`` (which triggers need)."""

        def make(path: Path) -> RecordingWriter:
            return RecordingWriter(path, compression=self.compression)

        if self.triggers:
            if plan is None:
                raise ValueError("a windowed writer needs the run's plan")
            from lab.recording.capture import WindowedWriter, compile_triggers

            dt, links = plan.dt, plan.config.rig.links
            return WindowedWriter(
                self.path,
                make,
                compile_triggers(self.triggers, plan.topics()),
                round(self.pre_s / dt),
                round(self.post_s / dt),
                dt,
                (links.boom_length_m, links.arm_length_m),
            )
        if not self.segmented:
            return make(self.path)
        return SegmentedWriter(
            self.path,
            make,
            split_bytes=round(self.split_mb * 1e6) or None,
            split_ns=round(self.split_s * 1e9) or None,
        )


def claim(path: Path, option: str, overwrite: bool, also: Iterable[Path] = ()) -> None:
    """Make ``path``'s folder and show it writable; refuse a file already at ``path`` (or at
    ``also``: its segments) unless ``overwrite``, which removes them. ConfigError, one line
    naming ``option``, for each: a user's recording is never replaced in silence."""
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{option}: cannot create {folder}: {exc.strerror}") from None
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".lab-write-check-"):
            pass
    except OSError as exc:
        raise ConfigError(f"{option}: cannot write in {folder}: {exc.strerror}") from None
    there = [p for p in (path, *also) if p.exists()]
    if there and not overwrite:
        more = f" and {len(there) - 1} more" if len(there) > 1 else ""
        raise ConfigError(f"{option}: {there[0]}{more} exists (give --overwrite to replace it)")
    for old in there:
        old.unlink()
