"""The validated profiles as frozen data: what every later layer reads.

Units are in the names: ``max_speed`` is rpm (rotary) or mm/min (linear) as in the
profile, and :meth:`AxisConfig.max_speed_units_per_s` gives it in deg/s or mm/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

from hobsync.controller.kinematics.helicoid import Gear, Hob
from hobsync.controller.kinematics.hobbing import FeedDirection, Method

AXIS_LETTERS = ("B", "C", "X", "Y", "Z", "A")
REQUIRED_AXES = ("B", "C", "X", "Z")
ROTARY_AXES = ("B", "C", "A")
DEFAULT_SIM_MODEL = {"B": "hob_spindle", "C": "table"}


@dataclass(frozen=True)
class AxisConfig:
    letter: str
    bus: str
    address: int
    drive: str  #: resolved path of the drive profile
    kind: str
    counts_per_rev: int
    reduction: tuple[int, int]
    lead_mm: Fraction | None
    direction: int
    max_speed: float  #: rpm (rotary) or mm/min (linear)
    max_accel: float  #: rev/s^2 (rotary) or mm/s^2 (linear)
    min_position: float | None
    max_position: float | None
    sim_model: str

    @property
    def rotary(self) -> bool:
        return self.kind == "rotary"

    @property
    def unit(self) -> str:
        return "deg" if self.rotary else "mm"

    @property
    def counts_per_unit(self) -> Fraction:
        """Counts per axis revolution (rotary) or per mm (linear), exact."""
        per_rev = Fraction(self.counts_per_rev * self.reduction[0], self.reduction[1])
        return per_rev if self.lead_mm is None else per_rev / self.lead_mm

    @property
    def max_speed_units_per_s(self) -> float:
        """``max_speed`` in deg/s (rotary, from rpm) or mm/s (linear, from mm/min)."""
        return self.max_speed * 6.0 if self.rotary else self.max_speed / 60.0

    @property
    def max_accel_units_per_s2(self) -> float:
        """``max_accel`` in deg/s^2 (rotary, from rev/s^2) or mm/s^2 (linear)."""
        return self.max_accel * 360.0 if self.rotary else self.max_accel

    @property
    def motor_rad_per_unit(self) -> float:
        """Motor radians per axis degree (rotary) or per axis mm (linear)."""
        motor_per_axis_rev = self.reduction[0] / self.reduction[1]
        if self.rotary:
            return motor_per_axis_rev * 2 * math.pi / 360.0
        assert self.lead_mm is not None
        return motor_per_axis_rev * 2 * math.pi / float(self.lead_mm)


@dataclass(frozen=True)
class BusConfig:
    name: str
    driver: str
    spec: str
    bitrate_bps: int
    simulate: bool


@dataclass(frozen=True)
class Machine:
    file: str
    name: str
    description: str
    cycle_s: float
    coupling: str
    buses: dict[str, BusConfig]
    axes: dict[str, AxisConfig]
    monitor: dict[str, Any]
    #: feed_min, feed_max, hob_min, hob_max (shares of the programmed values)
    overrides: dict[str, float] = field(default_factory=dict)
    #: the ``[probe]`` table (axis, input_bit, offset_deg, speed_deg_per_s, gaps): a tooth-gap
    #: probe on a drive's digital input; None: the machine has none
    probe: dict[str, Any] | None = None


@dataclass(frozen=True)
class Cut:
    name: str
    depth_mm: float
    feed_mm_per_rev: float
    hob_speed_rpm: float  #: as given, or from the cutting speed given
    method: Method
    feed_direction: FeedDirection
    cutting_speed_m_per_min: float | None = None  #: as given (None: the hob speed was given)


@dataclass(frozen=True)
class Job:
    file: str
    name: str
    gear: Gear
    hob: Hob
    machine: Machine
    gear_file: str
    hob_file: str
    method: Method
    feed_direction: FeedDirection
    clearance_mm: float
    blank_diameter_mm: float
    hob_shift_mm: float
    shift_between_parts_mm: float
    parts: int
    phase_deg: float | None
    cuts: tuple[Cut, ...]
    crowning_um: float = 0.0
    taper_deg: float = 0.0
    diagonal_shift_per_feed: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
