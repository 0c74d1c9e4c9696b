"""How a run is recorded: the recorder's options, resolved once from ``[record]`` and the
command line (`lab up` passes them to `lab daemon recorder`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lab.config import RecordConfig
from lab.errors import ConfigError
from lab.recording.segments import SegmentedWriter
from lab.recording.writer import RecordingWriter


@dataclass(frozen=True, slots=True)
class RecordOptions:
    """How the recorder writes ``path``: chunk compression, and numbered segments
    (``segmented``) split every ``split_mb`` MB or ``split_s`` s of log time (0: never)."""

    path: Path
    compression: str
    split_mb: float = 0.0
    split_s: float = 0.0
    segmented: bool = False
    restart: bool = False  # lab up restarts the recorder if it dies (segmented, then)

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
    ) -> RecordOptions:
        """The config's ``[record]`` with the command line's choices over it."""
        mb = cfg.split_size_mb if split_mb is None else split_mb
        sec = cfg.split_duration_s if split_s is None else split_s
        if not (mb >= 0 and sec >= 0):
            raise ConfigError(f"--split-size and --split-duration must be >= 0, got {mb}, {sec}")
        again = restart or "recorder" in cfg.restart
        return cls(path, compression or cfg.compression, mb, sec, again or mb > 0 or sec > 0, again)

    def argv(self) -> list[str]:
        """These options as ``lab daemon recorder`` arguments."""
        args = ["--record", str(self.path), "--compression", self.compression]
        args += ["--split-size", repr(self.split_mb), "--split-duration", repr(self.split_s)]
        return args + (["--segmented"] if self.segmented else [])

    def writer(self) -> RecordingWriter | SegmentedWriter:
        def make(path: Path) -> RecordingWriter:
            return RecordingWriter(path, compression=self.compression)

        if not self.segmented:
            return make(self.path)
        return SegmentedWriter(
            self.path,
            make,
            split_bytes=round(self.split_mb * 1e6) or None,
            split_ns=round(self.split_s * 1e9) or None,
        )
