"""The command step of a cycle: the leaders' commands, the coupling, the setpoints.

Every cycle, after the sequence has set the motions and they were stepped:

1. each leader axis (B, X, Y, Z, A) is commanded from its motion, in machine-frame counts;
2. an engage requested by the sequence starts here, from this cycle's leader commands,
   so the table command is continuous;
3. the table C: coupled, a pure function of the leaders' absolute counts (their commands,
   or in a stop and with actual-value coupling their actual positions) through the exact
   gearbox; in a stop where the table leads, C ramps down on its own and the hob B follows
   the table's actual position through the inverse of the coupling law; uncoupled, C
   follows its own motion;
4. each ACTIVE drive gets its setpoint (an axis homing on its own gets none, or its drive's
   quick stop during a stop).  A refused write is an alarm, never swallowed.

**The drives' own stop ramps** (:attr:`~hobsync.drivers.base.Setpoint.stop_decel_counts_per_s2`,
CiA 402 0x6085, for drives with ``Capabilities.stop_ramp``).  When a drive stops on its own
(its fault reaction, its quick stop when the master is lost) the master can no longer keep
the coupling.  So each coupled axis (B, C, Z, Y) gets the deceleration ``v_ref / T``: its
speed in the present cut (the cut's hob speed, the table speed of Theorem A' with the
differential and the diagonal shift, the cut's axial feed, the diagonal shift speed) over
one common time ``T = JobPlan.stop_time_s`` (the slowest of the coupled axes' stopping
times from the job's highest speeds).  All coupled axes move
in proportion to the hob speed (the table by the ratio, Z by the feed per revolution), so at
any moment of a ramp they all stop on these decelerations in the same time, and keep the
ratio.  The values change only from cut to cut, so the RPDO that carries 0x6085 (sent on
change) costs no bus load while a job runs.  The error of such a stop is the skew between
the drives' reaction starts times the table speed at the pitch circle, plus the drives'
different loop dynamics; docs/runtime.md gives the bound.  X and A get their own acceleration
limit (they are not coupled).
"""

from __future__ import annotations

from collections.abc import Callable

from hobsync.controller.errors import DriveError
from hobsync.drivers.base import Lifecycle, Mode, Setpoint

from .context import RunContext
from .coupling import CouplingState, Leaders, LeaderSource
from .machine import Axis
from .monitors import Alarm
from .stop import StopMode

AlarmSink = Callable[[Alarm], None]
COUPLED = ("B", "C", "Z", "Y")  #: the axes whose own stop ramps share one stopping time


def stop_decel_counts_per_s2(ctx: RunContext, a: Axis) -> int | None:
    """The drive's own stop ramp for this cycle (see the module docstring); None when the
    drive does not take one."""
    if not a.drive.capabilities.stop_ramp:
        return None
    own = a.config.max_accel_units_per_s2 * abs(a.per_unit)
    plan = ctx.plan
    i = min(max(ctx.cut_index, 0), len(plan.job.cuts) - 1)
    ref = {
        "B": abs(plan.hob_velocity(i)),
        "C": abs(plan.table_velocity(i)),  # the differential included: C stops in step with Z
        "Z": plan.feed_mm_per_s(i),
        "Y": abs(plan.job.diagonal_shift_per_feed) * plan.feed_mm_per_s(i),
    }.get(a.letter, 0.0)
    if ref <= 0:
        return max(round(own), 1)
    return max(round(ref / plan.stop_time_s * abs(a.per_unit)), 1)


def _leaders_from(cmd: dict[str, tuple[int, float]]) -> Leaders:
    yb = cmd.get("Y", (0, 0.0))
    return Leaders(cmd["B"][0], yb[0], cmd["Z"][0], cmd["B"][1], yb[1], cmd["Z"][1])


def _table_leads(ctx: RunContext, cmd: dict[str, tuple[int, float]], t: float, dt: float) -> None:
    """The stop where the table leads: C on its ramp, B from C's actual position."""
    ax, c, cm = ctx.axes, ctx.axes["C"], ctx.motion["C"]
    cm.step(t, dt)
    cmd["C"] = (c.to_counts(cm.p), cm.v * c.per_unit)
    b, zc, yc = ax["B"], ax["Z"], ax.get("Y")
    c_pred = c.act_counts + c.act_vel_counts_per_s * ctx.period_s
    bcounts, bvel = ctx.coupling.inverse_b(
        c_pred,
        yc.act_counts if yc else 0,
        zc.act_counts,
        c.act_vel_counts_per_s,
        yc.act_vel_counts_per_s if yc else 0.0,
        zc.act_vel_counts_per_s,
    )
    cmd["B"] = (round(bcounts), bvel)
    ctx.motion["B"].reset(b.to_units(bcounts))
    ctx.motion["B"].v = bvel / b.per_unit


def _coupled(ctx: RunContext, cmd: dict[str, tuple[int, float]], t: float) -> None:
    """C from the coupling law, on the leaders' commands or actual positions."""
    ax, c, cm = ctx.axes, ctx.axes["C"], ctx.motion["C"]
    if ctx.stopping or ctx.coupling.source is LeaderSource.ACTUAL:
        b, zc, yc = ax["B"], ax["Z"], ax.get("Y")
        leaders = ctx.coupling.leaders_from_actuals(
            b.act_counts,
            yc.act_counts if yc else 0,
            zc.act_counts,
            b.act_vel_counts_per_s,
            yc.act_vel_counts_per_s if yc else 0.0,
            zc.act_vel_counts_per_s,
        )
    else:
        leaders = _leaders_from(cmd)
    out = ctx.coupling.update(t, leaders)
    assert out is not None
    cmd["C"] = out
    cm.p = c.to_units(out[0])
    cm.v = out[1] / c.per_unit


def commands(ctx: RunContext, t: float, dt: float) -> dict[str, tuple[int, float]]:
    """This cycle's command of every axis: (machine-frame counts, counts/s)."""
    ax, c, cm = ctx.axes, ctx.axes["C"], ctx.motion["C"]
    cmd: dict[str, tuple[int, float]] = {}
    for letter, mo in ctx.motion.items():
        if letter != "C":
            a = ax[letter]
            cmd[letter] = (a.to_counts(mo.p), mo.v * a.per_unit)
    if ctx.engage_request is not None and not ctx.stopping:
        req, ctx.engage_request = ctx.engage_request, None
        ctx.engage_duration_s = ctx.coupling.engage(
            t,
            c.cmd_counts,
            c.cmd_vel_counts_per_s,
            cm.a * c.per_unit,
            _leaders_from(cmd),
            phase_counts=None if req is False else req,
        )
    coupled = ctx.coupling.state is not CouplingState.DISENGAGED
    if coupled and ctx.stopping and ctx.stop_mode is StopMode.TABLE_LEADS:
        _table_leads(ctx, cmd, t, dt)
    elif coupled:
        _coupled(ctx, cmd, t)
    else:
        cm.step(t, dt)
        cmd["C"] = (c.to_counts(cm.p), cm.v * c.per_unit)
    return cmd


def write_setpoints(
    ctx: RunContext, cmd: dict[str, tuple[int, float]], owner: object, on_alarm: AlarmSink
) -> None:
    """Send every ACTIVE drive its setpoint (see the module docstring); after the stop
    itself failed (``ctx.drives_stop``) every drive its own quick stop instead."""
    for letter, (counts, vel) in cmd.items():
        a = ctx.axes[letter]
        if ctx.drives_stop:
            if a.drive.state is Lifecycle.ACTIVE:
                _write(a, Setpoint(quick_stop=True), owner, on_alarm, "quick stop refused")
            continue
        if a.mode is Mode.HOMING:
            _command_homing(ctx, a, owner, on_alarm)
            continue
        if a.drive.state is not Lifecycle.ACTIVE:
            # a drive that is off gets nothing; its command follows its actual position, so
            # the first setpoint when it comes on starts there (no feed-forward jump)
            a.cmd_counts, a.cmd_vel_counts_per_s = a.act_counts, 0.0
            continue
        sp = a.setpoint(counts, vel, ctx.period_s, stop_decel_counts_per_s2(ctx, a))
        _write(a, sp, owner, on_alarm, "write refused")


def _command_homing(ctx: RunContext, a: Axis, owner: object, on_alarm: AlarmSink) -> None:
    """An axis homing on its own: no setpoint (its command follows its actual
    position, so the cyclic mode starts bumpless), or in a stop the drive's quick stop."""
    a.cmd_counts = a.act_counts
    a.cmd_vel_counts_per_s = a.act_vel_counts_per_s
    ctx.motion[a.letter].reset(a.act)
    if ctx.stopping and a.drive.state is Lifecycle.ACTIVE:
        _write(a, Setpoint(quick_stop=True), owner, on_alarm, "quick stop refused")


def _write(a: Axis, sp: Setpoint, owner: object, on_alarm: AlarmSink, what: str) -> None:
    try:
        a.drive.write(sp, owner=owner)
        if sp.stop_decel_counts_per_s2 is not None:  # the ramp the drive now stops on by itself
            a.stop_decel_counts_per_s2 = sp.stop_decel_counts_per_s2
    except DriveError as exc:
        if a.error is None:
            a.error = exc
        on_alarm(Alarm("drive_fault", f"{what}: {exc}", a.letter, exc.code))


def drives_quick_stop(ctx: RunContext, owner: object) -> None:
    """Every ACTIVE drive's own quick stop, when the command step itself failed (from now
    on every cycle: ``ctx.drives_stop``)."""
    ctx.drives_stop = True
    for a in ctx.axes.values():
        if a.drive.state is Lifecycle.ACTIVE:
            try:
                a.drive.write(Setpoint(quick_stop=True), owner=owner)
            except DriveError as exc:
                ctx.event("error", f"quick stop refused: {exc}", axis=a.letter)
