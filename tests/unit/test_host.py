"""The host's steal share from two readings of /proc/stat."""

from __future__ import annotations

import pytest

from lab.core.host import CpuTimes, cpu_times, steal_share

STAT = """cpu  {user} 10 300 5000 20 0 5 {steal} 0 0
cpu0 1 2 3 4 5 6 7 8 0 0
intr 12345
"""


def test_the_steal_share_is_the_host_s_part_of_the_cpus_time_between_two_readings() -> None:
    before = cpu_times(STAT.format(user=1000, steal=100))
    after = cpu_times(STAT.format(user=1300, steal=200))
    assert before == CpuTimes(100, 1000 + 10 + 300 + 5000 + 20 + 0 + 5 + 100)
    assert steal_share(before, after) == pytest.approx(100 / 400)


@pytest.mark.parametrize("text", ["", "intr 5\n", "cpu 1 2 3\n"])
def test_no_aggregate_line_gives_no_reading(text: str) -> None:
    assert cpu_times(text) is None
    assert steal_share(cpu_times(text), CpuTimes(0, 10)) is None


def test_no_time_between_the_readings_gives_no_share() -> None:
    same = CpuTimes(5, 100)
    assert steal_share(same, same) is None
