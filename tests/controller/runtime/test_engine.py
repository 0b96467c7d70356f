"""The cyclic engine on the simulated clock: one begin/end per bus and cycle, deadline
scheduling, overruns counted, late periods skipped (never burst), GC frozen in the loop."""

from __future__ import annotations

import gc

import pytest

from hobsync.controller.errors import ControllerError
from hobsync.controller.runtime.engine import Cycle, CyclicEngine, SimClock, WallClock
from hobsync.drivers.base import Bus

PERIOD_S = 0.002


class RecordingBus(Bus):
    """A bus with no drives that records the engine's calls (the engine's own contract)."""

    def __init__(self) -> None:
        super().__init__("recording")
        self.calls: list[tuple[str, int]] = []

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def begin_cycle(self, cycle: int, timeout_s: float) -> None:
        self.calls.append(("begin", cycle))

    def end_cycle(self, cycle: int) -> None:
        self.calls.append(("end", cycle))


def test_one_begin_and_end_per_bus_and_cycle_in_order() -> None:
    buses = [RecordingBus(), RecordingBus()]
    seen: list[Cycle] = []
    eng = CyclicEngine(buses, PERIOD_S, SimClock())
    eng.run(lambda c: seen.append(c) or len(seen) < 10)
    assert [c.n for c in seen] == list(range(1, 11))
    for bus in buses:
        assert bus.calls == [(k, n) for n in range(1, 11) for k in ("begin", "end")]
    assert [round(c.t_s / PERIOD_S) for c in seen] == list(range(10))
    assert eng.stats.overruns == 0 and eng.stats.skipped_periods == 0


def test_sim_clock_advances_exactly_one_period_per_cycle() -> None:
    clock = SimClock()
    eng = CyclicEngine([RecordingBus()], PERIOD_S, clock)
    eng.run(lambda c: True, max_cycles=1000)
    # the clock waits for the deadline of cycle k before running it: 999 periods passed
    assert clock.now_ns == 999 * 2_000_000


def test_overrun_is_counted_and_late_periods_are_skipped_not_burst() -> None:
    clock = SimClock()
    seen: list[Cycle] = []

    def step(c: Cycle) -> bool:
        seen.append(c)
        if c.n == 5:
            clock.advance(0.050)  # a 50 ms stall inside cycle 5
        return c.n < 12

    eng = CyclicEngine([RecordingBus()], PERIOD_S, clock)
    st = eng.run(step)
    assert st.overruns == 1
    # cycle 5 ran for deadline 4 (t = 8 ms) and ended at 58 ms: deadlines 5..28 are gone
    assert seen[5].skipped == 24 and seen[5].deadline == 29
    assert st.skipped_periods == 24
    # after the stall the cycles are one period apart again: no burst
    assert [c.deadline for c in seen[5:]] == list(range(29, 29 + 7))
    assert [c.skipped for c in seen[6:]] == [0] * 6


def test_consecutive_overruns_counted() -> None:
    clock = SimClock()

    def step(c: Cycle) -> bool:
        if 3 <= c.n <= 8:
            clock.advance(0.0025)  # 2.5 ms of work in a 2 ms period
        return c.n < 10

    eng = CyclicEngine([RecordingBus()], PERIOD_S, clock)
    worst = 0

    def watch(c: Cycle) -> bool:
        nonlocal worst
        worst = max(worst, eng.stats.consecutive_overruns)
        return step(c)

    st = eng.run(watch)
    assert st.overruns == 6
    assert worst == 6  # seen at the start of cycle 9: cycles 3..8 all overran
    assert st.consecutive_overruns == 0  # cycles 9, 10 were on time again
    assert st.skipped_periods >= 1


def test_gc_frozen_and_disabled_in_the_loop_and_restored() -> None:
    states: list[bool] = []
    assert gc.isenabled()
    CyclicEngine([RecordingBus()], PERIOD_S, SimClock()).run(
        lambda c: states.append(gc.isenabled()) or c.n < 3
    )
    assert states == [False, False, False]
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_step_error_still_closes_the_cycle_and_restores_gc() -> None:
    bus = RecordingBus()

    def step(c: Cycle) -> bool:
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        CyclicEngine([bus], PERIOD_S, SimClock()).run(step)
    assert bus.calls == [("begin", 1), ("end", 1)]
    assert gc.isenabled()


def test_bad_period_refused() -> None:
    with pytest.raises(ControllerError, match="period"):
        CyclicEngine([], 0.0, SimClock())


def test_wall_clock_waits_until_the_deadline() -> None:
    clock = WallClock()
    t = clock.now_s() + 0.003
    clock.sleep_until(t)
    assert clock.now_s() >= t


class LockstepRecordingBus(RecordingBus):
    """A RecordingBus that offers lockstep and records the switches."""

    def __init__(self, can: bool = True) -> None:
        super().__init__()
        self.can = can
        self.clock_fn = None

    def enter_lockstep(self, now_s) -> bool:  # type: ignore[no-untyped-def]
        self.calls.append(("enter", 0))
        self.clock_fn = now_s
        return self.can

    def leave_lockstep(self) -> None:
        self.calls.append(("leave", 0))


def test_lockstep_is_entered_and_left_around_a_simulated_clock_run_only() -> None:
    clock = SimClock()
    bus, other = LockstepRecordingBus(), LockstepRecordingBus(can=False)
    eng = CyclicEngine([bus, other, RecordingBus()], PERIOD_S, clock)
    eng.run(lambda c: c.n < 3)
    assert eng.lockstep_buses == 1
    assert bus.calls == [("enter", 0)] + [(k, n) for n in (1, 2, 3) for k in ("begin", "end")] + [
        ("leave", 0)
    ]
    assert other.calls[0] == ("enter", 0) and ("leave", 0) not in other.calls  # it declined
    assert bus.clock_fn is not None and bus.clock_fn() == clock.now_s()  # the engine's clock

    def boom(c: Cycle) -> bool:
        raise RuntimeError("step failed")

    bus.calls.clear()
    with pytest.raises(RuntimeError, match="step failed"):
        CyclicEngine([bus], PERIOD_S, SimClock()).run(boom)
    assert bus.calls[-1] == ("leave", 0)  # left also when the run ends in an error

    wall_bus = LockstepRecordingBus()
    wall = CyclicEngine([wall_bus], PERIOD_S, WallClock())
    wall.run(lambda c: c.n < 2)
    assert wall.lockstep_buses == 0 and ("enter", 0) not in wall_bus.calls


def test_paced_sim_clock_is_never_ahead_of_the_wall_and_does_not_burst_after_a_lag() -> None:
    """The service's clock on the simulators: simulated time t is not reached before t of
    wall time has passed (a lower bound: robust on a loaded host), the simulated time stays
    exact, and after the host fell behind by more than PACE_MAX_LAG_S the pace is
    re-anchored instead of catching up in a burst."""
    import time

    from hobsync.controller.runtime.engine import PACE_MAX_LAG_S, PacedSimClock

    clock = PacedSimClock()
    period = 0.002
    clock.sleep_until(0.0)
    w0 = time.perf_counter()
    for k in range(1, 51):
        clock.sleep_until(k * period)
        assert time.perf_counter() - w0 >= k * period - 1e-4
    assert clock.now_s() == pytest.approx(50 * period, abs=1e-12)
    time.sleep(PACE_MAX_LAG_S * 3)  # the host falls behind
    clock.sleep_until(51 * period)  # re-anchored here
    assert clock.lag_s < PACE_MAX_LAG_S
    w1 = time.perf_counter()
    for k in range(52, 72):
        clock.sleep_until(k * period)
    # the 20 periods after the lag took their own time again: no burst to catch up
    assert time.perf_counter() - w1 >= 20 * period - 1e-3
