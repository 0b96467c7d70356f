"""What the controller's commands do in the cycle thread, and what it makes of a failed
cycle and of a job's end (the :class:`~.controller.MachineController` queues them)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hobsync.controller.errors import DriveError
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.runner import JobRunner
from hobsync.controller.runtime.stop import drives_stop
from hobsync.drivers.base import Lifecycle


def set_held(r: JobRunner, held: bool) -> None:
    """Feed hold on or off (:mod:`hobsync.controller.runtime.operate` carries it out)."""
    assert r.ctx is not None
    r.ctx.held = held
    r.ctx.event("hold" if held else "resume", "feed hold" if held else "feed resumed")


def apply_overrides(ctx: Any, feed: float | None, hob: float | None) -> None:
    """The overrides in force from this cycle on (already checked against the machine's limits)."""
    assert ctx is not None
    if feed is not None:
        ctx.feed_override = float(feed)
    if hob is not None:
        ctx.hob_override = float(hob)
    ctx.event(
        "override",
        f"overrides: feed {ctx.feed_override:.0%}, hob {ctx.hob_override:.0%}",
        feed=ctx.feed_override,
        hob=ctx.hob_override,
    )


def estop_now(r: JobRunner | None) -> None:
    """Every drive stops on its own quick-stop ramp (the ramps keep the coupled axes together)."""
    if r is not None and r.ctx is not None:
        r.ctx.stopping = True
        r.ctx.stop_reason = "emergency stop"
        r.start_activity("estop", drives_stop(r.ctx))


def reset_faults(rt: MachineRuntime, r: JobRunner | None) -> None:
    """The drives' faults reset (a cause still there: logged, the drive stays in FAULT); the
    axes must be referenced again."""
    for a in rt.axes.values():
        if a.drive.state is Lifecycle.FAULT:
            a.drive.reset_fault()
    if r is not None and r.ctx is not None:
        r.reset_after_fault()


def cycle_failed(r: JobRunner | None, exc: Exception, log: Callable[..., None]) -> bool:
    """An exception out of the cycle (a bus, a simulator, the engine) becomes the
    synchronized stop, or the drives' own stop when the stop itself keeps failing.
    Returns True when the controller must latch a fault itself."""
    if r is None or r.ctx is None:
        log("error", f"the cycle failed: {exc!r}")
        return True
    if isinstance(exc, DriveError):  # a bus that failed in begin/end_cycle
        r.alarm_from(exc)
    elif r.ctx.stopping and r.activity == "estop":
        log("error", f"the cycle failed during the drives' own stop: {exc!r}")
    elif r.too_many_failures:  # the stop itself keeps failing: the drives stop themselves
        log("error", f"the cycle keeps failing: {exc!r}; every drive stops on its own ramp")
        r.start_activity("estop", drives_stop(r.ctx))
        return True
    else:
        r.internal_error("the cycle", exc)
    return False


def result_of(r: JobRunner, *, completed: bool) -> dict[str, Any]:
    """The last result of the status snapshot, for a job that ended."""
    assert r.ctx is not None
    return {
        "completed": completed,
        "record": str(r.records.paths[-1]) if r.records.paths else None,
        "records": [str(p) for p in r.records.paths],
        "stop_reason": None if completed else r.ctx.stop_reason,
        "part_times_s": list(r.ctx.part_times_s),
    }
