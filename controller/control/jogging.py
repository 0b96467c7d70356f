"""Which jog is allowed when, and how the controller starts one.

* **Ready** (referenced, coupling off, no job running): X, Y, Z and A jog, one move at a
  time per axis; a new jog of a moving axis is planned from its present motion.  Z and Y
  only with X at its clearance position (the hob must be out of the blank), and X never
  to a position inside the blank's tip (``JobPlan.x_touch``).
* **Feed hold** (coupling engaged, the hob turning): only Z and Y (:data:`COUPLED_JOG_AXES`),
  once the hold has taken effect (the feed axes stand); the table follows through the A'
  terms of the coupling, as FANUC's helical compensation does in manual mode.
* Every jog stays inside the axis's soft limits (``min_position``/``max_position``).
* A jog is by a distance, or at a velocity: the axis then runs towards :func:`jog_end` (the
  soft limit, the blank's tip for X) while the request is repeated within
  :data:`~hobsync.controller.runtime.operate.TIMEOUT_JOG_KEEPALIVE_S`, and brakes when the
  repeats end or a velocity of 0 comes.  A repeat (same axis, same direction) and a stop
  are always accepted while the jog runs.

A refused jog raises :class:`~.state.CommandRefused` with the reason (HTTP 409); a jog of an
axis the machine does not have, or a distance that is not a finite number, raises
:class:`~.state.BadCommand` (HTTP 400).
"""

from __future__ import annotations

from typing import Any

from hobsync.controller.runtime.operate import (
    COUPLED_JOG_AXES,
    UNCOUPLED_JOG_AXES,
    JogRequest,
    jog_moves,
    wait_jogs,
)
from hobsync.controller.runtime.sequence import enable_cyclic
from hobsync.controller.runtime.stop import X_REACHED_TOL_MM

from .state import BadCommand, CommandRefused, State, finite_number

MAX_JOG_DISTANCE = 1000.0  #: mm or deg: one jog request moves at most this far
END_OF_TRAVEL_TOL = 1e-6  #: mm or deg: an axis this close to its end has no travel left


def check_jog(
    r: Any,
    state: State,
    axis: str,
    distance: Any = None,
    *,
    velocity: Any = None,
    queued: bool = False,
) -> JogRequest:
    """The jog of ``axis`` by ``distance``, or at ``velocity`` (units/s; 0 stops a velocity
    jog), if it is allowed now (see the module docstring); refused otherwise.  ``r``: the
    job's runner; ``queued``: a jog waits for the next cycle."""
    ctx = r.ctx
    if axis not in ctx.axes:
        raise BadCommand(f"jog: the machine has no axis {axis!r} (axes: {', '.join(ctx.axes)})")
    if (distance is None) == (velocity is None):
        raise BadCommand("jog: give a distance or a velocity (one of them)")
    if velocity is not None:
        if not finite_number(velocity):
            raise BadCommand("jog: the velocity must be a finite number (0 stops the jog)")
        if velocity == 0:
            return JogRequest(axis, velocity=0.0)  # stops the axis's velocity jog, if any
        to = ctx.motion[axis].target
        if axis in ctx.jog_keepalive and to is not None and (to - ctx.motion[axis].p) * velocity > 0:
            return _velocity_request(r, state, axis, float(velocity), renew=True)
    elif not finite_number(distance) or distance == 0 or abs(distance) > MAX_JOG_DISTANCE:
        raise BadCommand(f"jog: the distance must be a finite number, not 0, at most {MAX_JOG_DISTANCE:g}")
    _check_allowed(r, state, axis, queued=queued)
    if velocity is not None:
        return _velocity_request(r, state, axis, float(velocity))
    _check_target(r, state, axis, ctx.motion[axis].p + distance)
    return JogRequest(axis, float(distance))


def _check_allowed(r: Any, state: State, axis: str, *, queued: bool) -> None:
    """A new jog of ``axis``: the axis may jog in this state and the machine is ready for it."""
    ctx = r.ctx
    if state is State.HOLD:
        if axis not in COUPLED_JOG_AXES:
            raise CommandRefused(
                "jog",
                state,
                f"{axis} does not jog with the coupling engaged (jog {' or '.join(COUPLED_JOG_AXES)})",
            )
        if not ctx.feed_held:
            raise CommandRefused("jog", state, f"the feed hold has not taken effect yet (phase {ctx.phase})")
        if ctx.jog is not None or ctx.jogging or queued:
            raise CommandRefused("jog", state, "a jog is in progress")
    else:
        if axis not in UNCOUPLED_JOG_AXES:
            raise CommandRefused(
                "jog", state, f"{axis} does not jog (the hob spindle and the table turn only in a job)"
            )
        if axis in ctx.jog_keepalive:
            raise CommandRefused("jog", state, f"{axis} is in a velocity jog (stop it first: velocity 0)")
        if r.activity == "jog" and ctx.phase != "jog":
            raise CommandRefused("jog", state, "the drives are being enabled for the jog (try again)")
        if axis in ("Z", "Y") and ctx.axes["X"].act < r.plan.x_clear - X_REACHED_TOL_MM:
            raise CommandRefused(
                "jog",
                state,
                f"{axis} jogs only with X at its clearance {r.plan.x_clear:.3f} mm (jog X out first)",
            )


def _check_target(r: Any, state: State, axis: str, target: float) -> None:
    cfg = r.ctx.axes[axis].config
    lo, hi = cfg.min_position, cfg.max_position
    if (lo is not None and target < lo) or (hi is not None and target > hi):
        raise CommandRefused(
            "jog", state, f"{axis} to {target:.3f} {cfg.unit} leaves the soft limits [{lo}, {hi}]"
        )
    if axis == "X" and target < r.plan.x_touch:
        raise CommandRefused(
            "jog",
            state,
            f"X to {target:.3f} mm would enter the blank (its tip at X = {r.plan.x_touch:.3f} mm)",
        )


def jog_end(r: Any, axis: str, direction: int) -> float:
    """The farthest a velocity jog of ``axis`` in ``direction`` (+1, -1) may go from where
    the axis is: its soft limit, the blank's tip for X, :data:`MAX_JOG_DISTANCE`."""
    ctx = r.ctx
    cfg = ctx.axes[axis].config
    p = ctx.motion[axis].p
    if direction > 0:
        ends = [p + MAX_JOG_DISTANCE, *([cfg.max_position] if cfg.max_position is not None else [])]
        return min(ends)
    ends = [p - MAX_JOG_DISTANCE, *([cfg.min_position] if cfg.min_position is not None else [])]
    if axis == "X":
        ends.append(r.plan.x_touch)
    return max(ends)


def _velocity_request(r: Any, state: State, axis: str, velocity: float, *, renew: bool = False) -> JogRequest:
    direction = 1 if velocity > 0 else -1
    to = jog_end(r, axis, direction)
    if (to - r.ctx.motion[axis].p) * direction <= END_OF_TRAVEL_TOL:
        raise CommandRefused("jog", state, f"{axis} is at the end of its travel in that direction ({to:.3f})")
    return JogRequest(axis, velocity=velocity, to=to, renew=renew)


def check_not_jogging(r: Any, state: State, command: str) -> None:
    """``home``, ``start`` and ``load`` wait until the jogs have ended."""
    if r is not None and r.activity == "jog":
        raise CommandRefused(command, state, "a jog is in progress (wait for it to end, or stop it)")


def check_resume(r: Any, state: State, *, queued: bool) -> None:
    """A resume waits for the jog of the hold to end (refused while one is queued or runs)."""
    ctx = r.ctx
    if ctx is not None and (ctx.jog is not None or ctx.jogging or queued):
        raise CommandRefused("resume", state, "a jog is in progress (resume when it has ended)")


def jog_activity(r: Any, state: State, req: JogRequest) -> None:
    """Start the jog (cycle thread): part of the hold when coupled, else an activity of its
    own that enables the drives (in their cyclic modes) and waits for every jog to end.  A
    velocity jog's repeat or stop goes to the jog that runs."""
    ctx = r.ctx
    if req.velocity == 0 or req.renew:  # the stop or the repeat of a jog that runs
        jogs = r.activity == "jog" or ctx.jogging
        if jogs and (req.velocity == 0 or req.axis in ctx.jog_keepalive):
            jog_moves(ctx, req)
        return
    if state is State.HOLD:
        ctx.jog = req
    elif r.activity == "jog":
        jog_moves(ctx, req)  # planned from the present motion; the running activity waits for it
    else:
        r.start_activity("jog", _ready_jog(ctx, req))


def _ready_jog(ctx: Any, req: JogRequest) -> Any:
    yield from enable_cyclic(ctx)
    ctx.set_phase("jog")
    jog_moves(ctx, req)
    yield from wait_jogs(ctx, tuple(ctx.motion))
    for letter in UNCOUPLED_JOG_AXES:
        if letter in ctx.motion:
            ctx.motion[letter].reset(ctx.motion[letter].p)
    ctx.set_phase("done")
