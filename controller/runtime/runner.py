"""The per-cycle controller of one run: read, monitor, sequence, command, record.

:class:`JobRunner` owns one run of a job on a :class:`~hobsync.controller.runtime.machine.MachineRuntime`:
the coupling, the monitors, the recorder and the job's sequence, which work on one
:class:`~hobsync.controller.runtime.context.RunContext`.  The cyclic engine
(:mod:`hobsync.controller.runtime.engine`) calls :meth:`JobRunner.step` once per period; a
step

1. reads every drive (errors and drive events become alarms, never swallowed);
2. runs the monitors (:mod:`hobsync.controller.runtime.monitors`); any stopping alarm starts
   the synchronized stop (:mod:`hobsync.controller.runtime.stop`) once, which replaces the
   job's sequence;
3. advances the active sequence (:mod:`hobsync.controller.runtime.sequence`, a generator:
   one ``yield`` per cycle), which sets the leader axes' motions;
4. steps the motions and computes every command, the table from the coupling
   (:mod:`hobsync.controller.runtime.command`), and writes the setpoints;
5. records the cycle (:mod:`hobsync.controller.record.recorder`).

Everything the job asks of the machine is checked when the runner is made, before any
bus is opened (:func:`hobsync.controller.config.rules.job_problems`): a job that cannot
run raises :class:`~hobsync.controller.errors.ProfileError` with every problem.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.config.plan import JobPlan, measured_correction_mm
from hobsync.controller.config.rules import job_problems
from hobsync.controller.errors import ControllerError, DriveError, ProfileError
from hobsync.controller.kinematics.egb import AxisScale, ElectronicGearbox
from hobsync.controller.record.recorder import Recorder
from hobsync.drivers.base import Lifecycle, Mode

from .command import commands, drives_quick_stop, write_setpoints
from .context import RunContext
from .coupling import Coupling, CouplingState, LeaderSource, SyncLimits
from .engine import Cycle, CyclicEngine
from .faults import FaultSchedule, ScheduledFault
from .faults import machine_problems as fault_machine_problems
from .machine import MachineRuntime
from .monitors import Alarm, Monitors
from .motion import JERK_PER_ACCEL_PER_S, AxisMotion
from .outcome import RunResult, run_meta, run_result
from .records import PartRecords, record_row, start_events
from .sensors import ToothGapSensor
from .sequence import job_sequence
from .stop import StopMode, drives_stop, synchronized_stop
from .supervise import Supervisor

STEP_ORDER = ("Z", "B", "A", "Y", "X")  #: motions stepped in this order (C comes from the coupling)
PROGRESS_EVERY_CYCLES = 25  #: the progress callback is called this often
#: cycles in a row with an internal error after which the run gives up (the drives then
#: stop on their own quick-stop ramps, which keep the coupled axes together)
MAX_FAILED_CYCLES = 50
#: alarms of the table's own drive after which the table cannot be trusted to follow
TABLE_FAULTS = ("following_error", "drive_fault", "drive_event", "data_age")


@dataclass
class RunOptions:
    """How to run a job."""

    dry_run: bool = False
    record_path: Path | None = None  #: record NAME (default: ./NAME-of-job)
    hooks: list[Callable[[JobRunner, Cycle], None]] = field(default_factory=list)  #: called every cycle
    max_time_s: float | None = None  #: end the run with an operator stop after this much time
    infeed_correction_mm: float = 0.0  #: measure-and-correct: dX for the last cut (+ = out)
    progress: Callable[[Progress], None] | None = None
    coupling: str | None = None  #: "setpoint" or "actual" (default: the machine profile's)
    realtime: bool = False
    #: measure-and-correct: the span W_k measured over ``gear.span_teeth()`` teeth, mm; the
    #: last cut's infeed is corrected by ``kinematics.shop.infeed_from_span_mm`` (added to
    #: ``infeed_correction_mm``)
    measured_span_mm: float | None = None
    #: measure the tooth-gap phase of a pre-cut gear before engaging (not with job.phase_deg)
    tooth_gap_sensor: ToothGapSensor | None = None
    #: faults to inject into the embedded simulators (``--fault``, :mod:`.faults`)
    faults: list[ScheduledFault] = field(default_factory=list)
    #: operator prompts (manual swivel, tool change, load the next part) are confirmed as
    #: they come; False: they wait for ``confirm`` (the controller's operator)
    unattended: bool = True
    #: the hob state folder (docs/shop.md, "Hob management"); None: ``$HOBSYNC_STATE_DIR``,
    #: else (only for a job with a ``[shift]`` strategy) the XDG state home's ``hobsync``
    state_dir: Path | None = None


@dataclass
class Progress:
    phase: str
    part: int
    parts: int
    cut: int
    cuts: int
    cut_name: str
    face_fraction: float
    time_s: float
    time_left_s: float
    sync_error_um: float


class JobRunner:
    """One run of a job on a machine.  See the module docstring."""

    def __init__(self, job: Job, rt: MachineRuntime, options: RunOptions | None = None):
        self.job = job
        self.rt = rt
        self.opt = options or RunOptions()
        self.period_s = job.machine.cycle_s
        self.owner = object()
        self.infeed_correction_mm = self.opt.infeed_correction_mm
        self.span_correction_mm: float | None = None
        if self.opt.measured_span_mm is not None:
            # against the drawing's target when the gear has one
            self.span_correction_mm = measured_correction_mm(job, span_mm=self.opt.measured_span_mm)
            self.infeed_correction_mm += self.span_correction_mm
        problems = job_problems(
            job,
            dry_run=self.opt.dry_run,
            infeed_correction_mm=self.infeed_correction_mm,
            sensor=self.opt.tooth_gap_sensor,
        )
        problems += fault_machine_problems(self.opt.faults, job.machine)
        if problems:
            raise ProfileError(problems)
        self.faults = FaultSchedule(self.opt.faults, job.machine)
        self._clock: Any = None
        self.hob_tracker = _hob_tracker(job, self.opt)
        self.plan = JobPlan.of(job, dry_run=self.opt.dry_run, infeed_correction_mm=self.infeed_correction_mm)
        if self.hob_tracker is not None:
            self.hob_first = self.hob_tracker.first_part(self.plan)
            self.plan = dataclasses.replace(self.plan, y_start_mm=self.hob_first[0])
            self.hob_tracker.plan = self.plan
        self.ctx: RunContext | None = None  #: made once the machine is open
        rec_path = self.opt.record_path or Path(record_name(job))
        self.records = PartRecords(rec_path, job.parts, self._meta, self.period_s)
        self.alarms: list[Alarm] = []
        self.finished = False
        self._supervisor: Supervisor | None = None
        self._start_failure: str | None = None  #: why the machine did not start
        self._cycle_failed = False  #: an internal error in the present cycle
        self._failed_cycles = 0  #: cycles in a row with an internal error
        self._last_error: BaseException | None = None
        self._operator_stop: str | None = None
        self._engine: CyclicEngine | None = None
        self._gen: Generator[None, None, None] | None = None
        self._origin: tuple[int, int] | None = None  #: (deadline, cycles) the job counts from
        self.activity: str | None = None  #: job, home, jog, stop; None: the machine holds
        self.batch = False  #: run(): the job's end ends the run
        self.events = 0  #: events of the run
        #: every event of the run also goes here (the controller's event log)
        self.event_sink: Callable[[dict[str, Any]], None] | None = None

    # -- setup ---------------------------------------------------------------------------
    @property
    def recorder(self) -> Recorder | None:
        """The record being written (the present part's)."""
        return self.records.current

    def attach(self, clock: Any, engine: CyclicEngine, referenced: RunContext | None = None) -> RunContext:
        """Take over the open machine for this job: claim its drives, build the context, the
        monitors and the coupling.  ``referenced``: the context of the job before on the
        same open machine; its referencing (and the operator's confirmed settings) carry on."""
        kind_problems = self.faults.kind_problems(self.rt.simulators)
        if kind_problems:
            raise ProfileError(kind_problems)
        self.ctx = ctx = self._build(self.records.current)
        if self.opt.tooth_gap_sensor is not None:
            self.opt.tooth_gap_sensor.bind(ctx.axes)  # a drive-input sensor reads its axis's actuals
        self._supervisor = Supervisor(ctx)
        self._clock = clock
        self._engine = engine
        ctx.part_hook = self._part_hook
        ctx.unattended = self.opt.unattended
        if self.hob_tracker is not None:
            ctx.hob_tracker = self.hob_tracker
            ctx.hob_first = self.hob_first
        ctx.sink = self._on_event
        for a in ctx.axes.values():
            # bumpless on an open machine: a drive that is on holds the last command it was
            # sent (the job before left it there), one that is off stands where it is; the
            # new motions start from there, never from 0
            on = a.drive.state is Lifecycle.ACTIVE
            ctx.motion[a.letter].reset(a.to_units(a.cmd_counts) if on else a.act)
        if referenced is not None:
            ctx.referenced = set(referenced.referenced)
            ctx.limits_armed = referenced.limits_armed
            ctx.homed = list(referenced.homed)
            ctx.mounted_hob = referenced.mounted_hob
            ctx.swivel_set_deg = referenced.swivel_set_deg
            ctx.feed_override, ctx.hob_override = referenced.feed_override, referenced.hob_override
        return ctx

    def _on_event(self, entry: dict[str, Any]) -> None:
        self.events += 1
        if self.event_sink is not None:
            self.event_sink(entry)

    def detach(self) -> None:
        """Give the machine back (the drives' command interfaces are released)."""
        if self._supervisor is not None:
            self._supervisor.close()
        for a in self.rt.axes.values():
            a.drive.release(self.owner)  # never raises (drivers/base.py)

    def start_job(self, at: Cycle | None = None) -> None:
        """The job's sequence becomes the activity (the first part's record opens).  ``at``:
        the cycle of the open machine the job starts in; the job's time (records, motions)
        then counts from it, so a job gives the same records whatever ran before it."""
        ctx = self.ctx
        assert ctx is not None
        if at is not None:
            self._origin = (at.deadline, at.n - 1)
            ctx.t = 0.0
        if self.records.current is None:
            ctx.recorder = self.records.open(0)
            self.write_start_events(ctx.recorder)
        ctx.completed = ctx.stopping = False
        ctx.stop_reason = None
        self.activity = "job"
        self._gen = job_sequence(ctx, self.opt.tooth_gap_sensor)

    def start_activity(self, name: str, gen: Generator[None, None, None]) -> None:
        """Another activity (homing, a jog) on the open machine, not recorded."""
        self.activity = name
        self._gen = gen

    def _part_hook(self, event: str, part: int) -> None:
        ctx = self.ctx
        assert ctx is not None
        if event == "begin":
            ctx.recorder = self.records.open(part)
        else:
            self.close_record(completed=True)
            ctx.recorder = None

    def close_record(self, *, completed: bool, error: BaseException | None = None) -> None:
        """Close the open part's record (if any) with the run's result."""
        ctx = self.ctx
        t = ctx.t if ctx else 0.0
        n = ctx.cycle.n if ctx and ctx.cycle else 0
        part = self.records.part
        result = {
            "completed": completed,
            "stop_reason": None if completed else self.stop_reason,
            "phase_deg": ctx.phase_obtained_deg if ctx else None,
            "phase_measured_deg": ctx.phase_measured_deg if ctx else None,
            "homed": list(ctx.homed) if ctx else [],
            "cycle_time_s": ctx.part_times_s[part] if ctx and part < len(ctx.part_times_s) else None,
            "aborted_before_start": self.recorder is not None and self.recorder.rows == 0,
        }
        self.records.close(t, n, result, error=error)
        if ctx is not None:
            ctx.recorder = None  # later events (a fault after the end) reach only the event log

    def _build(self, recorder: Recorder | None) -> RunContext:
        """The run's context on the open machine: claimed drives, motions, coupling, monitors."""
        j, plan, ax = self.job, self.plan, self.rt.axes
        cyclic: dict[str, Mode] = {}
        for a in ax.values():
            a.drive.claim(self.owner)
            modes = a.drive.capabilities.modes
            a.mode = (
                Mode.CSP if Mode.CSP in modes else (Mode.CSV if Mode.CSV in modes else Mode.PROFILE_VELOCITY)
            )
            cyclic[a.letter] = a.mode
        motion = {
            letter: AxisMotion(a, a.config.max_speed_units_per_s, a.config.max_accel_units_per_s2)
            for letter, a in ax.items()
        }
        motion["B"].vmax, motion["B"].amax = plan.hob_vmax_deg_per_s, plan.hob_amax_deg_per_s2
        # the coupling (Y scale placeholder when the machine has no Y axis: Y stays 0)
        y_scale = ax["Y"].scale if "Y" in ax else AxisScale(Fraction(1), 1, False)
        gb = ElectronicGearbox.from_relation(
            plan.rel, b=ax["B"].scale, c=ax["C"].scale, y=y_scale, z=ax["Z"].scale
        )
        c = ax["C"]
        cpd = abs(c.per_unit)
        c_amax = c.config.max_accel_units_per_s2 * 0.5
        limits = SyncLimits(
            0.5 * c.config.max_speed_units_per_s * cpd, c_amax * cpd, c_amax * cpd * JERK_PER_ACCEL_PER_S
        )
        coupling = Coupling(
            gb,
            c_counts_per_rev=c.scale.counts_per_unit,
            teeth=j.gear.teeth,
            limits=limits,
            source=LeaderSource(self.opt.coupling or j.machine.coupling),
            lead_s=self.period_s,
        )
        monitors = Monitors(j.machine.monitor, j.gear.pitch_radius_mm)
        return RunContext(
            j, plan, ax, motion, coupling, monitors, recorder, self.period_s, cyclic_mode=cyclic
        )

    # -- public --------------------------------------------------------------------------
    def request_stop(self, reason: str = "operator stop") -> None:
        """Operator stop or feed hold: a synchronized stop at the next cycle."""
        self._operator_stop = reason

    def run(self, clock: Any) -> RunResult:
        """The job as one batch on its own machine (:func:`.batch.run_batch`)."""
        from .batch import run_batch

        return run_batch(self, clock)

    def start_failed(self, exc: DriveError) -> None:
        """The machine did not open: the first part's record says why (no cycle ran)."""
        rec = self.records.current or self.records.open(0)
        rec.event(0.0, 0, "fault", f"machine did not start: {exc}", axis=exc.axis, code=exc.code)
        self.alarms.append(Alarm("drive_fault", str(exc), exc.axis, exc.code))
        self._start_failure = f"machine did not start: {exc}"

    def write_start_events(self, rec: Recorder) -> None:
        start_events(rec, self.job, self.plan, self.opt, self.infeed_correction_mm)

    def after_cycle(self) -> None:
        self.rt.after_cycle(self.period_s)

    # -- the cycle -----------------------------------------------------------------------
    def step(self, cycle: Cycle) -> bool:
        """One control cycle; returns False when the run is over.

        Each stage is guarded: an exception anywhere in the cycle (our code, a hook, a
        protocol library) is recorded and becomes the synchronized stop, never an exit
        while the machine runs.  When the command stage itself fails, every drive gets its
        own quick stop (its ramp was set so that the coupled axes stop together).  After
        :data:`MAX_FAILED_CYCLES` failed cycles in a row the run ends with the error."""
        ctx = self.ctx
        sup = self._supervisor
        assert ctx is not None and sup is not None and self._engine is not None
        if self._origin is not None:  # the job's own time line (start_job)
            k, n = cycle.deadline - self._origin[0], cycle.n - self._origin[1]
            cycle = Cycle(n, k, k * cycle.period_s, cycle.period_s, cycle.skipped)
        ctx.cycle = cycle
        dt = self.period_s
        self._cycle_failed = False
        alarms: list[Alarm] = self._guard(
            "reading the drives",
            lambda: (
                sup.read_drives() + sup.drive_event_alarms(cycle) + sup.monitor(cycle, self._engine.stats)
            ),
            [],
        )
        if self._operator_stop is not None:
            alarms.append(Alarm("operator", self._operator_stop, stop=True))
            self._operator_stop = None
        if ctx.deferred_alarms:
            alarms += ctx.deferred_alarms
            ctx.deferred_alarms = []
        for al in alarms:
            self._alarm(al)
        if self.faults.pending:
            self._guard(
                "injecting a fault",
                lambda: self.faults.inject_due(ctx, self.rt.simulators, self._clock),
                None,
            )
        for hook in self.opt.hooks:  # fault injection, operator actions
            self._guard(f"hook {getattr(hook, '__name__', hook)!r}", lambda h=hook: h(self, cycle), None)
        self._guard("the sequence", self._advance_sequence, None)
        t = ctx.t
        if not self._guard("the command step", lambda: self._command(t, dt), False):
            drives_quick_stop(ctx, self.owner)
        self._guard("the record", lambda: self._record(cycle), None)
        ctx.t += dt
        if self.opt.progress is not None and cycle.n % PROGRESS_EVERY_CYCLES == 0:
            self._guard("the progress display", lambda: self.opt.progress(self.progress()), None)
        if self.opt.max_time_s is not None and ctx.t >= self.opt.max_time_s and not ctx.stopping:
            self.request_stop(f"time limit {self.opt.max_time_s:g} s")
        self._failed_cycles = self._failed_cycles + 1 if self._cycle_failed else 0
        if self._failed_cycles > MAX_FAILED_CYCLES:
            raise ControllerError(f"{self._failed_cycles} cycles in a row failed: {self._last_error!r}")
        return not self.finished

    def _advance_sequence(self) -> None:
        if self._gen is None:
            return  # no activity: every axis holds where it stands
        try:
            next(self._gen)
        except StopIteration:
            self._gen = None
            self.activity = None
            self.finished = self.batch

    def _command(self, t: float, dt: float) -> bool:
        ctx = self.ctx
        assert ctx is not None
        for letter in STEP_ORDER:  # Z first: the cams X(Z), Y(Z) use this cycle's Z
            mo = ctx.motion.get(letter)
            if mo is not None:
                mo.step(t, dt)
        write_setpoints(ctx, commands(ctx, t, dt), self.owner, self._alarm)
        return True

    def _guard(self, what: str, fn: Callable[[], Any], default: Any) -> Any:
        """``fn()``; an exception is recorded and turned into the synchronized stop."""
        try:
            return fn()
        except Exception as exc:
            self.internal_error(what, exc)
            return default

    def internal_error(self, what: str, exc: BaseException) -> None:
        """An exception inside the run: an alarm that starts the synchronized stop (or, when
        the stop itself failed, the drives' own quick stop)."""
        ctx = self.ctx
        assert ctx is not None
        self._cycle_failed = True
        self._last_error = exc
        ctx.event("error", f"{what} failed: {exc!r}", alarm="internal")
        if not ctx.stopping:
            self._alarm(Alarm("internal", f"{what} failed: {exc!r}"))
        elif what == "the sequence":  # the stop's own generator failed: the drives stop themselves
            self._gen = drives_stop(ctx)

    def alarm_from(self, exc: DriveError) -> None:
        """A bus that failed outside the step (``begin_cycle``/``end_cycle``): an alarm."""
        self._alarm(Alarm("drive_fault", f"bus error: {exc}", exc.axis, exc.code))

    @property
    def too_many_failures(self) -> bool:
        """More than :data:`MAX_FAILED_CYCLES` cycles in a row failed."""
        return self._failed_cycles > MAX_FAILED_CYCLES

    def reset_after_fault(self) -> None:
        """After a fault or an emergency stop was reset: nothing runs, the axes must be
        referenced again (their drives may have lost position), no prompt waits."""
        ctx = self.ctx
        assert ctx is not None
        # the hob may be in the part when X did not retract: the next home retracts X first
        # (sequence.home), alone, while nothing else is powered
        ctx.x_retracted = ctx.x_retracted and ctx.axes["X"].act >= self.plan.x_clear - 1e-3
        ctx.limits_armed, ctx.referenced, ctx.homed = False, set(), []
        ctx.drives_stop = ctx.stopping = ctx.held = False
        ctx.prompt, ctx.jog = None, None
        ctx.jog_keepalive.clear()
        for a in ctx.axes.values():  # off (a drive still in its quick stop too), holding nothing
            if a.drive.state is Lifecycle.ACTIVE:
                a.drive.deactivate()
            ctx.motion[a.letter].reset(a.act)
        if ctx.coupling.state is not CouplingState.DISENGAGED:  # nothing turns: nothing to couple
            ctx.coupling.locked = False
            ctx.coupling.disengage()
            ctx.event("disengaged", "reset: the drives are off, the coupling is released")
        self.activity, self._gen = None, None
        self._failed_cycles = 0

    def _alarm(self, al: Alarm) -> None:
        ctx = self.ctx
        assert ctx is not None
        self.alarms.append(al)
        ctx.event("alarm", al.message, axis=al.axis, code=al.code, alarm=al.kind, during_stop=ctx.stopping)
        if al.stop and not ctx.stopping:
            self._begin_stop(al)

    def _begin_stop(self, al: Alarm) -> None:
        ctx = self.ctx
        assert ctx is not None
        ctx.stopping = True
        ctx.stop_reason = f"{al.kind}: {al.message}" + (f" (axis {al.axis})" if al.axis else "")
        table_fault = al.axis == "C" and al.kind in TABLE_FAULTS
        ctx.stop_mode = StopMode.TABLE_LEADS if table_fault else StopMode.HOB_LEADS
        ctx.event("stop", f"synchronized stop: {ctx.stop_reason}", mode=ctx.stop_mode.value)
        if self._gen is not None:
            self._gen.close()
        self.activity = "stop"
        self._gen = synchronized_stop(ctx)
        ctx.phase = "stop"

    def _record(self, cycle: Cycle) -> None:
        if self.recorder is not None:  # None between parts, or no job running
            assert self.ctx is not None
            self.recorder.row(record_row(self.ctx, cycle.t_s, self.sync_error_um))

    def progress(self) -> Progress:
        ctx = self.ctx
        assert ctx is not None
        cuts = self.job.cuts
        cut = cuts[ctx.cut_index] if 0 <= ctx.cut_index < len(cuts) else None
        return Progress(
            ctx.phase,
            ctx.part + 1,
            self.job.parts,
            ctx.cut_index + 1,
            len(cuts),
            cut.name if cut else "",
            ctx.face_fraction,
            ctx.t,
            ctx.time_left_s,
            self.sync_error_um,
        )

    # -- end ----------------------------------------------------------------------------------
    def _meta(self) -> dict[str, Any]:
        return run_meta(
            self.job, self.plan, self.opt, self.infeed_correction_mm, self.span_correction_mm, self.period_s
        )

    @property
    def sync_error_um(self) -> float:
        """This cycle's sync error at the pitch circle, µm."""
        return self._supervisor.sync_error_um if self._supervisor else 0.0

    @property
    def completed(self) -> bool:
        """The job ran to its end without a stop."""
        return self.ctx is not None and self.ctx.completed and not self.ctx.stopping

    @property
    def stop_reason(self) -> str | None:
        return self.ctx.stop_reason if self.ctx is not None else self._start_failure

    def result(self) -> RunResult:
        return run_result(self)


def _hob_tracker(job: Job, opt: RunOptions) -> Any:
    """The run's hob state (:class:`hobsync.controller.shop.tracker.HobTracker`), or None:
    kept when a state folder is given (``RunOptions.state_dir``, ``$HOBSYNC_STATE_DIR``) or
    the job declares a ``[shift]`` strategy; never in a dry run (nothing is cut).  A state
    file that does not read is a ProfileError (the job is refused before anything moves)."""
    import os

    from hobsync.controller.shop.hobstate import ENV_STATE_DIR, state_dir
    from hobsync.controller.shop.tracker import HobTracker

    given = opt.state_dir is not None or bool(os.environ.get(ENV_STATE_DIR))
    if opt.dry_run or not (given or "shift" in job.extra):
        return None
    return HobTracker(state_dir(opt.state_dir), JobPlan.of(job))


def record_name(job: Job) -> str:
    """The default record name of a job: its name (or its file's stem) as a file name."""
    return _slug(job.name or Path(job.file).stem)


def _slug(text: str) -> str:
    out = "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in text.strip())
    return out.strip("-") or "hobsync-run"


__all__ = ["JobRunner", "Progress", "RunOptions", "RunResult", "record_name"]
