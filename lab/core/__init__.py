"""Pure maths and loop logic of the lab: numpy and numba, no clock (times are arguments), no bus.

Numba kernels here are cached on disk (``cache=True``). Numba invalidates a cached function
only when its own file changes, yet kernels inline kernels of other modules (the loop inlines
the rig and the controllers), so an edit to one module could leave stale machine code in
another's cache. The cache directory is therefore keyed by a hash of every source file of
this package: any edit starts a fresh cache. It lives under ``$NUMBA_CACHE_DIR`` if set,
else ``$XDG_CACHE_HOME/lab/numba`` (default ``~/.cache/lab/numba``).
"""

import hashlib
import os
from pathlib import Path

import numba

JOINTS = ("boom", "arm")
"""Joint names, in the order of every two-element array in lab: index 0 boom, 1 arm."""


def _cache_dir() -> str:
    digest = hashlib.sha256()
    for source in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(source.name.encode() + b"\0" + source.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "lab", "numba"
    )
    return os.path.join(base, digest.hexdigest()[:16])


numba.config.CACHE_DIR = _cache_dir()
