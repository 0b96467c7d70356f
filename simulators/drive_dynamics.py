"""The integrator of the servo-drive model: the control loops and the mechanics.

:class:`DriveDynamics` is the half of :class:`~hobsync.simulators.drive_model.DriveModel`
that moves its state one sub-step at a time; the equations are in the module docstring of
:mod:`hobsync.simulators.drive_model`.  Time is kept in integer nanoseconds.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .drive_params import DriveModelParams

NS_PER_S = 1_000_000_000
FAULT_FOLLOWING_ERROR = 0x8611  #: CiA 402 / CiA 301 error code: following error


def ns(seconds: float) -> int:
    """``seconds`` in whole nanoseconds."""
    return round(seconds * NS_PER_S)


class DriveDynamics:
    """The integrator half of :class:`~hobsync.simulators.drive_model.DriveModel`.

    Kept apart so that the numerics read on their own; both halves work on the one state
    declared here (set by ``DriveModel.reset``).  The two hand-inlined loops
    (``_coast_substeps``, ``_csp_substeps``) must stay bit-identical to ``_substep``."""

    params: DriveModelParams
    _k_counts_per_rad: float  #: counts per motor radian
    _substep_ns: int
    _interp_ns: int  #: CSP interpolation period (0x60C2)
    _time_ns: int
    _pos: float  #: true position [counts, float, unwrapped]
    _omega: float  #: true velocity [rad/s]
    _torque: float  #: actual torque [N m]
    _frame_shift: int  #: current encoder frame minus power-on frame [counts]
    _mode: str
    _powered: bool
    _fault: int
    _fault_ramping: bool
    _blocked: bool
    _load_nm: float
    _vlim_active: bool
    _tlim_active: bool
    _fe_over_ns: int
    _integral: float  #: ∫ velocity error dt [rad]
    _v_ramp: float  #: ramped velocity command [rad/s]
    _v_target: float  #: velocity target of csv/pv [rad/s]
    _tgt_prev: float  #: previous CSP target [counts, unwrapped]
    _tgt: float  #: latest CSP target [counts, unwrapped]
    _since_latch_ns: int
    _vff: float  #: velocity feed-forward [counts/s]
    _hold: float | None  #: hold position [counts] once a stop has ended
    _homing_active: bool
    _homing_attained: bool
    _homing_edge_seen: bool

    if TYPE_CHECKING:  # provided by DriveModel

        @property
        def at_standstill(self) -> bool: ...
        def _update_power(self) -> None: ...
        def _set_fault(self, code: int) -> None: ...
        def _shift_frame(self, delta: int) -> None: ...

    def step(self, dt_s: float) -> None:
        """Advance the model by ``dt_s`` seconds, rounded to whole nanoseconds (a step that
        rounds to 0 ns does nothing; a negative or non-finite one is refused)."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"step needs a finite dt_s >= 0, is {dt_s!r}")
        dt_ns = ns(dt_s)
        sub_ns = self._substep_ns
        full, rest = divmod(dt_ns, sub_ns)
        done = 0
        if full and not self._homing_active and not self._blocked:
            if not self._powered:
                done = self._coast_substeps(full, sub_ns)
            elif self._mode == "csp" and not self._fault and not self._fault_ramping and self._hold is None:
                done = self._csp_substeps(full, sub_ns)
        for _ in range(full - done):
            self._substep(sub_ns)
        if rest:
            self._substep(rest)

    # The two loops below are :meth:`_substep` for its two common cases, written out with
    # locals: the same floating-point operations in the same order, so the results are
    # bit-identical to ``_substep`` (tests/simulators/test_speed_drive_model.py checks this).
    def _mechanics_terms(self, h_ns: int) -> tuple[float, float, float, float, float]:
        """(h [s], J [kg m²], load [N m], 1 + h b / J, h c / J) of one sub-step, computed
        exactly as :meth:`_solve_omega` computes them."""
        p = self.params
        h = h_ns / NS_PER_S
        j = p.inertia_kg_m2
        return h, j, self._load_nm, 1.0 + h * p.viscous_nm_per_rad_s / j, h * p.coulomb_nm / j

    def _coast_substeps(self, n: int, h_ns: int) -> int:
        """``n`` sub-steps with the power stage off (not blocked, not homing)."""
        h, j, load, den, dc = self._mechanics_terms(h_ns)
        k = self._k_counts_per_rad
        omega = prev = self._omega
        pos = self._pos
        for _ in range(n):
            prev = omega
            w = (omega + h * (0.0 - load) / j) / den
            omega = w - dc if w > dc else (w + dc if w < -dc else 0.0)
            pos += omega * h * k
        self._omega = omega
        self._pos = pos
        self._torque = 0.0
        self._integral = 0.0
        self._v_ramp = prev  # as _substep: the velocity at the start of the last sub-step
        self._vlim_active = False
        self._tlim_active = False
        self._time_ns += n * h_ns
        self._since_latch_ns += n * h_ns
        return n

    def _csp_substeps(self, n: int, h_ns: int) -> int:
        """Up to ``n`` sub-steps of powered CSP (no hold, no fault, not blocked, not homing);
        returns how many were done (fewer when a following-error fault ends the loop)."""
        p = self.params
        h, j, load, den, dc = self._mechanics_terms(h_ns)
        k = self._k_counts_per_rad
        kp = p.position_kp_per_s
        vff = self._vff
        vlim = p.velocity_limit_rad_s
        kv = p.velocity_kp_nm_per_rad_s
        ti = p.velocity_ti_s
        tl = p.torque_limit_nm
        alpha = 1.0 - math.exp(-h / p.current_lag_s)
        window = p.following_error_window_counts
        fe_timeout_ns = ns(p.following_error_timeout_s)
        interp = self._interp_ns
        tgt = self._tgt
        tgt_prev = self._tgt_prev
        span = tgt - tgt_prev
        since = self._since_latch_ns
        omega = self._omega
        pos = self._pos
        torque = self._torque
        integral = self._integral
        fe_over = self._fe_over_ns
        vlim_active = tlim_active = False
        done = 0
        faulted = False
        while done < n:
            done += 1
            vlim_active = tlim_active = False
            demand = tgt if interp == 0 or since >= interp else tgt_prev + span * (since / interp)
            v_cmd = (kp * (demand - pos) + vff) / k
            clamped = -vlim if v_cmd < -vlim else (vlim if v_cmd > vlim else v_cmd)
            if clamped != v_cmd:
                vlim_active = True
            err = clamped - omega
            t_dem = kv * (err + integral / ti)
            if t_dem > tl or t_dem < -tl:
                tlim_active = True
                t_dem = tl if t_dem > 0 else -tl
                if (err > 0) != (t_dem > 0):
                    integral += err * h
            else:
                integral += err * h
            torque += (t_dem - torque) * alpha
            w = (omega + h * (torque - load) / j) / den
            w = w - dc if w > dc else (w + dc if w < -dc else 0.0)
            if abs(w) > vlim:  # speed limiter, as in _mechanics
                target = vlim if w > 0 else -vlim
                omega_a = target + (dc if target > 0 else -dc)
                needed = (omega_a * den - omega) * j / h
                needed += load
                needed = max(-tl, min(tl, needed))
                torque = needed
                w = (omega + h * (needed - load) / j) / den
                w = w - dc if w > dc else (w + dc if w < -dc else 0.0)
                vlim_active = True
            omega = w
            pos += omega * h * k
            since += h_ns
            demand = tgt if interp == 0 or since >= interp else tgt_prev + span * (since / interp)
            if abs(demand - pos) > window:
                fe_over += h_ns
                if fe_over > fe_timeout_ns:
                    faulted = True
                    break
            else:
                fe_over = 0
        self._omega = omega
        self._pos = pos
        self._torque = torque
        self._integral = integral
        self._fe_over_ns = fe_over
        self._vlim_active = vlim_active
        self._tlim_active = tlim_active
        self._time_ns += done * h_ns
        self._since_latch_ns = since
        if faulted:
            self._set_fault(FAULT_FOLLOWING_ERROR)
            if self._fault and not self._fault_ramping:
                self._update_power()
        return done

    def _demand(self) -> float:
        """Interpolated CSP position demand [counts]."""
        if self._interp_ns == 0 or self._since_latch_ns >= self._interp_ns:
            return self._tgt
        frac = self._since_latch_ns / self._interp_ns
        return self._tgt_prev + (self._tgt - self._tgt_prev) * frac

    def _demand_or_none(self) -> float | None:
        if not self._powered:
            return None
        if self._hold is not None:
            return self._hold
        if self._mode == "csp" and not self._fault:
            return self._demand()
        return None

    def _clamp_v(self, v: float) -> float:
        lim = self.params.velocity_limit_rad_s
        return max(-lim, min(lim, v))

    def _ramp_to(self, target: float, rate: float, h: float) -> float:
        """Move the ramped velocity command towards ``target`` by at most ``rate*h``."""
        v = self._v_ramp
        dv = rate * h
        if target > v + dv:
            v += dv
        elif target < v - dv:
            v -= dv
        else:
            v = target
        self._v_ramp = v
        return v

    def _substep(self, h_ns: int) -> None:
        p = self.params
        h = h_ns / NS_PER_S
        self._vlim_active = False
        self._tlim_active = False

        if not self._powered:
            self._torque = 0.0
            self._integral = 0.0
            self._v_ramp = self._omega
            self._mechanics(h, 0.0, powered=False)
            self._advance_clock(h_ns)
            return

        # velocity command [rad/s] from the mode
        k = self._k_counts_per_rad
        hold = self._hold
        if self._fault_ramping:
            v_cmd = self._ramp_to(0.0, p.quick_stop_decel_rad_s2, h)
            if v_cmd == 0.0 and self.at_standstill:
                self._fault_ramping = False  # reaction done: disable after this sub-step
        elif hold is not None:
            v_cmd = p.position_kp_per_s * (hold - self._pos) / k
        elif self._mode == "csp":
            v_cmd = (p.position_kp_per_s * (self._demand() - self._pos) + self._vff) / k
        elif self._mode == "csv":
            v_cmd = self._v_target
        elif self._mode == "pv":
            v_cmd = self._ramp_to(self._clamp_v(self._v_target), p.profile_accel_rad_s2, h)
        elif self._mode == "homing":
            v_cmd = self._homing_command(h)
        else:  # quick_stop
            v_cmd = self._ramp_to(0.0, p.quick_stop_decel_rad_s2, h)
            if v_cmd == 0.0:
                self._hold = self._pos
        clamped = self._clamp_v(v_cmd)
        if clamped != v_cmd:
            self._vlim_active = True

        # velocity PI -> torque demand -> current-loop lag
        err = clamped - self._omega
        t_dem = p.velocity_kp_nm_per_rad_s * (err + self._integral / p.velocity_ti_s)
        lim = p.torque_limit_nm
        if t_dem > lim or t_dem < -lim:
            self._tlim_active = True
            t_dem = lim if t_dem > 0 else -lim
            if (err > 0) != (t_dem > 0):  # integrate only when it unwinds the saturation
                self._integral += err * h
        else:
            self._integral += err * h
        alpha = 1.0 - math.exp(-h / p.current_lag_s)
        self._torque += (t_dem - self._torque) * alpha
        self._mechanics(h, self._torque, powered=True)
        self._advance_clock(h_ns)
        self._supervise(h_ns)
        if self._fault and not self._fault_ramping:
            self._update_power()  # the ramp reaction has ended: disable

    def _advance_clock(self, h_ns: int) -> None:
        """Time moves on at the end of a sub-step: the loops used the demand at its start."""
        self._time_ns += h_ns
        self._since_latch_ns += h_ns

    def _homing_command(self, h: float) -> float:
        p = self.params
        if not self._homing_active:
            if self._hold is None:
                self._hold = self._pos
            return p.position_kp_per_s * (self._hold - self._pos) / self._k_counts_per_rad
        if self._homing_edge_seen:
            v = self._ramp_to(0.0, p.profile_accel_rad_s2, h)
            if v == 0.0 and self.at_standstill:
                self._homing_active = False
                self._homing_attained = True
                self._hold = self._pos
            return v
        return self._ramp_to(self._v_target, p.profile_accel_rad_s2, h)

    def _mechanics(self, h: float, torque: float, *, powered: bool) -> None:
        """Integrate the load over ``h`` seconds with motor torque ``torque`` [N m]."""
        p = self.params
        before = self._pos
        if self._blocked:
            self._omega = 0.0
        else:
            j = p.inertia_kg_m2
            omega = self._solve_omega(torque, h)
            lim = p.velocity_limit_rad_s
            if powered and abs(omega) > lim:
                # speed limiter: the torque that ends the sub-step exactly at the limit
                target = lim if omega > 0 else -lim
                dc = h * p.coulomb_nm / j
                omega_a = target + (dc if target > 0 else -dc)
                needed = (omega_a * (1.0 + h * p.viscous_nm_per_rad_s / j) - self._omega) * j / h
                needed += self._load_nm
                needed = max(-p.torque_limit_nm, min(p.torque_limit_nm, needed))
                self._torque = needed
                omega = self._solve_omega(needed, h)
                self._vlim_active = True
            self._omega = omega
            self._pos += omega * h * self._k_counts_per_rad
        if self._homing_active and not self._homing_edge_seen:
            self._check_home_switch(before)

    def _solve_omega(self, torque: float, h: float) -> float:
        """Velocity after ``h`` s: explicit in torque and load, implicit in viscous
        friction, Coulomb friction as an impulse that can stop but never reverse."""
        p = self.params
        j = p.inertia_kg_m2
        omega = (self._omega + h * (torque - self._load_nm) / j) / (1.0 + h * p.viscous_nm_per_rad_s / j)
        dc = h * p.coulomb_nm / j
        if omega > dc:
            return omega - dc
        if omega < -dc:
            return omega + dc
        return 0.0

    def _check_home_switch(self, before: float) -> None:
        switch = self.params.home_switch_counts + self._frame_shift
        period = self.params.home_index_period_counts
        if period:  # a mark every revolution of the axis: the one just crossed, if any
            k_before = math.floor((before - switch) / period)
            k_now = math.floor((self._pos - switch) / period)
            if k_before == k_now:
                return
            switch += max(k_before, k_now) * period
        elif (before < switch) == (self._pos < switch):
            return
        self._homing_edge_seen = True
        self._shift_frame(self.params.home_offset_counts - switch)

    def _supervise(self, h_ns: int) -> None:
        if self._mode != "csp" or self._fault or self._hold is not None:
            self._fe_over_ns = 0
            return
        p = self.params
        if abs(self._demand() - self._pos) > p.following_error_window_counts:
            self._fe_over_ns += h_ns
            if self._fe_over_ns > ns(p.following_error_timeout_s):
                self._set_fault(FAULT_FOLLOWING_ERROR)
        else:
            self._fe_over_ns = 0
