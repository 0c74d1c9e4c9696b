"""The device's loop logic on synthetic clocks: deadlines, late commands, watchdog, soft limits,
e-stop, statistics."""

from __future__ import annotations

import numpy as np
import pytest

from lab import config
from lab.core.device import DeviceLoop, LockstepTimeout
from lab.core.durations import HISTOGRAM_EDGES_US
from lab.core.messages import EventKind, Notice

MS = 1_000_000  # ns
T = 1 * MS  # sample period
T0 = 5_000 * MS  # steady clock at the start
W0 = 1_700_000_000_000 * MS  # wall clock at the start
BOUNDS = np.radians([[-15.0, 73.0], [-18.0, 83.0]])  # soft limits [joint, (min, max)], rad
INSIDE = np.radians([20.0, 60.0])  # encoder angles well inside them


def realtime(samples: int = 100, watchdog_ms: float = 50.0) -> DeviceLoop:
    loop = DeviceLoop(
        samples,
        T,
        realtime=True,
        command_deadline=0.8,
        watchdog_ms=watchdog_ms,
        lockstep_timeout_s=2.0,
        bounds=BOUNDS,
    )
    loop.start(T0, W0)
    return loop


def lockstep(samples: int = 100) -> DeviceLoop:
    loop = DeviceLoop(
        samples,
        T,
        realtime=False,
        command_deadline=0.8,
        watchdog_ms=50.0,
        lockstep_timeout_s=2.0,
        bounds=BOUNDS,
    )
    loop.start(T0, W0)
    return loop


def sample(
    loop: DeviceLoop,
    k: int,
    command: tuple[float, float] | None,
    latency_ns: int = 300_000,
    angle: np.ndarray = INSIDE,
) -> Notice | None:
    """Sample k on time: state out at its tick, command k (if any) ``latency_ns`` later, the
    encoder at ``angle``; its one event, if any."""
    notices = sample_all(loop, k, command, latency_ns, angle)
    assert len(notices) <= 1, notices
    return notices[0] if notices else None


def sample_all(
    loop: DeviceLoop,
    k: int,
    command: tuple[float, float] | None,
    latency_ns: int = 300_000,
    angle: np.ndarray = INSIDE,
) -> tuple[Notice, ...]:
    """As :func:`sample`, every event of the sample."""
    sent = W0 + k * T
    loop.sent(k, T0 + k * T, sent)
    if command is not None:
        assert loop.command(k, command, sent + latency_ns)
    return loop.close(sent + int(0.8 * T), angle)


def test_realtime_command_is_due_at_its_tick_plus_the_deadline() -> None:
    loop = realtime()
    assert loop.sent(0, T0 + 123, W0) == T0 + int(0.8 * T)
    assert loop.sent(7, T0 + 7 * T + 456, W0 + 7 * T) == T0 + 7 * T + int(0.8 * T)
    assert loop.tick_ns(8) == T0 + 8 * T


def test_lockstep_command_is_due_the_timeout_after_the_state() -> None:
    loop = lockstep()
    assert loop.sent(3, T0 + 42 * T, W0) == T0 + 42 * T + 2_000 * MS


def test_a_command_on_time_is_held() -> None:
    loop = realtime()
    assert sample(loop, 0, (0.25, -0.5)) is None
    np.testing.assert_array_equal(loop.duty, [0.25, -0.5])
    assert loop.late == 0


def test_a_command_of_another_sample_is_not_taken() -> None:
    loop = realtime()
    sample(loop, 0, (0.1, 0.1))
    loop.sent(1, T0 + T, W0 + T)
    assert not loop.command(0, (0.9, 0.9), W0 + T + 10)  # a stale one
    assert not loop.command(2, (0.8, 0.8), W0 + T + 20)  # one from ahead
    assert loop.command(1, (0.2, 0.3), W0 + T + 30)
    loop.close(W0 + T + 40, INSIDE)
    np.testing.assert_array_equal(loop.duty, [0.2, 0.3])


def test_a_late_command_is_counted_and_the_previous_duty_held() -> None:
    loop = realtime()
    sample(loop, 0, (0.25, -0.5))
    assert sample(loop, 1, None) is None  # 1 ms of silence: far from the watchdog
    np.testing.assert_array_equal(loop.duty, [0.25, -0.5])
    sample(loop, 2, (0.3, 0.3))
    sample(loop, 3, None)
    assert loop.late == 2
    np.testing.assert_array_equal(loop.duty, [0.3, 0.3])


def test_the_watchdog_trips_after_silence_and_clears_on_a_command() -> None:
    loop = realtime(watchdog_ms=10.0)
    sample(loop, 0, (0.5, 0.5))  # the last command: 0.3 ms after W0
    notices = {k: sample(loop, k, None) for k in range(1, 20)}
    # sample k closes at W0 + (k + 0.8) ms: silence 10.5 ms first exceeds 10 ms at k = 10
    tripped = {k: n for k, n in notices.items() if n is not None}
    assert list(tripped) == [10]
    assert tripped[10].kind == EventKind.WATCHDOG and tripped[10].sample == 10
    assert tripped[10].detail["silent_ms"] == pytest.approx(10.5)
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])
    assert loop.tripped and loop.late == 19
    cleared = sample(loop, 20, (-0.2, 0.1))
    assert cleared == Notice(EventKind.WATCHDOG_CLEARED, 20)
    np.testing.assert_array_equal(loop.duty, [-0.2, 0.1])
    assert not loop.tripped and sample(loop, 21, (0.0, 0.1)) is None


def test_the_watchdog_counts_silence_from_the_start() -> None:
    loop = realtime(watchdog_ms=5.0)
    notices = [sample(loop, k, None) for k in range(10)]
    assert [k for k, n in enumerate(notices) if n is not None] == [5]  # 5.8 ms > 5 ms
    assert notices[5] is not None and notices[5].detail["silent_ms"] == pytest.approx(5.8)


def test_the_watchdog_holds_zero_until_a_command_comes() -> None:
    loop = realtime(watchdog_ms=2.0)
    sample(loop, 0, (0.7, 0.7))
    for k in range(1, 8):
        sample(loop, k, None)
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])


def test_lockstep_without_a_command_is_a_timeout() -> None:
    loop = lockstep()
    sample(loop, 0, (0.1, 0.2))
    loop.sent(1, T0 + T, W0 + T)
    with pytest.raises(LockstepTimeout, match=r"^no command for sample 1 within 2 s$"):
        loop.close(W0 + 3 * T, INSIDE)


def test_lockstep_takes_a_command_however_late() -> None:
    loop = lockstep()
    assert sample(loop, 0, (0.1, 0.2), latency_ns=1_900 * MS) is None
    assert loop.late == 0 and loop.finished().detail["latency_p50_us"] == 1_900_000.0


def test_finished_reports_the_samples_counts_and_latency_percentiles() -> None:
    loop = realtime(samples=10, watchdog_ms=1_000.0)
    for k in range(10):
        sample(loop, k, None if k in (3, 4) else (0.0, 0.0), latency_ns=(k + 1) * 10_000)
    notice = loop.finished()
    measured = [(k + 1) * 10.0 for k in range(10) if k not in (3, 4)]  # us
    assert notice.kind == EventKind.FINISHED and notice.sample == 9
    histograms = notice.detail.pop("histograms")
    assert notice.detail == {
        "samples": 10,
        "late_commands": 2,
        "missing_commands": 2,
        "latency_p50_us": float(np.percentile(measured, 50)),
        "latency_p99_us": float(np.percentile(measured, 99)),
        "latency_max_us": 100.0,
        "command_transport_p50_us": None,  # no command stamps were given
        "command_transport_p99_us": None,
        "command_transport_max_us": None,
        "wake_p50_us": None,  # the test's loop never said when it woke
        "wake_p99_us": None,
        "wake_max_us": None,
        "period_p50_us": None,
        "period_p99_us": None,
        "period_max_us": None,
    }
    edges = HISTOGRAM_EDGES_US
    expected = np.histogram(measured, edges)[0].tolist()
    assert histograms == {"latency": expected, "wake": [0] * 51, "period": [0] * 51}


def test_the_ticks_wake_up_lateness_and_period_are_kept() -> None:
    loop = realtime(samples=5, watchdog_ms=1_000.0)
    woke = [T0, T0 + T + 30_000, T0 + 2 * T + 5_000, T0 + 3 * T + 200_000, T0 + 4 * T]
    for k, at in enumerate(woke):
        loop.woke(k, at)
        sample(loop, k, (0.0, 0.0))
    detail = loop.finished().detail
    assert (detail["wake_p50_us"], detail["wake_max_us"]) == (5.0, 200.0)
    periods = [1030.0, 975.0, 1195.0, 800.0]  # us, tick to tick
    assert detail["period_p50_us"] == float(np.percentile(periods, 50))
    assert detail["period_max_us"] == 1195.0
    assert sum(detail["histograms"]["period"]) == 4 and sum(detail["histograms"]["wake"]) == 5


def test_the_command_transport_runs_from_its_stamp_to_its_arrival() -> None:
    loop = realtime(samples=4, watchdog_ms=1_000.0)
    for k in range(4):
        sent = W0 + k * T
        loop.sent(k, T0 + k * T, sent)
        put = sent + 200_000  # the controller put command k 200 us after state k
        assert loop.command(k, (0.0, 0.0), put + (k + 1) * 10_000, stamp_ns=put)
        loop.close(sent + 800_000, INSIDE)
    detail = loop.finished().detail
    transport = [10.0, 20.0, 30.0, 40.0]  # us
    assert detail["command_transport_p50_us"] == float(np.percentile(transport, 50))
    assert detail["command_transport_p99_us"] == float(np.percentile(transport, 99))
    assert detail["latency_p50_us"] == float(np.percentile([210.0, 220.0, 230.0, 240.0], 50))


def test_latency_is_taken_from_the_first_command_of_a_sample_seen() -> None:
    loop = realtime(samples=10, watchdog_ms=1_000.0)
    loop.sent(0, T0, W0)
    loop.close(W0 + 800_000, INSIDE)  # command 0 missed its deadline...
    loop.sent(1, T0 + T, W0 + T)
    assert not loop.command(0, (0.0, 0.0), W0 + 900_000)  # ...and came late: still measured
    assert not loop.command(0, (0.0, 0.0), W0 + 950_000)  # a repeat is not
    assert loop.command(1, (0.0, 0.0), W0 + T + 100_000)
    loop.close(W0 + T + 200_000, INSIDE)
    detail = loop.finished().detail
    assert (detail["late_commands"], detail["missing_commands"]) == (1, 0)
    assert (detail["latency_p50_us"], detail["latency_p99_us"]) == (
        float(np.percentile([900.0, 100.0], 50)),
        float(np.percentile([900.0, 100.0], 99)),
    )


def test_finished_after_a_stop_covers_the_samples_run() -> None:
    loop = realtime(samples=100)
    for k in range(3):
        sample(loop, k, (0.0, 0.0))
    detail = loop.finished().detail
    assert (loop.finished().sample, detail["samples"], detail["missing_commands"]) == (2, 3, 0)


def test_finished_without_any_command_has_no_latency() -> None:
    loop = realtime(samples=4, watchdog_ms=1_000.0)
    for k in range(4):
        sample(loop, k, None)
    detail = loop.finished().detail
    assert detail["latency_p50_us"] is None and detail["latency_p99_us"] is None
    assert detail["missing_commands"] == 4


def test_the_default_watchdog_zeroes_the_duty_20_samples_after_the_last_command() -> None:
    run = config.load().run
    loop = realtime(watchdog_ms=run.watchdog_ms)
    sample(loop, 0, (0.5, -0.5))
    notices = {k: sample(loop, k, None) for k in range(1, 40)}
    assert [k for k, n in notices.items() if n is not None] == [20]
    assert notices[20] is not None and notices[20].kind == EventKind.WATCHDOG
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])


def test_silence_counts_in_samples_when_the_device_catches_up() -> None:
    """Behind its schedule, the device closes samples 10 us apart: 20 samples still trip it."""
    loop = realtime(watchdog_ms=20.0)
    sample(loop, 0, (0.5, 0.5))
    tripped = []
    for k in range(1, 30):
        loop.sent(k, T0 + k * T, W0 + T + k * 10_000)
        if loop.close(W0 + T + k * 10_000, INSIDE):
            tripped.append(k)
    assert tripped == [20]
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])


def test_silence_counts_on_the_wall_clock_when_the_device_stalls() -> None:
    loop = realtime(watchdog_ms=20.0)
    sample(loop, 0, (0.5, 0.5), latency_ns=300_000)
    loop.sent(1, T0 + T, W0 + T)
    (notice,) = loop.close(W0 + 30 * MS, INSIDE)  # 30 ms later: one sample, but 29.7 ms of silence
    assert notice.kind == EventKind.WATCHDOG and notice.detail["silent_ms"] == pytest.approx(29.7)
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])


def test_only_a_fresh_command_clears_the_watchdog() -> None:
    loop = realtime(watchdog_ms=5.0)
    sample(loop, 0, (0.5, 0.5))
    for k in range(1, 6):
        sample(loop, k, None)
    assert loop.tripped
    loop.sent(6, T0 + 6 * T, W0 + 6 * T)
    assert not loop.command(5, (0.4, 0.4), W0 + 6 * T + 100)  # stale: the sample before
    assert not loop.command(7, (0.4, 0.4), W0 + 6 * T + 200)  # not this sample's either
    assert loop.close(W0 + 6 * T + 800_000, INSIDE) == ()
    assert loop.tripped
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])
    assert sample(loop, 7, (0.4, 0.3)) == Notice(EventKind.WATCHDOG_CLEARED, 7)
    np.testing.assert_array_equal(loop.duty, [0.4, 0.3])


def at(boom_deg: float, arm_deg: float) -> np.ndarray:
    return np.radians([boom_deg, arm_deg])


def test_a_duty_driving_a_joint_past_its_soft_limit_is_zeroed_on_that_joint() -> None:
    loop = realtime()
    angle = np.array([BOUNDS[0, 1], INSIDE[1]])  # the boom on its upper limit
    notice = sample(loop, 0, (0.5, 0.3), angle=angle)
    np.testing.assert_array_equal(loop.duty, [0.0, 0.3])
    assert notice == Notice(
        EventKind.LIMIT,
        0,
        {"joint": "boom", "angle_rad": BOUNDS[0, 1], "limit_rad": BOUNDS[0, 1], "duty": 0.5},
    )
    assert sample(loop, 1, (-0.2, 0.3), angle=angle) is None  # back into the range: it passes
    np.testing.assert_array_equal(loop.duty, [-0.2, 0.3])


def test_the_lower_limits_hold_negative_duty_on_either_joint() -> None:
    loop = lockstep()
    notices = sample_all(loop, 0, (-0.5, -0.25), angle=at(-16.0, -19.0))  # both past their minima
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])
    assert [(n.kind, n.detail["joint"], n.detail["duty"]) for n in notices] == [
        (EventKind.LIMIT, "boom", -0.5),
        (EventKind.LIMIT, "arm", -0.25),
    ]
    assert notices[1].detail["limit_rad"] == BOUNDS[1, 0]
    assert notices[1].detail["angle_rad"] == pytest.approx(np.radians(-19.0))
    assert sample(loop, 1, (0.5, 0.25), angle=at(-16.0, -19.0)) is None
    np.testing.assert_array_equal(loop.duty, [0.5, 0.25])


def test_a_limit_event_comes_once_while_the_duty_presses_into_the_limit() -> None:
    loop = realtime(watchdog_ms=1_000.0)
    past, inside = at(20.0, 83.5), at(20.0, 82.9)  # the arm past its maximum, and just inside
    kinds = [sample(loop, 0, (0.0, 0.6), angle=past)]
    kinds.append(sample(loop, 1, (0.0, 0.7), angle=past))  # still pressing: held, no event
    kinds.append(sample(loop, 2, (0.0, 0.7), angle=inside))  # drifted inside: applied
    np.testing.assert_array_equal(loop.duty, [0.0, 0.7])
    kinds.append(sample(loop, 3, None, angle=past))  # the held command is held at the limit
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])
    kinds.append(sample(loop, 4, (0.0, -0.1), angle=past))  # it lets go
    kinds.append(sample(loop, 5, (0.0, 0.2), angle=past))  # and presses again
    assert [None if n is None else (n.kind, n.sample) for n in kinds] == [
        (EventKind.LIMIT, 0),
        None,
        None,
        None,
        None,
        (EventKind.LIMIT, 5),
    ]


def test_an_estop_zeroes_both_joints_from_the_sample_not_closed_to_the_end() -> None:
    loop = realtime(watchdog_ms=5.0)
    sample(loop, 0, (0.5, -0.5))
    sent = W0 + T
    loop.sent(1, T0 + T, sent)
    assert loop.command(1, (0.6, -0.6), sent + 300_000)
    assert loop.estop("estop") == Notice(EventKind.ESTOPPED, 1, {"by": "estop"})
    assert loop.close(sent + 800_000, INSIDE) == ()
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])
    for k in range(2, 20):  # fresh commands, a watchdog trip and its clearing: zero throughout
        sample(loop, k, None if 5 <= k < 12 else (0.7, 0.7))
        np.testing.assert_array_equal(loop.duty, [0.0, 0.0])
    assert loop.estop("operator") == Notice(EventKind.ESTOPPED, 1, {"by": "operator"})


def test_an_estop_before_the_start_holds_from_sample_0() -> None:
    loop = lockstep()
    assert loop.estop("estop").sample == 0
    assert sample(loop, 0, (0.5, 0.5), angle=at(73.5, 60.0)) is None  # zero: no limit to report
    np.testing.assert_array_equal(loop.duty, [0.0, 0.0])


def test_realtime_says_every_half_second_how_the_loop_goes_so_far() -> None:
    loop = realtime(samples=1200, watchdog_ms=1000.0)
    said = {}
    for k in range(1200):
        late = k % 100 == 7  # one command in a hundred missed
        latency = 100_000 + (k % 50) * 10_000  # 100 .. 590 us, evenly
        for n in sample_all(loop, k, None if late else (0.1, 0.1), latency):
            said[n.sample] = n
    assert list(said) == [499, 999] and all(n.kind == EventKind.PROGRESS for n in said.values())
    first = said[499].detail
    assert first["samples"] == 500 and first["late_commands"] == 5
    # the p99 of the 400 samples before the last 100, late ones left out: 590 us, to 10 us
    assert first["latency_p99_us"] == 600.0
    assert said[999].detail["late_commands"] == 10


def test_lockstep_says_no_progress() -> None:
    loop = lockstep(samples=1200)
    assert not [n for k in range(1200) for n in sample_all(loop, k, (0.1, 0.1))]
