"""Deterministic servo-drive physics model shared by the CiA 402 and Modbus simulators.

The model is pure Python and has no clock, no threads and no sleeps: it advances only
when :meth:`DriveModel.step` is called (a simulator calls it once per SYNC / cycle, with
the cycle period).  Two models given the same calls give bit-identical results.

Physics (all on the motor side of any reduction)::

    J * dω/dt = T - T_load - b*ω - c*sign(ω)        (stiction: stays at rest while |T - T_load| <= c)

    T       actual torque [N m], first-order lag (``current_lag_s``) behind the torque demand,
            which is clamped to +-``torque_limit_nm``                 (current / torque loop)
    T_dem = Kv * (e + ∫e dt / Ti),  e = ω_cmd - ω                      (velocity PI loop,
            conditional integration as anti-windup)
    ω_cmd = kp * (p_dem - p) + v_ff                                    (position P loop, CSP)

The loops are integrated with a fixed sub-step (``substep_s``); a step that is not a whole
number of sub-steps ends with one shorter sub-step, so ``step(dt)`` advances exactly
``dt`` (time is kept in integer nanoseconds).  While the power stage is on, the drive's
speed limiter reduces the torque so that ``|ω|`` does not rise above
``velocity_limit_rad_s`` (it cannot when the external load torque is stronger than the
torque limit).

Sign conventions: positive torque accelerates towards positive counts; positive velocity
means counts increase; the external load torque (:meth:`DriveModel.set_load_torque_nm`)
opposes positive motion when positive.

Encoder: ``counts_per_rev`` integer counts per motor revolution.  The model keeps the true
position as a float in counts (``position_exact_counts``); the reported unwrapped position
is its floor and the reported position (like 0x6064) is that wrapped to signed INT32.

Modes (``set_mode``), CiA 402 names in brackets:

* ``"off"``: power stage disabled, the motor coasts with friction.
* ``"csp"`` (8): :meth:`DriveModel.set_csp_target` latches a target (INT32 counts, unwrapped
  by the shortest difference from the previous target) and an optional velocity
  feed-forward; the position demand is interpolated linearly from the previous target to
  the new one over the interpolation period (0x60C2), then held.
  :meth:`DriveModel.extrapolate_csp_target` stands in for a target that did not come.
* ``"csv"`` (9): the velocity target is the velocity-loop command (clamped to the limit).
* ``"pv"`` (3): the velocity command ramps to the target at ``profile_accel_rad_s2``.
* ``"homing"`` (6): after :meth:`DriveModel.start_homing`, moves at ``homing_speed_rad_s``
  towards the home switch (a rotary axis with ``home_index_period_counts``: forward to the
  next of its once-per-revolution marks); on the switch edge the position is set so that
  the switch is at ``home_offset_counts``; then it stops (profile acceleration) and reports
  ``homing_attained``.
* ``"quick_stop"``: decelerates at ``quick_stop_decel_rad_s2`` to zero, then holds the
  position.  :meth:`DriveModel.quick_stop` enters it.

The power stage is on only when ``set_enabled(True)`` was called, the mode is not
``"off"`` and there is no fault (or a ``"ramp"`` fault reaction is still braking).

Supervision: in CSP, ``|position demand - actual| > following_error_window_counts`` for
longer than ``following_error_timeout_s`` raises fault 0x8611 (CiA 402 following error).
``inject_fault(code)`` sets any 16-bit fault code.  The fault reaction is ``"ramp"``
(decelerate at the quick-stop deceleration, then disable) or ``"coast"`` (disable at
once).  ``clear_fault()`` clears the code and leaves the power stage off (the enable
request is dropped, as a CiA 402 fault reset ends in SWITCH ON DISABLED).

The model is not thread-safe: a simulator serialises its calls (one lock, or one thread).

Beyond stepping and targets, for simulators and tests:
``set_load_blocked`` / ``set_load_torque_nm`` (mechanical block / external load),
``position_exact_counts`` and ``angle_rad`` (true position), ``position_demand_counts``
(0x60FC, INT32) and ``position_demand_unwrapped_counts`` (float), ``velocity_exact_rad_s``,
``velocity_limit_active`` / ``torque_limit_active``, ``fault_reaction_active``,
``power_stage_on``, ``time_ns``, ``mode``, ``update_params(**changes)`` (run-time
parameter writes such as 0x6065 or 0x605E, state kept).  ``enabled`` is the enable *request*; the
state of the power stage is ``power_stage_on``.
"""

from __future__ import annotations

import argparse
import math

from hobsync.drivers.base import SimAxis

from .drive_dynamics import FAULT_FOLLOWING_ERROR, DriveDynamics, ns
from .drive_params import DriveModelParams

INT32_MIN = -(1 << 31)
INT32_SPAN = 1 << 32

MODES = ("off", "csp", "csv", "pv", "homing", "quick_stop")

__all__ = [
    "FAULT_FOLLOWING_ERROR",
    "MODES",
    "PRESETS",
    "SIM_MODELS",
    "DriveModel",
    "DriveModelParams",
    "add_preset_option",
    "params_for",
    "preset_params",
    "shortest_int32_diff",
    "wrap_int32",
]

_TWO_PI = 2.0 * math.pi


def wrap_int32(value: int) -> int:
    """``value`` wrapped to signed INT32 (two's complement), as a drive's 0x6064 wraps."""
    return (value - INT32_MIN) % INT32_SPAN + INT32_MIN


def shortest_int32_diff(new: int, old: int) -> int:
    """The difference ``new - old`` of two INT32-wrapped values, taken the short way round."""
    return wrap_int32(new - old)


class DriveModel(DriveDynamics):
    """One servo axis.  See the module docstring for the physics, modes and units.

    This class is the control interface (modes, targets, faults, readings); the loops and
    the mechanics that move its state are
    :class:`~hobsync.simulators.drive_dynamics.DriveDynamics`, the parameters
    :class:`~hobsync.simulators.drive_params.DriveModelParams`."""

    def __init__(self, params: DriveModelParams | None = None):
        self.params = params if params is not None else DriveModelParams()
        p = self.params
        self._k_counts_per_rad = p.counts_per_rev / _TWO_PI
        self._substep_ns = ns(p.substep_s)
        self._interp_ns = 0
        self.reset()

    def update_params(self, **changes: object) -> None:
        """Change parameters at run time, keeping the state: what a master does by writing
        0x6065 / 0x6066 / 0x6083 / 0x6085 / 0x605E... during configuration.  Validated as
        the constructor validates; ``counts_per_rev`` cannot change (positions are in counts)."""
        if "counts_per_rev" in changes and changes["counts_per_rev"] != self.params.counts_per_rev:
            raise ValueError("counts_per_rev: cannot change at run time (positions are kept in counts)")
        self.params = self.params.replace(**changes)
        self._substep_ns = ns(self.params.substep_s)

    # -- state ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the power-on state: position 0, at rest, mode "off", not enabled, no fault.
        The interpolation period is kept."""
        self._time_ns = 0
        self._pos = 0.0  # true position [counts, float, unwrapped]
        self._omega = 0.0  # true velocity [rad/s]
        self._torque = 0.0  # actual torque [N m]
        self._frame_shift = 0  # current encoder frame minus power-on frame [counts]
        self._mode = "off"
        self._enable_request = False
        self._powered = False
        self._fault = 0
        self._fault_ramping = False
        self._blocked = False
        self._load_nm = 0.0
        self._vlim_active = False
        self._tlim_active = False
        self._fe_over_ns = 0
        self._init_control()

    def _init_control(self, *, keep_velocity_target: bool = False) -> None:
        """Bumpless start of the loops from the present actual position and velocity.
        CSP targets restart at the actual position (as a drive sets its demand to the
        actual position on enable)."""
        self._integral = 0.0  # ∫ velocity error dt [rad]
        self._v_ramp = self._omega  # ramped velocity command [rad/s]
        if not keep_velocity_target:
            self._v_target = 0.0  # velocity target of csv/pv [rad/s]
        here = math.floor(self._pos)
        self._tgt_prev = float(here)  # previous CSP target [counts, unwrapped]
        self._tgt = float(here)  # latest CSP target [counts, unwrapped]
        self._tgt_wrapped = wrap_int32(here)  # latest target as the master sent it
        self._since_latch_ns = 0
        self._vff = 0.0  # velocity feed-forward [counts/s]
        self._hold: float | None = None  # hold position [counts] once a stop has ended
        self._homing_active = False
        self._homing_attained = False
        self._homing_edge_seen = False
        self._fe_over_ns = 0

    def set_mode(self, mode: str) -> None:
        """Select the operating mode (one of :data:`MODES`).  Re-initialises the loops
        from the actual position and velocity when the mode changes."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, is {mode!r}")
        if mode != self._mode:
            self._mode = mode
            self._init_control()
            self._update_power()

    @property
    def mode(self) -> str:
        return self._mode

    def set_enabled(self, enabled: bool) -> None:
        """Request (True) or drop (False) the power stage.  Ignored as a request while a
        fault is active: clear the fault first."""
        self._enable_request = bool(enabled) and self._fault == 0
        self._update_power()

    def _update_power(self) -> None:
        """Switch the power stage as the enable request, mode and fault say.  Switching on
        starts the loops bumplessly; targets set afterwards are kept."""
        powered = self._fault_ramping if self._fault else self._enable_request and self._mode != "off"
        if powered and not self._powered:
            homing = self._homing_active
            self._init_control(keep_velocity_target=True)
            self._powered = True
            if homing:  # a search requested (or interrupted) while off starts now
                self.start_homing()
        self._powered = powered

    @property
    def enabled(self) -> bool:
        """The enable request (see ``power_stage_on`` for the power stage itself)."""
        return self._enable_request

    @property
    def power_stage_on(self) -> bool:
        """True while the motor is under torque control (including a fault ramp)."""
        return self._powered

    def set_interpolation_period_s(self, period_s: float) -> None:
        """CSP interpolation period (0x60C2): the time over which a newly latched target
        is approached linearly.  0 applies each target at once."""
        if not (math.isfinite(period_s) and period_s >= 0):
            raise ValueError(f"interpolation period must be a finite number >= 0 s, is {period_s!r}")
        self._interp_ns = ns(period_s)

    def set_csp_target(self, position_counts: int, velocity_ff_counts_per_s: int = 0) -> None:
        """Latch a CSP target (call it at a SYNC, before ``step``).  ``position_counts`` is
        INT32-wrapped; it is unwrapped by the shortest difference from the previous target.
        The feed-forward (counts/s) is added to the position-loop output until replaced."""
        diff = shortest_int32_diff(int(position_counts), self._tgt_wrapped)
        self._tgt_prev = self._demand()
        self._tgt = self._tgt + diff
        self._tgt_wrapped = wrap_int32(int(position_counts))
        self._since_latch_ns = 0
        self._vff = float(velocity_ff_counts_per_s)
        self._hold = None

    def extrapolate_csp_target(self, dt_s: float) -> None:
        """No new CSP target for ``dt_s`` (no SYNC came): the target moves on by the velocity
        feed-forward over that time, as if the master had sent it (a drive that keeps its
        own time goes on at its last velocity until its watchdogs stop it)."""
        delta = round(self._vff * dt_s)
        self.set_csp_target(wrap_int32(self._tgt_wrapped + delta), round(self._vff))

    def set_csv_target(self, velocity_counts_per_s: int) -> None:
        """CSV velocity target [counts/s]; applied at once (clamped to the velocity limit)."""
        self._v_target = velocity_counts_per_s / self._k_counts_per_rad

    def set_pv_target(self, velocity_counts_per_s: int) -> None:
        """Profile-velocity target [counts/s]; reached with the profile acceleration."""
        self._v_target = velocity_counts_per_s / self._k_counts_per_rad

    def start_homing(self) -> None:
        """Start the homing search (mode must be "homing").  Requested while the power
        stage is off, the search starts when it comes on."""
        if self._mode != "homing":
            raise ValueError(f"start_homing needs mode 'homing', mode is {self._mode!r}")
        self._homing_active = True
        self._homing_attained = False
        self._homing_edge_seen = False
        self._hold = None
        switch = self.params.home_switch_counts + self._frame_shift
        # towards the one switch; forward to the next mark of a rotary axis
        sign = 1.0 if self.params.home_index_period_counts or self._pos < switch else -1.0
        self._v_target = sign * self.params.homing_speed_rad_s

    @property
    def homing_attained(self) -> bool:
        return self._homing_attained

    def quick_stop(self) -> None:
        """Enter mode "quick_stop": brake at the quick-stop deceleration, then hold."""
        self.set_mode("quick_stop")

    def inject_fault(self, code: int) -> None:
        """Set fault ``code`` (1..0xFFFF) and start the configured fault reaction."""
        if not (isinstance(code, int) and 0 < code <= 0xFFFF):
            raise ValueError(f"fault code must be an integer in 1..0xFFFF, is {code!r}")
        self._set_fault(code)

    def _set_fault(self, code: int) -> None:
        first = self._fault == 0
        self._fault = code
        self._enable_request = False
        if first:
            self._fault_ramping = self._powered and self.params.fault_reaction == "ramp"
            self._v_ramp = self._omega
            self._integral = 0.0
        self._update_power()

    def clear_fault(self) -> None:
        """Clear the fault; the power stage stays off until ``set_enabled(True)``."""
        self._fault = 0
        self._fault_ramping = False
        self._enable_request = False
        self._init_control()
        self._update_power()

    @property
    def fault_code(self) -> int:
        """Active fault code (0x603F), 0 when healthy."""
        return self._fault

    @property
    def fault_reaction_active(self) -> bool:
        """True while a "ramp" fault reaction is braking the axis."""
        return self._fault_ramping

    def set_position_counts(self, position_counts: int) -> None:
        """Preset the encoder position (homing / position preset) without moving the
        motor: the reported unwrapped position becomes ``position_counts`` (the fraction of
        a count is kept).  CSP targets and hold positions restart from there."""
        self._shift_frame(int(position_counts) - math.floor(self._pos))
        self._init_control()

    def _shift_frame(self, delta: int) -> None:
        target = math.floor(self._pos) + delta
        new = self._pos + delta
        if math.floor(new) != target:  # float rounding at the edge of a count
            new = float(target)
        self._pos = new
        self._frame_shift += delta

    def set_load_blocked(self, blocked: bool) -> None:
        """Block the load mechanically (a crash or a clamp): the motor cannot move."""
        self._blocked = bool(blocked)
        if self._blocked:
            self._omega = 0.0

    def set_load_torque_nm(self, torque_nm: float) -> None:
        """External load torque [N m]; positive opposes positive motion."""
        if not math.isfinite(torque_nm):
            raise ValueError(f"load torque must be finite, is {torque_nm!r}")
        self._load_nm = float(torque_nm)

    # -- readings ------------------------------------------------------------------
    @property
    def time_ns(self) -> int:
        """Simulated time since construction / reset [ns]."""
        return self._time_ns

    @property
    def position_exact_counts(self) -> float:
        """True position [counts, float, unwrapped]."""
        return self._pos

    @property
    def frame_shift_counts(self) -> int:
        """Present encoder frame minus the power-on frame, counts (homing, position presets):
        ``position_exact_counts - frame_shift_counts`` is the rotor's power-on-frame position."""
        return self._frame_shift

    @property
    def angle_rad(self) -> float:
        """True motor angle [rad] in the current encoder frame (0 rad = 0 counts)."""
        return self._pos / self._k_counts_per_rad

    @property
    def position_unwrapped_counts(self) -> int:
        """Encoder position [counts]: floor of the true position, not wrapped."""
        return math.floor(self._pos)

    @property
    def position_counts(self) -> int:
        """Encoder position [counts] wrapped to signed INT32, like 0x6064."""
        return wrap_int32(math.floor(self._pos))

    @property
    def velocity_exact_rad_s(self) -> float:
        return self._omega

    @property
    def velocity_counts_per_s(self) -> int:
        """Actual velocity [counts/s], rounded (0x606C)."""
        return round(self._omega * self._k_counts_per_rad)

    @property
    def position_demand_unwrapped_counts(self) -> float:
        """Position demand of the position loop [counts, float]; the actual position when
        the position loop is not in use."""
        d = self._demand_or_none()
        return self._pos if d is None else d

    @property
    def position_demand_counts(self) -> int:
        """Position demand [counts], rounded and INT32-wrapped (0x60FC)."""
        return wrap_int32(round(self.position_demand_unwrapped_counts))

    @property
    def following_error_counts(self) -> int:
        """Position demand minus actual position [counts], rounded (0x60F4); 0 when the
        position loop is not in use."""
        d = self._demand_or_none()
        return 0 if d is None else round(d - self._pos)

    @property
    def torque_nm(self) -> float:
        """Actual motor torque [N m]."""
        return self._torque

    @property
    def velocity_limit_active(self) -> bool:
        """The velocity command or the actual velocity was limited in the last sub-step."""
        return self._vlim_active

    @property
    def torque_limit_active(self) -> bool:
        """The torque demand was clamped to the torque limit in the last sub-step."""
        return self._tlim_active

    @property
    def at_standstill(self) -> bool:
        return abs(self.velocity_counts_per_s) <= self.params.standstill_counts_per_s

    @property
    def target_reached(self) -> bool:
        """CiA 402 statusword bit 10: CSP: demand at the latest target and the actual
        position within ``position_window_counts``; CSV/PV: velocity within
        ``velocity_window_counts_per_s`` of the target (PV: ramp finished); homing:
        homing attained; quick stop: at standstill.  False when the power stage is off."""
        if not self._powered or self._fault:
            return False
        p = self.params
        if self._mode == "csp":
            done = self._interp_ns == 0 or self._since_latch_ns >= self._interp_ns
            return done and abs(self._tgt - self._pos) <= p.position_window_counts
        if self._mode in ("csv", "pv"):
            err = abs(self._omega - self._v_target) * self._k_counts_per_rad
            ramped = self._mode == "csv" or self._v_ramp == self._clamp_v(self._v_target)
            return ramped and err <= p.velocity_window_counts_per_s
        if self._mode == "homing":
            return self._homing_attained
        if self._mode == "quick_stop":
            return self._hold is not None and self.at_standstill
        return False


#: the presets a simulator process can be started with (``--preset``)
PRESETS = ("hob_spindle", "table", "linear_axis")


def add_preset_option(parser: argparse.ArgumentParser) -> None:
    """``--preset NAME`` for the simulators' command lines; read it with :func:`preset_params`."""
    parser.add_argument("--preset", choices=PRESETS, default="hob_spindle", help="drive model preset")


def preset_params(name: str) -> DriveModelParams:
    """The :class:`DriveModelParams` of a preset named in :data:`PRESETS`."""
    if name not in PRESETS:
        raise ValueError(f"unknown drive model preset {name!r} (known: {', '.join(PRESETS)})")
    preset: DriveModelParams = getattr(DriveModelParams, name)()
    return preset


#: ``SimAxis.preset`` (a machine profile's ``sim_model``) -> the preset it names
SIM_MODELS = {"hob_spindle": "hob_spindle", "table": "table", "linear": "linear_axis"}


def params_for(axis: SimAxis) -> DriveModelParams:
    """The drive model of one simulated axis: its preset (:data:`SIM_MODELS`), the axis's
    ``counts_per_rev``, a velocity limit of at least the preset's (the axis's when higher),
    the axis's quick-stop / fault-reaction ramp (0x6085), then ``axis.overrides``."""
    if axis.preset not in SIM_MODELS:
        known = ", ".join(SIM_MODELS)
        raise ValueError(f"axis {axis.axis}: unknown drive model preset {axis.preset!r} (known: {known})")
    preset = preset_params(SIM_MODELS[axis.preset])
    params = preset.replace(
        counts_per_rev=axis.counts_per_rev,
        velocity_limit_rad_s=max(preset.velocity_limit_rad_s, axis.velocity_limit_rad_s),
        quick_stop_decel_rad_s2=axis.quick_stop_decel_rad_s2,
        home_index_period_counts=axis.home_index_period_counts,
    )
    return params.replace(**axis.overrides) if axis.overrides else params
