"""The machine controller: one object, one state machine, one control API.

:class:`MachineController` owns the open machine (:class:`~hobsync.controller.runtime.machine.MachineRuntime`)
and its cycle, and the job loaded on it (a :class:`~hobsync.controller.runtime.runner.JobRunner`
attached to the open machine).  Every transport calls the same methods: ``load``, ``home``,
``start``, ``hold``, ``resume``, ``stop``, ``reset``, ``confirm``, ``set_override``, ``jog``,
``estop``, and reads ``status()`` and ``events_since()``.  ``hobsync run`` (terminal) and
``hobsync serve`` (HTTP) are two clients of it.

**Threads.**  The cycle runs in one thread (:meth:`run`, or :meth:`start_thread`).  A command
is checked in the caller's thread against the present state (:mod:`.state`: refused with a
reason, never queued silently) and then carried out by the cycle thread at the start of its
next cycle, so every change of the machine happens in the cycle.  The cycle publishes the
status snapshot (:mod:`.status`) by swapping one reference; readers copy it.  Events go to a
bounded log with sequence numbers (:meth:`events_since`).

**Jobs and records.**  ``load`` validates the job (every problem, before any motion) and
attaches it to the open machine, so that it can be homed and jogged.  Each ``start`` runs a
fresh :class:`JobRunner` of the loaded job, which takes over the referencing and the
operator's confirmed settings (mounted hob, manual swivel) of the one before.  Its records
(one per part, :mod:`hobsync.controller.runtime.records`) count their time and cycles from
the start: the same job gives the same records whatever the machine did before, and
``hobsync run`` and ``hobsync serve`` give bit-identical records on the simulated clock.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hobsync.controller.config.model import Job, Machine
from hobsync.controller.config.profiles import load_job, resolve_path
from hobsync.controller.errors import DriveError, HobsyncError, Problem, ProfileError
from hobsync.controller.record.format import json_safe
from hobsync.controller.runtime.engine import Clock, Cycle, CyclicEngine
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.operate import stop_jogs
from hobsync.controller.runtime.runner import JobRunner, RunOptions, record_name
from hobsync.drivers.base import DriveEvent

from . import quality
from .actions import apply_overrides, cycle_failed, estop_now, reset_faults, result_of, set_held
from .jogging import check_jog, check_not_jogging, check_resume, jog_activity
from .state import CommandRefused, State, check_legal, check_override, state_of
from .status import EventLog, SyncWindow, snapshot

EVENT_LOG = 5000  #: events kept for readers (``events_since``)
SETTLE_QUIET_S = 0.2  #: open(): the drives are settled after this long without an event
TIMEOUT_SETTLE_S = 5.0  #: open(): at most this long
PUBLISH_EVERY_CYCLES = 5  #: the status snapshot is rebuilt this often (10 ms at 2 ms cycles)
Command = tuple[str, Callable[[Cycle], None]]
#: the states in which shutdown() stops the machine first (and a ready machine that jogs)
MOVING = (State.HOMING, State.RUNNING, State.HOLD, State.AWAITING, State.STOPPING)


class MachineController:
    """The controller of one machine (see the module docstring)."""

    def __init__(
        self,
        machine: Machine,
        clock: Clock,
        *,
        record_dir: Path = Path("."),
        runtime: MachineRuntime | None = None,
        bus_override: str | None = None,
    ):
        self.machine = machine
        self.clock = clock
        self.record_dir = Path(record_dir)
        self.rt = runtime or MachineRuntime(machine, bus_override=bus_override)
        self.runner: JobRunner | None = None  #: the job on the machine (loaded or running)
        self.engine: CyclicEngine | None = None
        self.state = State.IDLE
        self.last_result: dict[str, Any] | None = None
        self.jobs_ended = 0  #: jobs that ended (completed or stopped) since open
        self.cycles = 0
        self.machine_time_s = 0.0
        self._job: Job | None = None
        self._options = RunOptions(unattended=False)
        self._queue: deque[Command] = deque()
        self._lock = threading.Lock()  #: commands: check the state and queue, atomically
        self._status: dict[str, Any] = {}
        self._status_json: tuple[dict[str, Any], bytes] | None = None
        self._log_book = EventLog(EVENT_LOG)
        self._sync = SyncWindow(machine.cycle_s)
        self._fault = False  #: latched: a stop on an alarm ended (reset clears it)
        self._estop = False
        self._closing = False
        self._until: Callable[[], bool] | None = None
        self._thread: threading.Thread | None = None
        self._prev_activity: str | None = None
        self._idle_events: list[DriveEvent] = []
        self._runs = itertools.count(1)
        #: a cycle start waits (at most this many cycles) for the phase of the drives' slowest
        #: reports that the first cycle has, so that the job sees the same data as on a fresh machine
        self._report_cycles = 1

    # -- open / close / the cycle -------------------------------------------------------
    def open(self) -> None:
        """Open the machine (buses, drives configured, not enabled, simulators) and run the
        cycle until the drives are settled.  DriveError: the machine did not start."""
        self.rt.open()
        for a in self.rt.axes.values():
            a.drive.add_listener(self._on_idle_drive_event)
        # no per-cycle compute times: the machine may run for days
        self.engine = CyclicEngine(
            list(self.rt.buses.values()), self.machine.cycle_s, self.clock, keep_compute_times=False
        )
        self._report_cycles = math.lcm(*(a.drive.capabilities.report_cycles for a in self.rt.axes.values()))
        _settle(self)

    def start_thread(self) -> None:
        """Run the cycle in a thread of its own (the service, the terminal)."""
        self._thread = threading.Thread(target=self.run, name="hobsync-cycle", daemon=True)
        self._thread.start()

    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Run the cycle here until :meth:`close` (or ``until()`` is true).  An exception
        from a bus, a simulator or the engine becomes the synchronized stop, never an exit."""
        engine = self.engine
        assert engine is not None, "open() first"
        self._until = until
        while not self._closing and not (until is not None and until()):
            try:
                engine.run(self.step, after=lambda: self.rt.after_cycle(self.machine.cycle_s))
            except KeyboardInterrupt:
                self.stop_now("operator stop (Ctrl-C)")
            except Exception as exc:
                self._fault = cycle_failed(self.runner, exc, self._log) or self._fault

    def step(self, cycle: Cycle) -> bool:
        """One cycle: the queued commands, the job's cycle, the state, the snapshot."""
        self.cycles = cycle.n
        self.machine_time_s = cycle.t_s
        while self._queue:
            name, fn = self._queue[0]
            if name == "start" and (cycle.n - 1) % self._report_cycles:
                break  # a job starts at the phase of the drives' reports a fresh machine has
            self._queue.popleft()
            try:
                fn(cycle)
            except HobsyncError as exc:  # the machine changed since the command was accepted
                self._log("refused", f"{name}: {exc}")
        if self.runner is not None:
            self.runner.step(cycle)
            self._sync.add(self.runner.sync_error_um)
        else:
            self._read_idle()
        before = self.state
        self._track()
        if before is not self.state or cycle.n % PUBLISH_EVERY_CYCLES == 0:
            self._publish()
        return not self._closing and not (self._until is not None and self._until())

    def shutdown(self, timeout_s: float) -> None:
        """Stop a machine that moves (the synchronized stop and retract, waited for at most
        ``timeout_s`` of wall time), then :meth:`close`."""
        r = self.runner
        still_moving = lambda: self.state in MOVING or (r is not None and r.activity == "jog")  # noqa: E731
        if self._thread is not None and self._thread.is_alive() and still_moving():
            if r is not None and r.activity == "jog":
                self.stop()  # the jogs brake on their ramps
            elif r is not None and self.state is not State.STOPPING:
                r.request_stop("operator stop (the service shuts down)")
            t_end = time.monotonic() + timeout_s
            time.sleep(0.05)
            while still_moving() and time.monotonic() < t_end and self._thread.is_alive():
                time.sleep(0.02)
        self.close()

    def close(self) -> None:
        """Stop the cycle, finish the open record, give the machine back."""
        self._closing = True
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)
        try:
            if self.runner is not None:
                self.runner.close_record(completed=False)
                self.runner.detach()
            for a in self.rt.axes.values():
                a.drive.remove_listener(self._on_idle_drive_event)
        finally:
            self.rt.close()

    # -- state ----------------------------------------------------------------------------
    def _on_idle_drive_event(self, ev: DriveEvent) -> None:
        """Drive events before a job is loaded (a loaded job's supervisor takes them)."""
        if self.runner is None:
            self._idle_events.append(ev)

    def _read_idle(self) -> None:
        """No job loaded: the drives are read to surface their errors and events."""
        events, self._idle_events = self._idle_events, []
        for ev in events:
            self._log(ev.kind.value, ev.message, axis=ev.axis, code=ev.code)
        for a in self.rt.axes.values():
            try:
                a.drive.read()
            except DriveError as exc:
                self._log("fault", str(exc), axis=a.letter, code=exc.code)
                self._fault = True

    def _track(self) -> None:
        """The state from what the job's runner does; the result of a job or a stop."""
        r = self.runner
        activity = r.activity if r is not None else None
        prev, self._prev_activity = self._prev_activity, activity
        if r is not None and r.ctx is not None and prev in ("job", "stop", "estop") and activity is None:
            completed = prev == "job" and r.ctx.completed
            if not completed:
                r.close_record(completed=False)
                reason = r.ctx.stop_reason or ""
                self._fault = self._fault or not reason.startswith("operator")
            self._result(completed=completed)
        self.state = state_of(r, activity, fault=self._fault, estop=self._estop)

    def _result(self, *, completed: bool) -> None:
        assert self.runner is not None
        self.jobs_ended += 1
        self.last_result = result_of(self.runner, completed=completed)
        self._log(
            "result", "job completed" if completed else f"job stopped: {self.last_result['stop_reason']}"
        )

    def _publish(self) -> None:
        self._status = snapshot(self, self.state, self._sync)

    def _log(self, kind: str, message: str, **fields: Any) -> None:
        self._on_event(
            {"t_s": self.machine_time_s, "cycle": self.cycles, "kind": kind, "message": message, **fields}
        )

    def _on_job_event(self, entry: dict[str, Any]) -> None:
        """A job's event: the log keeps one time line (the machine's); the job's own time
        and cycle, as in its record, ride along as ``job_t_s`` and ``job_cycle``."""
        own = {"t_s": self.machine_time_s, "cycle": self.cycles}
        self._on_event({**entry, **own, "job_t_s": entry["t_s"], "job_cycle": entry["cycle"]})

    def _on_event(self, entry: dict[str, Any]) -> None:
        self._log_book.append(entry)

    # -- reading --------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """A copy of the newest snapshot (never blocks the cycle)."""
        return copy.deepcopy(self._status)

    def status_json(self) -> bytes:
        """The newest snapshot as JSON, serialized once per snapshot by its first reader
        (the HTTP readers share it: a read costs the cycle thread nothing)."""
        snap, cached = self._status, self._status_json
        if cached is None or cached[0] is not snap:
            cached = (snap, json.dumps(json_safe(snap), allow_nan=False).encode())
            self._status_json = cached
        return cached[1]

    def events_since(self, seq: int) -> list[dict[str, Any]]:
        """The events with a sequence number above ``seq`` (the oldest may have gone)."""
        return self._log_book.since(seq)

    @property
    def latest_seq(self) -> int:
        """The sequence number of the newest event (0: none yet)."""
        return self._log_book.latest

    @property
    def job(self) -> Job | None:
        return self._job

    # -- commands ---------------------------------------------------------------------------
    def _submit(
        self, name: str, fn: Callable[[Cycle], None], check: Callable[[], None] | None = None
    ) -> None:
        with self._lock:
            check_legal(name, self.state)
            if check is not None:
                check()
            self._queue.append((name, fn))
        self._log("command", name)

    def _jog_queued(self) -> bool:
        return any(name == "jog" for name, _ in self._queue)

    def _need_job(self, name: str) -> JobRunner:
        if self.runner is None or self.runner.ctx is None:
            raise CommandRefused(name, self.state, "load a job first (its coupling and windows come from it)")
        return self.runner

    def check(self, job: Job, options: RunOptions | None = None) -> list[Problem]:
        """Every problem of running ``job`` with ``options`` on this machine (no bus needed)."""
        try:
            self._runner(job, options or RunOptions(unattended=False), None)
        except ProfileError as exc:
            return list(exc.problems)
        return []

    def record_start_failure(self, job: Job, options: RunOptions, record_path: Path, exc: DriveError) -> Path:
        """The machine did not open (``open`` raised ``exc``): the job's record says why."""
        failed = self._runner(job, options, record_path)
        failed.start_failed(exc)
        failed.close_record(completed=False)
        return failed.records.paths[-1]

    def _runner(self, job: Job, options: RunOptions, record_path: Path | None) -> JobRunner:
        """A runner of ``job`` (ProfileError: every problem of the job on this machine)."""
        return JobRunner(job, self.rt, dataclasses.replace(options, record_path=record_path))

    def load(self, ref: str | Path | Job, options: RunOptions | None = None) -> list[Problem]:
        """Load a job (name, path or a loaded :class:`Job`) with ``options`` (dry run,
        faults, ...): every problem, or [] and the job is loaded at the next cycle."""
        with self._lock:
            check_legal("load", self.state)
        opts = options or RunOptions(unattended=False)
        try:
            job = ref if isinstance(ref, Job) else load_job(resolve_path(str(ref), "jobs"))
            if Path(job.machine.file).resolve() != Path(self.machine.file).resolve():
                return [
                    Problem(
                        job.file,
                        "job.machine",
                        f"this controller runs {self.machine.file}, not {job.machine.file}",
                    )
                ]
            runner = self._runner(job, opts, None)
        except ProfileError as exc:
            return list(exc.problems)
        self._job, self._options = job, opts

        def swap(_cycle: Cycle) -> None:
            self._take_over(runner)
            runner.ctx.event("load", f"job {job.name or job.file} loaded")  # type: ignore[union-attr]

        self._submit("load", swap, lambda: check_not_jogging(self.runner, self.state, "load"))
        return []

    def _take_over(self, runner: JobRunner) -> None:
        """``runner`` takes the open machine over from the present one (cycle thread)."""
        assert self.engine is not None
        old = self.runner
        if old is not None:
            old.close_record(completed=False)
            old.detach()
        runner.event_sink = self._on_job_event
        runner.attach(self.clock, self.engine, referenced=old.ctx if old is not None else None)
        self.runner = runner

    def home(self) -> None:
        r = self._need_job("home")
        from hobsync.controller.runtime.sequence import home

        def check() -> None:
            check_not_jogging(r, self.state, "home")
            refuse_if_queued(self._queue, self.state, "home", ("home", "start"))

        self._submit("home", lambda _c: r.start_activity("home", home(r.ctx)), check)  # type: ignore[arg-type]

    def start(self, *, unattended: bool = False, record_path: Path | None = None) -> Path:
        """Cycle start (homes first when the axes are not referenced); returns the record
        name.  ``unattended``: prompts are confirmed as they come (``--yes``)."""
        self._need_job("start")
        assert self._job is not None
        job = self._job
        path = record_path or self.record_dir / f"{record_name(job)}-{next(self._runs)}"
        runner = self._runner(job, dataclasses.replace(self._options, unattended=unattended), path)

        def go(cycle: Cycle) -> None:
            self._take_over(runner)
            runner.start_job(at=cycle)

        def check() -> None:
            check_not_jogging(self.runner, self.state, "start")
            refuse_if_queued(self._queue, self.state, "start", ("home", "start"))

        self._submit("start", go, check)
        return path

    def hold(self) -> None:
        r = self._need_job("hold")
        self._submit("hold", lambda _c: set_held(r, True))

    def resume(self) -> None:
        """Resume the feed; refused while a jog of the hold is queued or runs."""
        r = self._need_job("resume")
        check = lambda: check_resume(r, self.state, queued=self._jog_queued())  # noqa: E731
        self._submit("resume", lambda _c: set_held(self.runner or r, False), check)

    def stop(self) -> None:
        """The synchronized stop and retract; in ``ready``, the jogs brake."""
        self._need_job("stop")

        def go(_cycle: Cycle) -> None:
            r = self.runner
            assert r is not None and r.ctx is not None
            if r.activity == "jog":
                stop_jogs(r.ctx)
            elif r.activity is not None:
                r.request_stop("operator stop")

        self._submit("stop", go)

    def stop_now(self, reason: str) -> None:
        """A stop from the cycle thread itself (Ctrl-C), whatever the state."""
        if self.runner is not None and self.state in (
            State.HOMING,
            State.RUNNING,
            State.HOLD,
            State.AWAITING,
        ):
            self.runner.request_stop(reason)

    def confirm(self, prompt_id: str) -> None:
        r = self._need_job("confirm")

        def check() -> None:
            p = r.ctx.prompt if r.ctx else None
            if p is None or p.id != prompt_id:
                raise CommandRefused(
                    "confirm", self.state, f"no prompt {prompt_id!r} waits (now: {p.id if p else 'none'})"
                )

        self._submit("confirm", lambda _c: r.ctx.confirmed.add(prompt_id), check)  # type: ignore[union-attr]

    def measured(self, *, span_mm: float | None = None, over_balls_mm: float | None = None) -> dict[str, Any]:
        """A part's measured W_k or M_dK corrects the next part's last cut (:mod:`.quality`)."""
        r = self._need_job("measured")
        corr = quality.correction(r, span_mm, over_balls_mm)
        self._submit("measured", lambda _c: quality.apply(r, corr), lambda: quality.check_prompt(r))
        return corr

    def set_override(self, feed: float | None = None, hob: float | None = None) -> None:
        """Feed and hob overrides, within the machine profile's ``[overrides]`` limits."""
        self._need_job("set_override")
        for name, value in (("feed", feed), ("hob", hob)):
            if value is not None:
                check_override(self.machine.overrides, name, value)

        def apply(_cycle: Cycle) -> None:
            assert self.runner is not None
            apply_overrides(self.runner.ctx, feed, hob)

        self._submit("set_override", apply)

    def jog(self, axis: str, distance: float | None = None, *, velocity: float | None = None) -> None:
        """Jog one axis by ``distance`` (mm or deg) or at ``velocity`` (mm/s or deg/s; repeat
        it to keep the axis running, 0 stops it); :mod:`.jogging` has the rules."""
        r = self._need_job("jog")
        with self._lock:
            check_legal("jog", self.state)
            req = check_jog(r, self.state, axis, distance, velocity=velocity, queued=self._jog_queued())
            state = self.state
            self._queue.append(("jog", lambda _c: jog_activity(r, state, req)))
        if velocity is None or axis not in (r.ctx.jog_keepalive if r.ctx else {}):
            self._log("command", "jog")

    def reset(self) -> None:
        """After a fault or an emergency stop, once its cause is gone: the drives' faults are
        reset and the axes must be referenced again."""
        self._submit("reset", self._do_reset)

    def _do_reset(self, _cycle: Cycle) -> None:
        reset_faults(self.rt, self.runner)
        self._fault = self._estop = False
        self._log("reset", "faults reset: reference the axes again")

    def estop(self) -> None:
        """Emergency stop: every drive stops on its own quick-stop ramp now (the ramps keep
        the coupled axes together); latched until reset.  Legal in every state."""

        def go(_cycle: Cycle) -> None:
            self._estop = True
            estop_now(self.runner)

        with self._lock:
            self._queue.appendleft(("estop", go))
        self._log("command", "estop")


def _settle(self: MachineController) -> None:
    """Run the cycle until the drives are quiet: no drive event for
    :data:`SETTLE_QUIET_S` (at most :data:`TIMEOUT_SETTLE_S`).  The drives' start-up
    transitions are then behind, so a job started at any later cycle finds the machine
    in the same state (and writes the same records)."""
    assert self.engine is not None
    quiet = max(1, round(SETTLE_QUIET_S / self.machine.cycle_s))
    limit = round(TIMEOUT_SETTLE_S / self.machine.cycle_s)
    state = {"last": 0, "events": 0}

    def settled() -> bool:
        seq = self._log_book.latest
        if seq != state["events"]:
            state["events"], state["last"] = seq, self.cycles
        return self.cycles - state["last"] >= quiet or self.cycles >= limit

    self.run(until=settled)
    self._until = None


def refuse_if_queued(queue: Any, state: State, command: str, names: tuple[str, ...]) -> None:
    """A check under the controller's lock: ``command`` is refused while one of ``names``
    waits in ``queue`` for its cycle (two cycle starts in one cycle would run the second
    over the first: two records, one of them cut short)."""
    waiting = [n for n, _ in queue if n in names]
    if waiting:
        raise CommandRefused(command, state, f"a {waiting[0]} is already on its way to the cycle")
