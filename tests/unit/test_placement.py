"""Placement of a run's processes: which CPUs the loop pair gets, and which the rest."""

from __future__ import annotations

import dataclasses
import os

import pytest

from lab.config import RunConfig, build, load_section, raw
from lab.errors import ConfigError
from lab.runtime.placement import CPUS_ENV, allowed, split

RUN = load_section("run", RunConfig)


def test_auto_gives_the_loop_pair_the_last_cpu_and_the_rest_the_others() -> None:
    assert split("auto", {0, 1}) == ({1}, {0})
    assert split("auto", {0, 2, 5, 7}) == ({7}, {0, 2, 5})


def test_auto_on_one_cpu_and_none_place_nothing() -> None:
    assert split("auto", {3}) is None
    assert split("none", {0, 1, 2}) is None


def test_a_list_keeps_the_cpus_it_may_use_and_leaves_the_others_to_the_rest() -> None:
    assert split((2, 3), {0, 1, 2, 3}) == ({2, 3}, {0, 1})
    assert split((1, 9), {0, 1}) == ({1}, {0})
    assert split((9,), {0, 1}) is None  # names none of the allowed CPUs
    assert split((0, 1), {0, 1}) == ({0, 1}, {0, 1})  # nothing left: the rest share them


def test_the_defaults_are_auto_and_the_default_policy() -> None:
    assert (RUN.cpus, RUN.realtime_priority) == ("auto", 0)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("cpus", "all", "cpus"),
        ("cpus", [-1], "cpus"),
        ("cpus", [], "cpus"),
        ("realtime_priority", 100, "realtime_priority"),
    ],
)
def test_bad_placement_config_is_one_config_error(field: str, value: object, message: str) -> None:
    table = dict(raw()["run"], **{field: value})
    with pytest.raises(ConfigError, match=message):
        build(RunConfig, table, "run")


def test_a_config_may_name_the_cpus() -> None:
    cfg = dataclasses.replace(RUN, cpus=(1,))
    assert split(cfg.cpus, {0, 1}) == ({1}, {0})


def test_the_allowed_cpus_are_fixed_at_the_first_look_for_later_runs_and_children(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(CPUS_ENV, raising=False)
    first = allowed()
    if first is None:
        pytest.skip("no CPU affinity on this system")
    assert os.environ[CPUS_ENV] == ",".join(map(str, sorted(first)))
    monkeypatch.setenv(CPUS_ENV, "0,3")  # as a child of lab up sees it, or a second run
    assert allowed() == {0, 3}
