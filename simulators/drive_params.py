"""Parameters of one simulated servo axis, and the presets of the shipped machines.

:class:`DriveModelParams` is what a :class:`~hobsync.simulators.drive_model.DriveModel`
is built from; every field is validated on construction (``problems`` lists every rule
broken).  Motor side, SI units as the field names say.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

FAULT_REACTIONS = ("ramp", "coast")
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class DriveModelParams:
    """Parameters of one servo axis, motor side.  Defaults are the hob-spindle preset."""

    counts_per_rev: int = 1 << 20  #: encoder counts per motor revolution
    inertia_kg_m2: float = 1.5e-3  #: total inertia seen by the motor
    viscous_nm_per_rad_s: float = 1.0e-4  #: viscous friction
    coulomb_nm: float = 0.05  #: Coulomb (dry) friction, also the stiction level
    torque_limit_nm: float = 14.0  #: peak torque of drive + motor (0x6072)
    velocity_limit_rad_s: float = 314.0  #: drive speed limit (0x6080), 3000 rpm
    current_lag_s: float = 2.0e-4  #: time constant of the closed current loop
    velocity_kp_nm_per_rad_s: float = 1.9  #: velocity-loop gain Kv
    velocity_ti_s: float = 5.0e-3  #: velocity-loop integral time Ti
    position_kp_per_s: float = 100.0  #: position-loop gain (velocity per following error)
    profile_accel_rad_s2: float = 1500.0  #: profile acceleration/deceleration (0x6083/0x6084)
    quick_stop_decel_rad_s2: float = 3000.0  #: quick-stop deceleration (0x6085)
    following_error_window_counts: int = 1 << 19  #: 0x6065; half a revolution
    following_error_timeout_s: float = 0.010  #: 0x6066
    position_window_counts: int = 1 << 10  #: 0x6067 (target reached, CSP)
    velocity_window_counts_per_s: int = 1 << 14  #: 0x606D (target reached, CSV / PV)
    standstill_counts_per_s: int = 1 << 10  #: below this |velocity| the axis is at standstill
    substep_s: float = 2.5e-4  #: internal integration sub-step
    home_switch_counts: int = 1 << 18  #: home switch position, in the power-on encoder frame
    homing_speed_rad_s: float = 20.0  #: homing search speed (0x6099), magnitude
    home_offset_counts: int = 0  #: position assigned to the home switch edge (0x607C)
    #: 0: one home switch (a linear axis).  > 0: the switch repeats every this many counts (a
    #: rotary axis's reference mark, once per revolution of the axis); the search then runs
    #: forward to the next mark, within one revolution from wherever the axis stands
    home_index_period_counts: int = 0
    fault_reaction: str = "ramp"  #: "ramp" (quick-stop ramp, then disable) or "coast"

    def __post_init__(self) -> None:
        problems = self.problems()
        if problems:
            raise ValueError("invalid DriveModelParams: " + "; ".join(problems))

    def problems(self) -> list[str]:
        """Every rule the parameters break, as ``field: rule`` strings (empty when valid)."""
        out: list[str] = []
        positive = (
            "inertia_kg_m2",
            "torque_limit_nm",
            "velocity_limit_rad_s",
            "current_lag_s",
            "velocity_kp_nm_per_rad_s",
            "velocity_ti_s",
            "position_kp_per_s",
            "profile_accel_rad_s2",
            "quick_stop_decel_rad_s2",
            "substep_s",
            "homing_speed_rad_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                out.append(f"{name}: must be a finite number > 0, is {value!r}")
        for name in ("viscous_nm_per_rad_s", "coulomb_nm", "following_error_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                out.append(f"{name}: must be a finite number >= 0, is {value!r}")
        ints = (
            "counts_per_rev",
            "following_error_window_counts",
            "position_window_counts",
            "velocity_window_counts_per_s",
            "standstill_counts_per_s",
        )
        for name in ints:
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
                out.append(f"{name}: must be an integer > 0, is {value!r}")
        for name in ("home_switch_counts", "home_offset_counts"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool)):
                out.append(f"{name}: must be an integer, is {value!r}")
        period = self.home_index_period_counts
        if not (isinstance(period, int) and not isinstance(period, bool) and period >= 0):
            out.append(f"home_index_period_counts: must be an integer >= 0, is {period!r}")
        if self.fault_reaction not in FAULT_REACTIONS:
            out.append(
                f"fault_reaction: must be one of {', '.join(FAULT_REACTIONS)}, is {self.fault_reaction!r}"
            )
        if isinstance(self.substep_s, int | float) and not 1e-6 <= self.substep_s <= 1e-2:
            out.append(f"substep_s: must be between 1 µs and 10 ms, is {self.substep_s!r}")
        return out

    def replace(self, **changes: object) -> DriveModelParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    # -- presets -------------------------------------------------------------------
    @classmethod
    def hob_spindle(cls) -> DriveModelParams:
        """Hob spindle B: 1.5 kW servo (rated 4.8 N m, peak 14 N m, 3000 rpm) driving the
        hob arbor through a belt; 1.5e-3 kg m² at the motor (rotor 2.5e-4 + arbor and hob).
        Velocity loop ~200 Hz (Kv = J * 2π * 200), Ti 5 ms, position kp 100 /s."""
        return cls()

    @classmethod
    def table(cls) -> DriveModelParams:
        """Work table C: 2 kW servo (peak 20 N m, 2000 rpm) through a 1:90 worm; a 50 kg m²
        table reflects 6.2e-3 kg m², plus rotor and worm: 8e-3 kg m².  The worm brings much
        friction (0.5 N m Coulomb).  Velocity loop ~100 Hz, Ti 10 ms, position kp 60 /s."""
        return cls(
            inertia_kg_m2=8.0e-3,
            viscous_nm_per_rad_s=2.0e-3,
            coulomb_nm=0.5,
            torque_limit_nm=20.0,
            velocity_limit_rad_s=209.0,
            current_lag_s=2.5e-4,
            velocity_kp_nm_per_rad_s=5.0,
            velocity_ti_s=10.0e-3,
            position_kp_per_s=60.0,
            profile_accel_rad_s2=800.0,
            quick_stop_decel_rad_s2=1500.0,
            following_error_window_counts=1 << 19,
            following_error_timeout_s=0.020,
            homing_speed_rad_s=10.0,
        )

    @classmethod
    def linear_axis(cls) -> DriveModelParams:
        """Linear axis (Z, X, Y): 1 kW servo (peak 9.5 N m, 3000 rpm) on a 10 mm ball screw;
        rotor 3e-4 + screw 5e-4 + 200 kg slide (m (p/2π)² = 5e-4): 1.3e-3 kg m².
        Velocity loop ~250 Hz, Ti 4 ms, position kp 120 /s."""
        return cls(
            inertia_kg_m2=1.3e-3,
            viscous_nm_per_rad_s=5.0e-4,
            coulomb_nm=0.2,
            torque_limit_nm=9.5,
            velocity_limit_rad_s=314.0,
            current_lag_s=2.0e-4,
            velocity_kp_nm_per_rad_s=2.0,
            velocity_ti_s=4.0e-3,
            position_kp_per_s=120.0,
            profile_accel_rad_s2=2000.0,
            quick_stop_decel_rad_s2=4000.0,
            following_error_window_counts=1 << 18,
            following_error_timeout_s=0.010,
            homing_speed_rad_s=15.0,
        )


def decel_counts_per_s2(params: DriveModelParams) -> int:
    """The quick-stop deceleration of ``params`` in encoder counts/s^2 (CiA 402 0x6085 units)."""
    return round(params.quick_stop_decel_rad_s2 * params.counts_per_rev / _TWO_PI)


def decel_rad_s2(counts_per_s2: int, counts_per_rev: int) -> float:
    """A 0x6085 value (counts/s^2) as the model's deceleration, rad/s^2."""
    return counts_per_s2 * _TWO_PI / counts_per_rev
