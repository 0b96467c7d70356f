"""Jerk-limited motion of one axis, planned with ``ruckig`` and sampled every cycle.

* :class:`JerkLimitedMove`: one trajectory from a state ``(p, v, a)`` to a position or a
  velocity, planned once.
* :class:`AxisMotion`: the commanded trajectory of one machine axis in machine units (deg,
  mm): positioning moves, velocity ramps, electronic cams (``follow``) and holds.  A move
  planned while the axis runs starts from the state of the present motion at that time,
  so re-planning never holds the axis for a cycle.

The jerk limit of every axis move is :data:`JERK_PER_ACCEL_PER_S` times its acceleration
limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from hobsync.controller.errors import ControllerError

if TYPE_CHECKING:
    from .machine import Axis

JERK_PER_ACCEL_PER_S = 10.0  #: jerk limit = this x the acceleration limit (1/s)


class JerkLimitedMove:
    """A 1-D jerk-limited trajectory from a state ``(p, v, a)``, planned once with ruckig.

    ``target_position=None`` gives a velocity move (ramp to ``target_velocity``; the end
    position is wherever that takes the axis).  Units are the caller's (counts, deg, mm)
    per s, s^2, s^3.  ``sample(t)`` is valid for any ``t >= 0``; past the end the state
    continues at the final velocity (0 for a positioning move).
    """

    def __init__(
        self,
        p0: float,
        v0: float,
        a0: float,
        *,
        target_position: float | None,
        target_velocity: float = 0.0,
        max_velocity: float,
        max_acceleration: float,
        max_jerk: float,
    ):
        for name, lim in (
            ("max_velocity", max_velocity),
            ("max_acceleration", max_acceleration),
            ("max_jerk", max_jerk),
        ):
            if not (math.isfinite(lim) and lim > 0):
                raise ControllerError(f"jerk-limited move: {name} must be positive, got {lim!r}")
        self._traj = Trajectory(1)
        # ruckig plans from a start beyond the limits (it brings the axis back inside them:
        # a lower feed override slows a running axis down).  Should it refuse such a start,
        # the limits are widened to the start state and the move planned again.
        result = self._plan(
            p0, v0, a0, target_position, target_velocity, max_velocity, max_acceleration, max_jerk
        )
        if result not in (Result.Working, Result.Finished):
            vmax = max(max_velocity, abs(v0) * 1.01, abs(target_velocity) * 1.01)
            amax = max(max_acceleration, abs(a0) * 1.01)
            result = self._plan(p0, v0, a0, target_position, target_velocity, vmax, amax, max_jerk)
        if result not in (Result.Working, Result.Finished):
            raise ControllerError(
                f"ruckig could not plan a move from p={p0!r} v={v0!r} a={a0!r} to "
                f"p={target_position!r} v={target_velocity!r}: {result}"
            )
        self.duration_s: float = float(self._traj.duration)
        pe, ve, _ = self._traj.at_time(self.duration_s)
        self.end_position: float = float(pe[0])
        self.end_velocity: float = float(ve[0])

    def _plan(
        self,
        p0: float,
        v0: float,
        a0: float,
        target_position: float | None,
        target_velocity: float,
        vmax: float,
        amax: float,
        jmax: float,
    ) -> Result:
        inp = InputParameter(1)
        inp.current_position = [p0]
        inp.current_velocity = [v0]
        inp.current_acceleration = [a0]
        inp.target_velocity = [target_velocity]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [vmax]
        inp.max_acceleration = [amax]
        inp.max_jerk = [jmax]
        if target_position is None:
            inp.control_interface = ControlInterface.Velocity
            inp.target_position = [p0]
        else:
            inp.target_position = [target_position]
        try:
            return Ruckig(1).calculate(inp, self._traj)
        except RuntimeError:  # ruckig raises on some inputs beyond its limits
            return Result.Error

    def sample(self, t_s: float) -> tuple[float, float, float]:
        """(position, velocity, acceleration) at ``t_s`` after the start."""
        if t_s >= self.duration_s:
            return self.end_position + self.end_velocity * (t_s - self.duration_s), self.end_velocity, 0.0
        p, v, a = self._traj.at_time(t_s)
        return p[0], v[0], a[0]

    def done(self, t_s: float) -> bool:
        return t_s >= self.duration_s


class AxisMotion:
    """The commanded trajectory of one axis in machine units (deg, mm), sampled per cycle."""

    def __init__(self, axis: Axis, vmax: float, amax: float):
        self.axis = axis
        self.vmax = vmax
        self.amax = amax
        self.p = 0.0
        self.v = 0.0
        self.a = 0.0
        self._move: JerkLimitedMove | None = None
        self._t0 = 0.0
        self._func: Callable[[], float] | None = None
        self._prev_p = 0.0
        self._dt = 0.0  #: the period of the last step
        self._target: float | None = None

    def reset(self, p: float) -> None:
        self.p = self._prev_p = p
        self.v = self.a = 0.0
        self._move = None
        self._func = None
        self._target = None

    def move_to(
        self, t: float, target: float, *, vmax: float | None = None, amax: float | None = None
    ) -> float:
        """Plan a positioning move; returns its duration."""
        return self._plan(t, target, 0.0, vmax, amax)

    def ramp_to(
        self,
        t: float,
        velocity: float,
        *,
        amax: float | None = None,
        vmax: float | None = None,
        jerk_per_accel_per_s: float = JERK_PER_ACCEL_PER_S,
    ) -> float:
        """Plan a velocity ramp; returns its duration.  ``jerk_per_accel_per_s``: the jerk
        limit as a multiple of the acceleration limit (large: an almost linear ramp)."""
        return self._plan(t, None, velocity, vmax, amax, jerk_per_accel_per_s)

    def _plan(
        self,
        t: float,
        target: float | None,
        velocity: float,
        vmax: float | None,
        amax: float | None,
        jerk_per_accel_per_s: float = JERK_PER_ACCEL_PER_S,
    ) -> float:
        vm = vmax if vmax is not None else self.vmax
        am = amax if amax is not None else self.amax
        # start from the state at ``t`` (the present motion continued), not from the state
        # sampled last cycle: a move planned while the axis runs must not hold it one cycle
        if self._move is not None:
            p0, v0, a0 = self._move.sample(t - self._t0)
        else:
            p0, v0, a0 = self.p + self.v * self._dt, self.v, self.a
        self._func = None
        self._target = target
        self._move = JerkLimitedMove(
            p0,
            v0,
            a0,
            target_position=target,
            target_velocity=velocity,
            max_velocity=vm,
            max_acceleration=am,
            max_jerk=am * jerk_per_accel_per_s,
        )
        self._t0 = t
        return self._move.duration_s

    def brake(self, t: float) -> None:
        """Ramp to standstill from the present motion, but never past the planned move's
        target (a move that would stop there sooner keeps its plan)."""
        target, keep = self._target, (self._move, self._t0)
        if self._move is None:
            return
        v_now = self._move.sample(t - self._t0)[1]
        self.ramp_to(t, 0.0)
        if target is not None and self._move is not None:
            end = self._move.sample(self._move.duration_s)[0]
            if (end - target) * v_now > 0:  # the ramp would overrun the target
                self._move, self._t0 = keep
                self._target = target

    def follow(self, func: Callable[[], float]) -> None:
        """Electronic cam: the position is ``func()`` every cycle (velocity by difference)."""
        self._move = None
        self._target = None
        self._func = func

    def hold(self) -> None:
        self._move = None
        self._func = None
        self._target = None
        self.v = self.a = 0.0

    def step(self, t: float, dt: float) -> None:
        self._dt = dt
        if self._move is not None:
            self.p, self.v, self.a = self._move.sample(t - self._t0)
        elif self._func is not None:
            p = self._func()
            v = (p - self.p) / dt
            self.a = (v - self.v) / dt
            self.p, self.v = p, v

    def done(self, t: float) -> bool:
        return self._move is None or self._move.done(t - self._t0)

    @property
    def cam(self) -> Callable[[], float] | None:
        """The electronic cam the axis follows (``follow``), if any."""
        return self._func

    @property
    def target(self) -> float | None:
        """The end position of the planned move (None: a velocity ramp, a cam or none)."""
        return self._target

    @property
    def moving(self) -> bool:
        return self._move is not None or self._func is not None
