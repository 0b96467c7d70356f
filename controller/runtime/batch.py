"""A job as one batch: open its machine, run the job to its end, close everything.

:func:`run_batch` is what :meth:`JobRunner.run <hobsync.controller.runtime.runner.JobRunner.run>`
does: the tests, the benchmarks and the fault matrix run jobs this way.  ``hobsync run``
and ``hobsync serve`` go through the machine controller instead
(:mod:`hobsync.controller.control`), which keeps the machine open between jobs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hobsync.controller.errors import ControllerError, DriveError

from .engine import CyclicEngine

if TYPE_CHECKING:
    from .outcome import RunResult

JobRunner = Any  #: a :class:`~hobsync.controller.runtime.runner.JobRunner` (not imported: no cycle)


def run_batch(r: JobRunner, clock: Any) -> RunResult:
    """Open the machine, run the job on ``clock`` (SimClock or WallClock), close
    everything and finish the record, also on errors and Ctrl-C."""
    rec = r.records.open(0)
    error: BaseException | None = None
    try:
        try:
            r.rt.open()
        except DriveError as exc:
            r.start_failed(exc)
            raise
        engine = CyclicEngine(list(r.rt.buses.values()), r.period_s, clock)
        r.attach(clock, engine)
        r.write_start_events(rec)
        r.start_job()
        r.batch = True
        while not r.finished:
            try:
                engine.run(r.step, after=r.after_cycle)
            except KeyboardInterrupt:
                if r.ctx.stopping or r.finished:
                    raise
                r.request_stop("operator stop (Ctrl-C)")
                continue
            except DriveError as exc:
                # a bus that failed in begin/end_cycle: the drives on it are faulted;
                # the loop goes on (the engine resumes) so that the others stop synchronized
                r.alarm_from(exc)
                if r.finished:
                    break
                continue
            except ControllerError as exc:
                if r.too_many_failures or r.finished:
                    raise
                r.internal_error("the cycle", exc)
                continue
            except Exception as exc:  # a bus, a simulator or the engine itself: stop, never exit
                if r.finished:
                    raise
                r.internal_error("the cycle", exc)
                continue
            break
    except BaseException as exc:
        error = exc
        raise
    finally:
        _finish(r, error)
    return r.result()


def _finish(r: JobRunner, error: BaseException | None) -> None:
    rec, ctx = r.recorder, r.ctx
    t = ctx.t if ctx else 0.0
    n = ctx.cycle.n if ctx and ctx.cycle else 0
    try:
        r.detach()
        r.rt.close()
    except Exception as exc:
        if rec is not None and not rec.closed:
            rec.event(t, n, "error", f"shutdown: {exc!r}")
        if error is None:
            raise
    finally:
        r.close_record(completed=r.completed, error=error)
