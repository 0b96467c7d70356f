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


@dataclass(frozen=True)
class Prompt:
    """An operator prompt: nothing moves until it is confirmed (``confirm(id)``)."""

    id: str
    kind: str  #: swivel, tool_change, load_part, hob_life, hob_shift_end
    text: str
    values: dict[str, Any] = field(default_factory=dict)  #: what the operator must set

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "text": self.text, "values": dict(self.values)}


@dataclass
class RunContext:
    """The state of one run that the sequence and the stop work on (module docstring)."""

    job: Job
    plan: JobPlan
    axes: dict[str, Axis]
    motion: dict[str, AxisMotion]
    coupling: Coupling
    monitors: Monitors
    recorder: Recorder | None  #: the record of the present part (None between parts)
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
    # -- the operator (see :mod:`hobsync.controller.runtime.operate`) ----------------------
    feed_override: float = 1.0  #: scales the Z feed and the X infeed
    hob_override: float = 1.0  #: scales the hob speed (the table follows; feed per rev kept)
    held: bool = False  #: feed hold: Z, X and Y stop on their ramps, the hob turns, coupled
    prompt: Prompt | None = None  #: what the operator must do before anything moves on
    confirmed: set[str] = field(default_factory=set)  #: prompt ids the operator confirmed
    unattended: bool = False  #: prompts are confirmed as they come (``--yes``)
    prompts_seen: int = 0  #: prompts raised so far (their ids count up)
    part_times_s: list[float] = field(default_factory=list)  #: cycle time of every finished part
    mounted_hob: str | None = None  #: the hob the operator confirmed mounted
    swivel_set_deg: float | None = None  #: the swivel the operator confirmed set by hand
    jog: Any = None  #: a jog of a coupled axis requested during a hold (operate.JogRequest)
    jogging: bool = False  #: a coupled jog is running (during a hold)
    #: velocity jogs: axis -> the machine time (s) at which it stops unless repeated
    jog_keepalive: dict[str, float] = field(default_factory=dict)
    feed_held: bool = False  #: the hold has taken effect: the feed axis of the move stands
    #: told when a part begins and ends: ``part_hook("begin" | "end", part)`` (the runner
    #: opens and closes the part's record)
    part_hook: Callable[[str, int], None] | None = None
    #: every event also goes here (the controller's event log); None: only the record
    sink: Callable[[dict[str, Any]], None] | None = None
    # -- the hob state (docs/shop.md, "Hob management"; :mod:`hobsync.controller.shop`) ----
    hob_tracker: Any = None  #: HobTracker, or None: no hob state kept
    hob_first: tuple[float, int, bool] | None = None  #: (Y, parts at that Y, wrapped) of part 1
    part_y_mm: float | None = None  #: the present part's start Y of the [shift] strategy
    parts_on_position: int = 0  #: parts cut at part_y_mm before the present one

    # -- events and phases ----------------------------------------------------------------
    def event(self, kind: str, message: str, **fields: Any) -> None:
        """An event: into the part's record (if one is open) and to the event sink (the
        controller's event log, if any)."""
        cyc = self.cycle
        t_s, n = (cyc.t_s if cyc else 0.0), (cyc.n if cyc else 0)
        if self.recorder is not None:
            self.recorder.event(t_s, n, kind, message, **fields)
        if self.sink is not None:
            self.sink({"t_s": t_s, "cycle": n, "kind": kind, "message": message, **fields})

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

    def await_prompt(self, kind: str, text: str, **values: Any) -> Generator[None, None, None]:
        """Raise a prompt and wait, cycle by cycle, until it is confirmed (at once when
        unattended).  Nothing is commanded to move meanwhile: the sequence waits here."""
        self.prompts_seen += 1
        prompt = Prompt(f"p{self.prompts_seen}", kind, text, values)
        self.prompt = prompt
        self.event("prompt", text, prompt_id=prompt.id, prompt_kind=kind, values=values)
        if self.unattended:
            self.confirmed.add(prompt.id)
        while prompt.id not in self.confirmed:
            yield
        self.prompt = None
        self.event("confirmed", f"{prompt.id}: {text}", prompt_id=prompt.id, unattended=self.unattended)

    @property
    def feed_scale(self) -> float:
        """The share of the programmed feed in force: 0 while held."""
        return 0.0 if self.held else self.feed_override

    # -- derived --------------------------------------------------------------------------
    def phase_deg(self) -> float | None:
        """The coupling's tooth-gap phase as a table angle, deg (ENGAGED only)."""
        pc = self.coupling.phase_counts
        if pc is None:
            return None
        c = self.axes["C"]
        return float(pc) / float(c.scale.counts_per_unit) * 360.0 * c.scale.direction
