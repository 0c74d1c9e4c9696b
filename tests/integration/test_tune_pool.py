"""`lab tune` on a process pool: the same gains as in one process, for the same seed."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from conftest import Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

RUN_TIMEOUT_S = 300.0


def tuned(children: Children, workers: int) -> dict[str, object]:
    child = children.run(
        [
            sys.executable,
            "-m",
            "lab",
            "tune",
            "-c",
            "fpid",
            "--model",
            "reduced",
            "--evaluations",
            "16",
            "--seed",
            "5",
            "--workers",
            str(workers),
            "--json",
        ]
    )
    line = child.expect('"tuned"', RUN_TIMEOUT_S)
    assert child.proc.wait(RUN_TIMEOUT_S) == 0, child.stderr_tail()
    return dict(json.loads(line))


def test_a_pool_of_two_finds_what_one_process_finds(children: Children) -> None:
    pooled, alone = tuned(children, 2), tuned(children, 1)
    assert pooled["workers"] == 2 and alone["workers"] == 1
    assert pooled["tuned"] == alone["tuned"] and pooled["evaluations"] == alone["evaluations"]
    assert pooled["after"] == alone["after"]
