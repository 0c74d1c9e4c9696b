"""What the bench scripts share: the rows each prints with ``--json`` (which
``bench/run_all.py`` tabulates), and the environment of the lab processes they start (the
credentials of their throwaway rigs in a temp folder, not the user's).

A row is one figure: what was measured, the lab's figure, the baseline measured beside it in
the same run, and their ratio (all strings, formatted by the script that measured them).
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def ab_arguments(doc: str, duration_s: float, pairs: int) -> argparse.Namespace:
    """The options of an A B A B script of realtime runs: ``--duration`` (s of each run),
    ``--pairs`` and ``--json``, with these defaults; ``doc``'s first line describes it."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--duration", type=float, default=duration_s, help="s of each run")
    ap.add_argument("--pairs", type=int, default=pairs, help="A B pairs")
    ap.add_argument("--json", action="store_true")
    return ap.parse_args()


def row(what: str, lab: str, baseline: str, ratio: str) -> dict[str, str]:
    """One line of the table."""
    return {"what": what, "lab": lab, "baseline": baseline, "ratio": ratio}


def emit(rows: list[dict[str, str]], **data: Any) -> None:
    """Print the script's one JSON object: its ``rows`` and whatever else it measured."""
    sys.stdout.write(json.dumps({"rows": rows, **data}) + "\n")


def lab_env(**extra: str) -> dict[str, str]:
    """This environment with the checkout first on PYTHONPATH (``python -m lab`` runs it),
    after ``private_credentials``."""
    private_credentials()
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, **extra}


_CONFIG_HOME: list[str] = []  # the folder of private_credentials, once made


def private_credentials() -> None:
    """Keep the credentials of the rigs this process makes (bench rigs are named by pid) in a
    temp folder removed at its exit: XDG_CONFIG_HOME for it and the lab processes it starts."""
    if not _CONFIG_HOME:
        _CONFIG_HOME.append(tempfile.mkdtemp(prefix="lab-bench-config-"))
        atexit.register(shutil.rmtree, _CONFIG_HOME[0], True)
        os.environ["XDG_CONFIG_HOME"] = _CONFIG_HOME[0]
