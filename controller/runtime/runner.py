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

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.config.plan import JobPlan
from hobsync.controller.config.rules import job_problems
from hobsync.controller.errors import ControllerError, DriveError, ProfileError
from hobsync.controller.kinematics.egb import AxisScale, ElectronicGearbox
from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.record.recorder import Recorder
from hobsync.controller.record.summary import summarize
from hobsync.drivers.base import Mode

from .command import commands, drives_quick_stop, write_setpoints
from .context import RunContext
from .coupling import Coupling, LeaderSource, SyncLimits
from .engine import Cycle, CyclicEngine, EngineStats
from .faults import FaultSchedule, ScheduledFault
from .faults import machine_problems as fault_machine_problems
from .machine import MachineRuntime
from .monitors import Alarm, Monitors
from .motion import JERK_PER_ACCEL_PER_S, AxisMotion
from .outcome import run_meta
from .sensors import ToothGapSensor
from .sequence import job_sequence
from .stop import StopMode, drives_stop, synchronized_stop
from .supervise import Supervisor

STEP_ORDER = ("Z", "B", "A", "Y", "X")  #: motions stepped in this order (C comes from the coupling)
PROGRESS_EVERY_CYCLES = 25  #: the progress callback is called this often
#: cycles in a row with an internal error after which the run gives up (the drives then
#: stop on their own quick-stop ramps, which keep the coupled axes together)
MAX_FAILED_CYCLES = 50
FLUSH_EVERY_S = 0.1  #: the record's rows reach the disk at least this often (machine time)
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


@dataclass
class RunResult:
    """What a run ended with."""

    record: Path | None
    time_s: float
    cycles: int
    sync: dict[str, float]  #: in steady cutting: rms/p99/max in µm and arcsec
    sync_all: dict[str, float]  #: every coupled cycle
    alarms: list[Alarm]
    stop_reason: str | None
    completed: bool  #: the job ran to its end without a stop
    engine: EngineStats
    max_stop_error_um: float
    x_retracted: bool
    phase_deg: float | None  #: the tooth-gap phase obtained (store it for a re-cut)
    events: int
    phase_measured_deg: float | None = None  #: the phase the tooth-gap sensor measured
    infeed_correction_mm: float = 0.0  #: dX applied to the last cut (+ = out)
    homed: tuple[str, ...] = ()  #: axes referenced by their drive's homing mode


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
            from hobsync.controller.kinematics.shop import infeed_from_span_mm

            self.span_correction_mm = infeed_from_span_mm(job.gear, self.opt.measured_span_mm)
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
        self.plan = JobPlan.of(job, dry_run=self.opt.dry_run, infeed_correction_mm=self.infeed_correction_mm)
        self.ctx: RunContext | None = None  #: made once the machine is open
        self.recorder: Recorder | None = None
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

    # -- setup ---------------------------------------------------------------------------
    def _build(self, recorder: Recorder) -> RunContext:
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
        """Open the machine, run the job on ``clock`` (SimClock or WallClock), close
        everything and finish the record, also on errors and Ctrl-C."""
        rec_path = self.opt.record_path or Path(_slug(self.job.name or Path(self.job.file).stem))
        flush_rows = max(1, round(FLUSH_EVERY_S / self.period_s))  # a killed run loses at most 0.1 s
        self.recorder = rec = Recorder(rec_path, self._meta(), flush_rows=flush_rows)
        error: BaseException | None = None
        try:
            try:
                self.rt.open()
            except DriveError as exc:
                rec.event(0.0, 0, "fault", f"machine did not start: {exc}", axis=exc.axis, code=exc.code)
                self.alarms.append(Alarm("drive_fault", str(exc), exc.axis, exc.code))
                self._start_failure = f"machine did not start: {exc}"
                raise
            kind_problems = self.faults.kind_problems(self.rt.simulators)
            if kind_problems:
                raise ProfileError(kind_problems)
            self.ctx = self._build(rec)
            self._supervisor = Supervisor(self.ctx)
            self._clock = clock
            self._gen = job_sequence(self.ctx, self.opt.tooth_gap_sensor)
            self._engine = engine = CyclicEngine(list(self.rt.buses.values()), self.period_s, clock)
            self._start_events(rec)
            while not self.finished:
                try:
                    engine.run(self.step, after=self._after_cycle)
                except KeyboardInterrupt:
                    if self.ctx.stopping or self.finished:
                        raise
                    self.request_stop("operator stop (Ctrl-C)")
                    continue
                except DriveError as exc:
                    # a bus that failed in begin/end_cycle: the drives on it are faulted;
                    # the loop goes on (the engine resumes) so that the others stop synchronized
                    self._alarm(Alarm("drive_fault", f"bus error: {exc}", exc.axis, exc.code))
                    if self.finished:
                        break
                    continue
                except ControllerError as exc:
                    if self._failed_cycles > MAX_FAILED_CYCLES or self.finished:
                        raise
                    self.internal_error("the cycle", exc)
                    continue
                except Exception as exc:  # a bus, a simulator or the engine itself: stop, never exit
                    if self.finished:
                        raise
                    self.internal_error("the cycle", exc)
                    continue
                break
        except BaseException as exc:
            error = exc
            raise
        finally:
            self._finish(error)
        return self.result()

    def _start_events(self, rec: Recorder) -> None:
        rec.event(0.0, 0, "start", f"job {self.job.name or self.job.file}", dry_run=self.opt.dry_run)
        if self.opt.dry_run:
            rec.event(
                0.0,
                0,
                "dry_run",
                f"dry run: X stays {self.plan.dry_offset:.3f} mm further out, nothing is cut",
            )
        if self.infeed_correction_mm:
            span = self.opt.measured_span_mm
            rec.event(
                0.0,
                0,
                "infeed_correction",
                f"measure-and-correct: the last cut's X moves {self.infeed_correction_mm:+.4f} mm"
                + (f" (measured span {span:g} mm)" if span is not None else ""),
                dx_mm=self.infeed_correction_mm,
                measured_span_mm=span,
            )

    def _after_cycle(self) -> None:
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
        assert ctx is not None and self._gen is not None and sup is not None and self._engine is not None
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
        assert self._gen is not None
        try:
            next(self._gen)
        except StopIteration:
            self.finished = True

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

    def _alarm(self, al: Alarm) -> None:
        rec, ctx = self.recorder, self.ctx
        assert rec is not None and ctx is not None
        cyc = ctx.cycle
        self.alarms.append(al)
        rec.event(
            cyc.t_s if cyc else 0.0,
            cyc.n if cyc else 0,
            "alarm",
            al.message,
            axis=al.axis,
            code=al.code,
            alarm=al.kind,
            during_stop=ctx.stopping,
        )
        if al.stop and not ctx.stopping and self._gen is not None:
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
        self._gen = synchronized_stop(ctx)
        ctx.phase = "stop"

    def _record(self, cycle: Cycle) -> None:
        ctx, rec = self.ctx, self.recorder
        assert ctx is not None and rec is not None
        ax = ctx.axes
        row = [cycle.t_s]
        for letter in ("B", "C", "X", "Y", "Z"):
            a = ax.get(letter)
            if a is None:
                row += [0.0, 0.0]
            elif letter not in ctx.referenced:
                row += [math.nan, math.nan]  # not referenced yet: no machine position
            else:
                row += [a.to_units(a.cmd_counts), a.act]
        e_um = self.sync_error_um
        row += [e_um, e_um / ctx.monitors.um_per_table_deg() * 3600.0]
        for letter in ("B", "C", "X", "Y", "Z"):
            a = ax.get(letter)
            row.append(a.act_vel if a is not None else 0.0)
        row += [
            PHASE_CODES[ctx.phase],
            ctx.coupling.state.value,
            1.0 if ctx.stopping else 0.0,
            float(ctx.cut_index),
            ctx.face_fraction,
        ]
        rec.row(row)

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

    def _finish(self, error: BaseException | None) -> None:
        rec, ctx = self.recorder, self.ctx
        t = ctx.t if ctx else 0.0
        n = ctx.cycle.n if ctx and ctx.cycle else 0
        try:
            for a in self.rt.axes.values():
                a.drive.release(self.owner)  # never raises (drivers/base.py)
            self.rt.close()
        except Exception as exc:
            if rec is not None and not rec.closed:
                rec.event(t, n, "error", f"shutdown: {exc!r}")
            if error is None:
                raise
        finally:
            if rec is not None and not rec.closed:
                if error is not None:
                    rec.event(t, n, "error", f"run ended by {error!r}")
                rec.event(t, n, "end", "completed" if self.completed else f"stopped: {self.stop_reason}")
                rec.close(
                    {
                        "result": {
                            "completed": self.completed,
                            "stop_reason": self.stop_reason,
                            "phase_deg": ctx.phase_obtained_deg if ctx else None,
                            "phase_measured_deg": ctx.phase_measured_deg if ctx else None,
                            "homed": list(ctx.homed) if ctx else [],
                            "cycles": rec.rows,
                            "aborted_before_start": rec.rows == 0,
                        }
                    }
                )

    def result(self) -> RunResult:
        ctx = self.ctx
        r_p = self.job.gear.pitch_radius_mm
        eng = self._engine.stats if self._engine else EngineStats()
        return RunResult(
            self.recorder.npz_path if self.recorder else None,
            ctx.t if ctx else 0.0,
            eng.cycles,
            summarize(self._supervisor.sync_cut_um if self._supervisor else [], r_p),
            summarize(self._supervisor.sync_all_um if self._supervisor else [], r_p),
            list(self.alarms),
            self.stop_reason,
            self.completed,
            eng,
            ctx.monitors.max_stop_error_um if ctx else 0.0,
            ctx.x_retracted if ctx else True,
            ctx.phase_obtained_deg if ctx else None,
            self.recorder.events if self.recorder else 0,
            ctx.phase_measured_deg if ctx else None,
            self.infeed_correction_mm,
            tuple(ctx.homed) if ctx else (),
        )


def _slug(text: str) -> str:
    out = "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in text.strip())
    return out.strip("-") or "hobsync-run"


__all__ = ["JobRunner", "Progress", "RunOptions", "RunResult"]
