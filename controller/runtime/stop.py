"""The synchronized stop, and the normal end of a job.

The reaction to *any* alarm while the machine runs (a drive fault or EMCY, heartbeat or
data loss, a sync error beyond its window, a following error, a loop overrun or stall, an
operator stop or feed hold) is :func:`synchronized_stop`:

1. The hob decelerates on its ramp (the same jerk-limited ramp as in the job, limited so
   that the table can follow it) while the table keeps following the hob's **actual**
   position through the coupling (leader source ACTUAL, extrapolated one period).  If the
   hob drive itself has faulted it brakes on its own fault reaction and the table follows
   that.  The coupling stays locked: it is never released while the hob may be in the part.
2. Z (and Y, A) stop on their ramps; the electronic cams X(Z), Y(Z) are dropped.
3. X retracts to the clearance position (``X_touch + clearance``), at the same time.
4. Only when the hob is at standstill, the linear axes have stopped and X has reached
   clearance is the coupling unlocked and disengaged; the drives are then disabled.

When the alarm is the table's own (its drive faulted, its following error, its data
lost) the table cannot be trusted to follow, so the roles swap (``StopMode.TABLE_LEADS``):
the table is ramped down at a deceleration the hob can match and the hob follows the
table's actual position through the inverse of the coupling law.

Axes whose drive has faulted are not commanded (their own reaction applies), nor are
axes still homing (they get their drive's quick stop); when X
cannot move the stop still ends coupled-to-standstill, and ``x_retracted`` says that X
did not reach clearance.

The stop depends only on :class:`StopContext`, the few things of a run it reads and sets
(:class:`~hobsync.controller.runtime.context.RunContext` is one).
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Generator
from typing import Any, Protocol

from hobsync.controller.config.plan import JobPlan
from hobsync.drivers.base import Lifecycle, Mode

from .coupling import Coupling, CouplingState
from .machine import Axis
from .motion import AxisMotion

X_REACHED_TOL_MM = 0.01  #: X counts as at clearance within this
SETTLE_CYCLES = 5  #: cycles at standstill before the drives are disabled
DISABLE_CYCLES = 10  #: cycles given to the drives to leave OPERATION ENABLED
STANDSTILL_DEG_PER_S = 1.0  #: the hob (and the table) count as stopped below this speed
TIMEOUT_STOP_S = 15.0  #: a synchronized stop that takes longer ends the run anyway
TIMEOUT_HOB_STOP_S = 30.0  #: the hob's normal ramp-down at the end of a job
#: the jerk of Z and Y when they ramp down with drives that stop on their own (linear ramps)
LINEAR_RAMP_JERK_PER_ACCEL_PER_S = 1000.0


class StopMode(enum.Enum):
    HOB_LEADS = "hob_leads"  #: the table follows the hob's actual position (default)
    TABLE_LEADS = "table_leads"  #: the table ramps down, the hob follows its actual position


class StopContext(Protocol):
    """What the stop reads and sets of a run."""

    axes: dict[str, Axis]
    motion: dict[str, AxisMotion]
    coupling: Coupling
    plan: JobPlan
    t: float
    stop_mode: StopMode
    limits_armed: bool
    x_retracted: bool
    drives_stop: bool  #: every drive gets its own quick stop instead of setpoints

    def event(self, kind: str, message: str, **fields: Any) -> None: ...

    def set_phase(self, phase: str) -> None: ...

    def wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> Generator[None, None, None]: ...


def _healthy(r: StopContext, letter: str) -> bool:
    """The axis can be commanded: its drive is ACTIVE and not homing on its own (a homing
    axis gets its drive's quick stop instead)."""
    if letter not in r.axes:
        return False
    a = r.axes[letter]
    return a.drive.state is Lifecycle.ACTIVE and a.mode is not Mode.HOMING


def synchronized_stop(r: StopContext) -> Generator[None, None, None]:
    """The stop sequence (a generator: one ``yield`` per cycle)."""
    ax, mo, plan = r.axes, r.motion, r.plan
    coupled = r.coupling.state is not CouplingState.DISENGAGED
    r.coupling.locked = coupled
    # hob and table both stopping on their own drive ramps (set to one common stopping time):
    # no axis can follow the other through the law, so Z and Y keep their share by ramping
    # down in that same time, almost linearly like the drives
    on_their_own = coupled and not _healthy(r, "B") and not _healthy(r, "C")
    for letter in ("Z", "Y", "A"):
        if letter in mo:
            if not _healthy(r, letter):
                mo[letter].hold()
            elif on_their_own and letter in ("Z", "Y") and abs(mo[letter].v) > 0:
                amax = max(abs(mo[letter].v) / plan.stop_time_s, 1e-9)
                mo[letter].ramp_to(r.t, 0.0, amax=amax, jerk_per_accel_per_s=LINEAR_RAMP_JERK_PER_ACCEL_PER_S)
            else:
                mo[letter].ramp_to(r.t, 0.0)
    if on_their_own:
        r.event(
            "stop",
            f"hob and table stop on their own ramps ({plan.stop_time_s:.3f} s); Z and Y follow in time",
        )
    x_target = max(mo["X"].p, plan.x_clear)
    if _healthy(r, "X"):
        mo["X"].move_to(r.t, x_target)
    else:
        mo["X"].hold()
        why = (
            "its drive is not active"
            if ax["X"].drive.state is not Lifecycle.ACTIVE
            else "it is still homing (its drive's quick stop applies)"
        )
        r.event("stop", f"X cannot retract: {why}", axis="X")
    table_leads = coupled and r.stop_mode is StopMode.TABLE_LEADS
    if table_leads:
        c, cm = ax["C"], mo["C"]
        cm.p = c.to_units(c.cmd_counts)
        cm.v = c.cmd_vel_counts_per_s / c.per_unit
        cm.a = 0.0
        cm.ramp_to(r.t, 0.0, amax=min(cm.amax * 0.5, plan.hob_amax_deg_per_s2 * plan.k_b))
    elif _healthy(r, "B"):
        mo["B"].ramp_to(
            r.t, 0.0, vmax=max(plan.hob_vmax_deg_per_s, abs(mo["B"].v)), amax=plan.hob_amax_deg_per_s2
        )
    else:
        mo["B"].hold()
    if not coupled:
        mo["C"].ramp_to(r.t, 0.0) if _healthy(r, "C") else mo["C"].hold()
    t_end = r.t + TIMEOUT_STOP_S
    while True:
        b_stopped = abs(ax["B"].act_vel) < STANDSTILL_DEG_PER_S and (
            not _healthy(r, "B") or mo["B"].done(r.t)
        )
        if table_leads:
            b_stopped = b_stopped and mo["C"].done(r.t) and abs(ax["C"].act_vel) < STANDSTILL_DEG_PER_S
        lin_ok = all(mo[x].done(r.t) for x in ("Z", "Y", "A") if x in mo and _healthy(r, x))
        x_ok = not _healthy(r, "X") or (mo["X"].done(r.t) and ax["X"].act >= x_target - X_REACHED_TOL_MM)
        if b_stopped and lin_ok and x_ok:
            break
        if r.t >= t_end:
            r.event("stop", f"synchronized stop not finished after {TIMEOUT_STOP_S:g} s; ending the run")
            break
        yield
    r.x_retracted = x_at_clearance(r)
    if not r.limits_armed:
        msg = "axes stopped before referencing was done: X's machine position is not known"
    else:
        msg = "hob stopped, X at clearance" if r.x_retracted else "hob stopped, X NOT at clearance"
    r.event("stop", msg, x_mm=ax["X"].act, x_clear_mm=plan.x_clear)
    yield from release_and_disable(r)


def hob_and_table_stop(r: StopContext, reason: str, *, disable: bool = True) -> Generator[None, None, None]:
    """The normal end of a part: X is already at clearance; the hob ramps down coupled, then
    the table is released (and, with ``disable``, the drives disabled)."""
    r.set_phase("hob_stop")
    mo, plan = r.motion, r.plan
    mo["B"].ramp_to(
        r.t, 0.0, vmax=max(plan.hob_vmax_deg_per_s, abs(mo["B"].v)), amax=plan.hob_amax_deg_per_s2
    )
    yield from r.wait(
        lambda: mo["B"].done(r.t) and abs(r.axes["B"].act_vel) < STANDSTILL_DEG_PER_S,
        TIMEOUT_HOB_STOP_S,
        "hob stop",
    )
    r.x_retracted = x_at_clearance(r)
    r.event("end", reason)
    if disable:
        yield from release_and_disable(r)
    else:
        yield from release(r)


def x_at_clearance(r: StopContext) -> bool:
    """X is known (referenced) to be at or beyond its clearance position."""
    return r.limits_armed and r.axes["X"].act >= r.plan.x_clear - X_REACHED_TOL_MM


def release_and_disable(r: StopContext) -> Generator[None, None, None]:
    """Unlock and disengage the coupling (everything stands still now), hold, disable.
    The coupling is released only with X at clearance: when X could not retract (its
    drive is gone) the table stays coupled to the end of the run."""
    yield from release(r)
    for a in r.axes.values():
        if a.drive.state is Lifecycle.ACTIVE:
            a.drive.deactivate()
    for _ in range(DISABLE_CYCLES):
        yield
    r.set_phase("done")


def release(r: StopContext) -> Generator[None, None, None]:
    """Unlock and disengage the coupling (with X at clearance only) and hold every axis
    where it stands; the drives stay enabled."""
    r.set_phase("disengage")
    c, cm = r.axes["C"], r.motion["C"]
    if r.coupling.state is not CouplingState.DISENGAGED:
        if x_at_clearance(r):
            r.coupling.locked = False
            r.coupling.disengage()
            cm.reset(c.to_units(c.cmd_counts))
            r.event("disengaged", "table released")
        else:
            r.coupling.locked = True
            r.event("stop", "coupling kept: X is not at clearance, the hob may be in the part", axis="X")
    for letter, m in r.motion.items():
        if letter != "C":
            m.reset(m.p)
    for _ in range(SETTLE_CYCLES):
        yield


def drives_stop(r: StopContext) -> Generator[None, None, None]:
    """The last resort, when the synchronized stop itself failed: every drive stops on its
    own quick-stop ramp (set every cycle so that the coupled axes stop together, see
    :mod:`hobsync.controller.runtime.command`); the coupling is kept.  Ends when every axis
    stands still, or after :data:`TIMEOUT_STOP_S`."""
    r.drives_stop = True
    r.set_phase("stop")
    t_end = r.t + TIMEOUT_STOP_S
    while any(abs(a.act_vel) >= STANDSTILL_DEG_PER_S for a in r.axes.values()) and r.t < t_end:
        yield
    r.x_retracted = x_at_clearance(r)
    r.event("stop", "the drives stopped on their own quick-stop ramps; coupling kept")
    r.set_phase("done")
