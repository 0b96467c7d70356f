"""What one run's sequence and stop see: :class:`RunContext`.

The runner (:mod:`hobsync.controller.runtime.runner`) owns it and updates it every cycle
(actuals into the axes, motion time ``t``); the job steps
(:mod:`hobsync.controller.runtime.sequence`) and the synchronized stop
(:mod:`hobsync.controller.runtime.stop`) read it and set the axes' motions, the phase and
a few flags.  It does no I/O besides writing events to the recorder.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.config.plan import JobPlan
from hobsync.controller.record.recorder import Recorder
from hobsync.drivers.base import Mode

from .coupling import Coupling
from .engine import Cycle
from .machine import Axis
from .monitors import Alarm, Monitors
from .motion import AxisMotion
from .stop import StopMode


@dataclass
class RunContext:
    """The state of one run that the sequence and the stop work on (module docstring)."""

    job: Job
    plan: JobPlan
    axes: dict[str, Axis]
    motion: dict[str, AxisMotion]
    coupling: Coupling
    monitors: Monitors
    recorder: Recorder
    period_s: float
    t: float = 0.0  #: motion time: one period per executed cycle, s
    cycle: Cycle | None = None  #: the cycle being executed
    phase: str = "start"
    part: int = 0  #: 0-based
    cut_index: int = -1  #: 0-based; -1 outside the cuts
    face_fraction: float = 0.0  #: of the present axial pass
    time_left_s: float = 0.0
    stopping: bool = False  #: a synchronized stop is running
    stop_mode: StopMode = StopMode.HOB_LEADS
    stop_reason: str | None = None
    completed: bool = False  #: the sequence reached the job's end
    limits_armed: bool = False  #: soft limits are supervised once the axes are referenced
    x_retracted: bool = True  #: X is at clearance (set at the end of a stop or the job)
    drives_stop: bool = False  #: every drive gets its own quick stop instead of setpoints
    #: axes whose machine position is known; the record holds NaN positions before that
    referenced: set[str] = field(default_factory=set)
    homed: list[str] = field(default_factory=list)  #: axes referenced by their drive's homing mode
    cyclic_mode: dict[str, Mode] = field(default_factory=dict)  #: each axis's mode once referenced
    #: engage at the next command step: the tooth-gap phase in C counts, False: the nearest
    engage_request: Fraction | bool | None = None
    engage_duration_s: float = 0.0  #: of the synchronisation the last engage planned
    phase_obtained_deg: float | None = None  #: tooth-gap phase after engaging, deg
    phase_measured_deg: float | None = None  #: tooth-gap phase the sensor measured, deg
    deferred_alarms: list[Alarm] = field(default_factory=list)  #: raised inside the sequence

    # -- events and phases ----------------------------------------------------------------
    def event(self, kind: str, message: str, **fields: Any) -> None:
        cyc = self.cycle
        self.recorder.event(cyc.t_s if cyc else 0.0, cyc.n if cyc else 0, kind, message, **fields)

    def set_phase(self, phase: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.event("phase", phase, cut=self.cut_index, part=self.part)

    def alarm_next_cycle(self, alarm: Alarm) -> None:
        """An alarm raised inside the sequence: it is handled at the start of the next cycle
        (starting the stop replaces the sequence, which cannot close itself while it runs)."""
        self.deferred_alarms.append(alarm)

    # -- waiting (generators: one ``yield`` per cycle) -------------------------------------
    def wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> Generator[None, None, None]:
        """Yield cycles until ``cond()``; a timeout is an alarm (synchronized stop)."""
        t_end = self.t + timeout_s
        while not cond():
            if self.t >= t_end:
                self.alarm_next_cycle(Alarm("timeout", f"{what}: not done within {timeout_s:g} s"))
                yield
                return
            yield

    def wait_moves(self, *letters: str, timeout_s: float = 120.0) -> Generator[None, None, None]:
        yield from self.wait(
            lambda: all(self.motion[x].done(self.t) for x in letters), timeout_s, f"move of {letters}"
        )

    # -- derived --------------------------------------------------------------------------
    def phase_deg(self) -> float | None:
        """The coupling's tooth-gap phase as a table angle, deg (ENGAGED only)."""
        pc = self.coupling.phase_counts
        if pc is None:
            return None
        c = self.axes["C"]
        return float(pc) / float(c.scale.counts_per_unit) * 360.0 * c.scale.direction
