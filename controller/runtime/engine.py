"""The fixed-period cyclic engine: one period, one SYNC, on a simulated or the wall clock.

Every period the engine does, for every bus of the machine::

    bus.begin_cycle(n, timeout_s)     # the actuals answering the last SYNC
    step(cycle)                       # the controller: read, monitor, plan, couple, write
    bus.end_cycle(n)                  # setpoints, then ONE SYNC (latches every axis at once)

Scheduling is by deadline: cycle ``k`` is due at ``t0 + k * period_s``.

* **Overrun**: a cycle whose work ends after the next deadline.  Counted in
  :attr:`EngineStats.overruns`; consecutive ones in :attr:`EngineStats.consecutive_overruns`.
* **Skip, never burst**: when a cycle starts one whole period (or more) after its
  deadline, the missed deadlines are skipped and the cycle runs at the newest deadline that
  has passed (:attr:`EngineStats.skipped_periods`).  The controller's trajectories advance
  by one period per *executed* cycle, so a stall never turns into a setpoint jump.
* The garbage collector is frozen (``gc.freeze()``) and disabled inside the loop and
  restored afterwards; compute time per cycle (the ``step`` call only) is kept for the
  benchmark.

Clocks:

* :class:`SimClock`: simulated time in integer nanoseconds.  It moves only when the engine
  waits for the next deadline (it jumps there) or when a test injects work time with
  :meth:`SimClock.advance` (a stall, a slow cycle).  The simulators step per SYNC, so a
  run is deterministic and as fast as the host allows.
* :class:`PacedSimClock`: the simulated clock paced to the wall clock (the service on
  embedded simulators: deterministic lockstep, seen in real time).
* :class:`WallClock`: ``time.perf_counter``; waits by sleeping until shortly before the
  deadline, then spinning.

Bus numbers passed to ``begin_cycle``/``end_cycle`` count executed cycles (1, 2, 3...):
a skipped period sends no SYNC, so the drives' data age is counted in SYNCs.

**Lockstep**: on a simulated clock, every bus that offers it
(:meth:`~hobsync.drivers.base.Bus.enter_lockstep`, e.g. a CiA 402 bus whose simulator runs
in this process) is switched into lockstep for the run
(``enter_lockstep(clock.now_s)``) and back afterwards (``leave_lockstep()``, also on
errors): the engine's thread then carries the frames to and from the simulators, so a run
needs no thread hand-offs and is deterministic.  On the wall clock buses stay as they are.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from hobsync.controller.errors import ControllerError
from hobsync.drivers.base import Bus

NS_PER_S = 1_000_000_000
SPIN_S = 0.0003  #: WallClock: the last part of a wait is spent spinning, not sleeping
PACE_MAX_LAG_S = 0.1  #: PacedSimClock: behind the wall clock by more than this, re-anchor
TIMEOUT_BEGIN_CYCLE_SIM_S = 0.25  #: SimClock: real-time bound on waiting for in-process simulators


class Clock(Protocol):
    """What the engine needs of a clock."""

    simulated: bool

    def now_s(self) -> float:
        """Current time, s."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return when the time is ``t_s`` or later."""
        ...


class SimClock:
    """Simulated time, integer nanoseconds; see the module docstring."""

    simulated = True

    def __init__(self, start_s: float = 0.0):
        self._t_ns = round(start_s * NS_PER_S)

    def now_s(self) -> float:
        return self._t_ns / NS_PER_S

    @property
    def now_ns(self) -> int:
        return self._t_ns

    def sleep_until(self, t_s: float) -> None:
        t_ns = round(t_s * NS_PER_S)
        if t_ns > self._t_ns:
            self._t_ns = t_ns

    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds of simulated time pass now (work time, a stall)."""
        if dt_s < 0 or not math.isfinite(dt_s):
            raise ValueError(f"advance needs a finite dt_s >= 0, got {dt_s!r}")
        self._t_ns += round(dt_s * NS_PER_S)


class PacedSimClock(SimClock):
    """The simulated clock, paced to the wall clock: simulated time ``t`` is not reached
    before ``t`` seconds of wall time have passed since the first wait.  The run stays
    deterministic (the engine sees only simulated time, never late); a person watching sees
    real time.  When the host falls behind by more than :data:`PACE_MAX_LAG_S`, the pace
    is re-anchored (the machine time runs slower for a moment, never in a burst)."""

    def __init__(self, start_s: float = 0.0):
        super().__init__(start_s)
        self._wall0: float | None = None  #: wall time of simulated time 0

    def sleep_until(self, t_s: float) -> None:
        super().sleep_until(t_s)
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0 = now - self.now_s()
        remaining = self._wall0 + self.now_s() - now
        if remaining > 0:
            time.sleep(remaining)
        elif remaining < -PACE_MAX_LAG_S:
            self._wall0 = now - self.now_s()

    @property
    def lag_s(self) -> float:
        """How far the simulated time is behind the wall clock now, s."""
        if self._wall0 is None:
            return 0.0
        return max(0.0, time.perf_counter() - self._wall0 - self.now_s())


class WallClock:
    """The host's monotonic clock (``time.perf_counter``)."""

    simulated = False

    def now_s(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t_s: float) -> None:
        remaining = t_s - time.perf_counter()
        if remaining > SPIN_S:
            time.sleep(remaining - SPIN_S)
        while time.perf_counter() < t_s:
            pass


@dataclass(frozen=True)
class Cycle:
    """What ``step`` is told about the cycle it runs in."""

    n: int  #: executed cycles so far, this one included (1, 2, ...): the bus cycle number
    deadline: int  #: index of the deadline this cycle runs for (skips make it jump)
    t_s: float  #: scheduled time of this cycle since the start, s
    period_s: float  #: the engine period, s (trajectories advance by this much per cycle)
    skipped: int  #: periods skipped just before this cycle (0 normally)


@dataclass
class EngineStats:
    cycles: int = 0  #: executed cycles
    overruns: int = 0  #: cycles whose work ended after the next deadline
    consecutive_overruns: int = 0  #: overruns in a row, up to the last cycle
    skipped_periods: int = 0  #: deadlines skipped in total
    max_late_s: float = 0.0  #: largest start lateness seen, s
    compute_s: list[float] = field(default_factory=list)  #: controller compute time per cycle, s


StepFn = Callable[[Cycle], bool]


class CyclicEngine:
    """Runs ``step`` once per period on ``clock``; ``step`` returns False to end the run.

    ``begin_timeout_s`` bounds the wait for the drives' answers in ``begin_cycle`` (real
    time): default half a period on the wall clock, :data:`TIMEOUT_BEGIN_CYCLE_SIM_S` on a
    simulated clock (in-process simulators answer from their own threads).
    """

    def __init__(
        self,
        buses: Sequence[Bus],
        period_s: float,
        clock: Clock,
        *,
        begin_timeout_s: float | None = None,
        keep_compute_times: bool = True,
    ):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ControllerError(f"engine period must be a positive number of seconds, got {period_s!r}")
        self.buses = list(buses)
        self.period_s = period_s
        self.clock = clock
        if begin_timeout_s is None:
            begin_timeout_s = TIMEOUT_BEGIN_CYCLE_SIM_S if clock.simulated else 0.5 * period_s
        self.begin_timeout_s = begin_timeout_s
        self.keep_compute_times = keep_compute_times
        self.stats = EngineStats()
        self.lockstep_buses = 0  #: buses switched into lockstep by the last run()
        self._period_ns = round(period_s * NS_PER_S)
        #: (start time, next deadline index, executed cycles): kept across run() calls, so a
        #: run resumed after an exception continues the same time line and cycle count
        self._t0: float | None = None
        self._k = 0
        self._n = 0

    def run(
        self, step: StepFn, *, max_cycles: int | None = None, after: Callable[[], None] | None = None
    ) -> EngineStats:
        """Run until ``step`` returns False (or ``max_cycles`` executed cycles).

        Exceptions from ``step`` or a bus end the loop and propagate; the GC is restored
        in any case.  ``end_cycle`` is called for every bus even when ``step`` raised,
        so the drives got their SYNC for the cycle whose actuals were read.  ``after`` runs
        after every bus's ``end_cycle`` (the runtime moves simulated Modbus clocks there).
        A second call resumes: the deadlines, the cycle times and the cycle numbers go on
        from where the first call stopped (the runtime resumes after an error to finish the
        synchronized stop).
        """
        st = self.stats
        clock = self.clock
        period = self.period_s
        perf = time.perf_counter
        if self._t0 is None:
            self._t0 = clock.now_s()
        t0 = self._t0
        k = self._k
        n = self._n
        lockstep = self._enter_lockstep() if clock.simulated else []
        gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            while max_cycles is None or n < max_cycles:
                t_sched = t0 + k * period
                clock.sleep_until(t_sched)
                start = clock.now_s()
                late = start - t_sched
                skipped = 0
                if late >= period:
                    skipped = int((late + 1e-9 * period) // period)  # float noise at exact multiples
                    k += skipped
                    st.skipped_periods += skipped
                    t_sched = t0 + k * period
                    late = start - t_sched
                st.max_late_s = max(st.max_late_s, late)
                n += 1
                self._n = n
                self._k = k + 1  # a cycle that raises is not run again at the same deadline
                cycle = Cycle(n, k, t_sched - t0, period, skipped)
                for bus in self.buses:
                    bus.begin_cycle(n, self.begin_timeout_s)
                c0 = perf()
                try:
                    more = step(cycle)
                finally:
                    compute = perf() - c0
                    for bus in self.buses:
                        bus.end_cycle(n)
                    if after is not None:
                        after()
                st.cycles = n
                if self.keep_compute_times:
                    st.compute_s.append(compute)
                if clock.now_s() > t_sched + period:
                    st.overruns += 1
                    st.consecutive_overruns += 1
                else:
                    st.consecutive_overruns = 0
                k += 1
                self._k = k
                if not more:
                    break
        finally:
            if gc_was_enabled:
                gc.enable()
            gc.unfreeze()
            self._leave_lockstep(lockstep, sys.exc_info()[1])
        return st

    def _enter_lockstep(self) -> list[Bus]:
        """Switch every bus that offers it into lockstep; returns those that switched."""
        entered: list[Bus] = []
        try:
            for bus in self.buses:
                if bus.enter_lockstep(self.clock.now_s):
                    entered.append(bus)
        except BaseException as exc:
            self._leave_lockstep(entered, exc)
            raise
        self.lockstep_buses = len(entered)
        return entered

    @staticmethod
    def _leave_lockstep(buses: list[Bus], pending: BaseException | None = None) -> None:
        """Leave lockstep on every bus.  The first error is raised after all were tried, or,
        when ``pending`` (an exception already ending the run) is given, added to it as a note."""
        first: BaseException | None = None
        for bus in buses:
            try:
                bus.leave_lockstep()
            except BaseException as exc:
                first = first or exc
        if first is None:
            return
        if pending is not None:
            pending.add_note(f"also, leaving lockstep failed: {first!r}")
            return
        raise first
