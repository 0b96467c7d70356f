"""What the operator changes while the machine runs: feed hold, overrides, jog.

**Feed-scaled moves** (:func:`feed_move`).  The feed axes' moves of a job (the axial pass of
Z, the radial infeed of X, their returns and approaches) are planned at the programmed
speed times the feed scale in force (``RunContext.feed_scale``: the feed override, 0 while
held; the axial feed also follows the hob's commanded speed, so that the feed per work
revolution stays as programmed under the hob override).  When the scale changes the move
is planned again from the axis's present state (position, velocity, acceleration) with
ruckig: a hold ramps the axis to standstill on its jerk-limited ramp and keeps it there;
resuming continues the same move to the same target.  The electronic cams X(Z) and Y(Z)
follow Z, so they hold with it.  The hob keeps turning and the table stays coupled
throughout.

**Hob override** (:func:`follow_hob_override`): the hob ramps to the programmed speed times
the override, within the hob's ramp limits; the table follows through the coupling.

**Jog**: a distance move of one axis at :data:`JOG_SPEED_SHARE` of its speed limit, or a
velocity jog: the axis runs at the given speed towards the end the controller allows (its
soft limit, the blank, :data:`~hobsync.controller.control.jogging.MAX_JOG_DISTANCE`) for
as long as the request is repeated within :data:`TIMEOUT_JOG_KEEPALIVE_S` (an HMI repeats
it while the jog key is held; a lost client cannot leave an axis running), and stops on its
ramp when the repeats end or a velocity of 0 comes.  Uncoupled
(the machine ready) X, Y, Z and A; during a feed hold with the coupling engaged, only Z and
Y, and the table follows through the A' terms of the coupling (FANUC's helical
compensation in manual mode).  The controller checks the soft limits and the blank before
it accepts a jog (:mod:`hobsync.controller.control`).
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass

from .context import RunContext

JOG_SPEED_SHARE = 0.2  #: a jog moves at this share of the axis's speed limit
COUPLED_JOG_AXES = ("Z", "Y")  #: the axes that may jog while the coupling is engaged
UNCOUPLED_JOG_AXES = ("X", "Y", "Z", "A")
HOB_RATIO_STEP = 1e-4  #: the axial feed follows the hob speed in steps of this share
TIMEOUT_JOG_KEEPALIVE_S = 0.5  #: a velocity jog stops unless it is repeated within this (machine time)


@dataclass(frozen=True)
class JogRequest:
    """A distance jog (``velocity`` None: by ``distance``) or a velocity jog (``velocity``
    units/s, signed, towards the end position ``to``; 0: stop the axis's velocity jog)."""

    axis: str
    distance: float = 0.0  #: mm or deg
    velocity: float | None = None  #: mm/s or deg/s
    to: float | None = None  #: the end a velocity jog may reach (mm or deg)
    renew: bool = False  #: the repeat of a running velocity jog (dropped if it has ended)


def feed_move(
    ctx: RunContext,
    letter: str,
    target: float,
    vmax: float,
    *,
    per_hob_rev_of: float | None = None,
    each_cycle: Callable[[], None] | None = None,
) -> Generator[None, None, None]:
    """Move ``letter`` to ``target`` at up to ``vmax`` times the feed scale (see the module
    docstring); one ``yield`` per cycle until the axis is at the target.  While held, a jog
    of a coupled axis requested by the operator (``ctx.jog``) is carried out.

    ``per_hob_rev_of``: the programmed hob speed (deg/s) ``vmax`` belongs to: the feed then
    follows the hob's commanded speed (times ``|v_B| / |per_hob_rev_of|``, to
    :data:`HOB_RATIO_STEP`), so the feed per revolution stays as programmed also while the
    hob ramps to a new override."""
    mo = ctx.motion[letter]
    hob = ctx.motion["B"]

    def scale() -> float:
        if per_hob_rev_of is None:
            return ctx.feed_scale
        ratio = round(abs(hob.v) / abs(per_hob_rev_of) / HOB_RATIO_STEP) * HOB_RATIO_STEP
        return ctx.feed_scale * ratio

    def plan(s: float) -> None:
        if s > 0:  # never above the axis's own speed limit, whatever the override
            mo.move_to(ctx.t, target, vmax=min(vmax * s, mo.vmax))
        else:
            mo.ramp_to(ctx.t, 0.0)

    s = scale()
    plan(s)
    while True:
        if each_cycle is not None:
            each_cycle()
        ctx.feed_held = s == 0 and mo.done(ctx.t)  # held and standing: coupled jogs may run
        if s > 0 and mo.done(ctx.t):
            return
        yield
        if ctx.held and ctx.jog is not None:
            yield from _jog_while_held(ctx)
            s = -1.0  # plan again from wherever the jog left the axes
        ctx.feed_held = False
        new = scale()
        if new != s:
            s = new
            plan(s)


def _jog_while_held(ctx: RunContext) -> Generator[None, None, None]:
    req = ctx.jog
    assert req is not None
    ctx.jog = None
    yield from jog(ctx, req)


def jog_moves(ctx: RunContext, req: JogRequest) -> None:
    """Plan the jog's move from the axis's present motion (a velocity jog: renew its
    keep-alive, or brake it when the velocity is 0)."""
    mo = ctx.motion[req.axis]
    a = ctx.axes[req.axis]
    unit = a.config.unit
    if req.velocity is None:
        target = (mo.target if mo.moving and mo.target is not None else mo.p) + req.distance
        ctx.event(
            "jog", f"jog {req.axis} by {req.distance:+g} {unit} to {target:.4f}", axis=req.axis, to=target
        )
        mo.move_to(ctx.t, target, vmax=JOG_SPEED_SHARE * a.config.max_speed_units_per_s)
    elif req.velocity == 0:  # stops the axis's jog, a velocity or a distance jog
        ctx.jog_keepalive.pop(req.axis, None)
        if mo.moving and mo.cam is None:
            ctx.event("jog", f"jog {req.axis} stops", axis=req.axis)
            mo.brake(ctx.t)
    else:
        assert req.to is not None
        renewed = req.axis in ctx.jog_keepalive
        ctx.jog_keepalive[req.axis] = ctx.t + TIMEOUT_JOG_KEEPALIVE_S
        speed = min(abs(req.velocity), a.config.max_speed_units_per_s)
        if not renewed or mo.target != req.to or abs(mo.v) != speed:
            if not renewed:
                ctx.event(
                    "jog",
                    f"jog {req.axis} at {req.velocity:+g} {unit}/s (at most to {req.to:.4f})",
                    axis=req.axis,
                    velocity=req.velocity,
                    to=req.to,
                )
            mo.move_to(ctx.t, req.to, vmax=speed)


def stop_jogs(ctx: RunContext) -> None:
    """Brake every jog that runs (the operator's stop while the machine is ready)."""
    for letter in UNCOUPLED_JOG_AXES:
        if letter in ctx.motion:
            jog_moves(ctx, JogRequest(letter, velocity=0.0))


def wait_jogs(ctx: RunContext, letters: tuple[str, ...]) -> Generator[None, None, None]:
    """Yield cycles until the jogs of ``letters`` have ended; a velocity jog whose
    keep-alive has run out brakes on its ramp."""
    while True:
        for axis, deadline in list(ctx.jog_keepalive.items()):
            if ctx.t >= deadline:
                del ctx.jog_keepalive[axis]
                ctx.event(
                    "jog", f"jog {axis}: not repeated within {TIMEOUT_JOG_KEEPALIVE_S:g} s, stops", axis=axis
                )
                ctx.motion[axis].brake(ctx.t)
        if all(ctx.motion[x].done(ctx.t) for x in letters if x in ctx.motion):
            for axis in letters:  # a velocity jog that reached its end
                ctx.jog_keepalive.pop(axis, None)
            return
        yield


def jog(ctx: RunContext, req: JogRequest) -> Generator[None, None, None]:
    """One jog during a feed hold: the axis moves by ``req.distance`` and stops.  An axis
    on an electronic cam (Y on the diagonal shift) gets its cam back, moved by the jog."""
    mo = ctx.motion[req.axis]
    cam = mo.cam
    ctx.jogging = True
    try:
        p0 = mo.p
        jog_moves(ctx, req)
        yield from wait_jogs(ctx, (req.axis,))
        if cam is not None:
            delta = mo.p - p0
            mo.follow(lambda: cam() + delta)
        else:
            mo.reset(mo.p)
    finally:
        ctx.jogging = False


def follow_hob_override(ctx: RunContext, v_programmed_deg_per_s: float) -> Callable[[], None]:
    """A per-cycle check that ramps the hob when the hob override changes."""
    state = {"ov": ctx.hob_override}

    def check() -> None:
        ov = ctx.hob_override
        if ov == state["ov"] or ctx.stopping:
            return
        state["ov"] = ov
        plan = ctx.plan
        v = min(abs(v_programmed_deg_per_s) * ov, plan.hob_vmax_deg_per_s)
        v = v if v_programmed_deg_per_s >= 0 else -v
        ctx.motion["B"].ramp_to(
            ctx.t, v, vmax=max(abs(v), plan.hob_vmax_deg_per_s), amax=plan.hob_amax_deg_per_s2
        )
        ctx.event("override", f"hob override {ov:.0%}: hob at {v / 6.0:.1f} rpm", hob=ov)

    return check


def hob_speed(ctx: RunContext, cut_index: int) -> float:
    """The hob speed of a cut with the hob override in force, deg/s (signed), within the
    hob's ramp limit."""
    v = ctx.plan.hob_velocity(cut_index)
    s = min(abs(v) * ctx.hob_override, ctx.plan.hob_vmax_deg_per_s)
    return s if v >= 0 else -s
