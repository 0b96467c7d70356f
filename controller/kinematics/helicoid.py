"""Involute helicoids (Poritsky & Dudley 1948, Eq. 1.3) and the gear and hob that carry them.

Conventions (the paper's, kept everywhere in this package):

* ``C`` (``c_mm_per_rad``) is the axial displacement per radian of the screw motion,
  **positive for a right-hand helicoid, negative for a left-hand one**; a spur gear has
  ``C = ±inf`` (we use ``+inf``, i.e. a spur gear counts as right-hand: the result of
  every formula is the same with ``-inf``, see docs/sign-conventions.md).
* ``tan(lambda_b) = C / R_b`` (1.12): the *base lead angle*, measured from the transverse
  plane, signed like ``C``.  A spur gear has ``lambda_b = +90 deg``.  ``lambda`` is the
  complement of the usual helix angle: ``lambda_p = ±(90 deg - beta)``.
* Formulas that would multiply ``C`` by ``cos(lambda_b)`` use the equivalent
  ``R_b sin(lambda_b)`` so that spur gears need no special case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from hobsync.controller.errors import KinematicsError

#: helix angles below this (deg) are treated as a spur gear
SPUR_HELIX_DEG = 1e-9


class Hand(Enum):
    RIGHT = "right"
    LEFT = "left"

    @property
    def sign(self) -> int:
        """+1 right, -1 left: the sign of ``C``."""
        return 1 if self is Hand.RIGHT else -1


def inv(angle_rad: float) -> float:
    """The involute function ``tan(a) - a`` (paper, after Eq. 5.12)."""
    return math.tan(angle_rad) - angle_rad


def inv_inverse(value: float) -> float:
    """The angle ``a`` in [0, pi/2) with ``inv(a) = value`` (Newton iteration)."""
    if value < 0:
        raise ValueError("inv() is not negative on [0, pi/2)")
    a = (3.0 * value) ** (1.0 / 3.0) if value < 0.5 else math.atan(value + 1.0)
    for _ in range(60):
        f = inv(a) - value
        a_new = a - f / math.tan(a) ** 2 if a > 0 else a
        if a_new <= 0 or a_new >= math.pi / 2:
            a_new = 0.5 * (a + (0.0 if a_new <= 0 else math.pi / 2))
        if abs(a_new - a) < 1e-16:
            return a_new
        a = a_new
    return a


@dataclass(frozen=True)
class InvoluteHelicoid:
    """The surface (1.3): base radius ``R_b`` and axial displacement per radian ``C``."""

    base_radius_mm: float  #: R_b > 0
    c_mm_per_rad: float  #: C; > 0 right hand, < 0 left hand, +inf spur

    def __post_init__(self) -> None:
        if not (self.base_radius_mm > 0 and math.isfinite(self.base_radius_mm)):
            raise KinematicsError(f"base radius must be positive and finite, got {self.base_radius_mm}")
        if self.c_mm_per_rad == 0 or math.isnan(self.c_mm_per_rad):
            raise KinematicsError("C (axial displacement per radian) must be non-zero")

    @property
    def is_spur(self) -> bool:
        return math.isinf(self.c_mm_per_rad)

    @property
    def base_lead_angle_rad(self) -> float:
        """lambda_b, signed like C (1.12); +pi/2 for a spur gear."""
        if self.is_spur:
            return math.copysign(math.pi / 2, self.c_mm_per_rad)
        return math.atan(self.c_mm_per_rad / self.base_radius_mm)

    @property
    def lead_mm(self) -> float:
        """Axial advance per turn, ``2 pi |C|``; ``inf`` for a spur gear."""
        return 2.0 * math.pi * abs(self.c_mm_per_rad)

    @property
    def base_helix_angle_rad(self) -> float:
        """beta_b = 90 deg - |lambda_b| (the usual helix angle of the base helix, unsigned)."""
        return math.pi / 2 - abs(self.base_lead_angle_rad)

    def rb_sin_lb(self) -> float:
        """``R_b sin(lambda_b) = C cos(lambda_b)``, finite for spur gears too."""
        return self.base_radius_mm * math.sin(self.base_lead_angle_rad)

    def normal_base_pitch_mm(self, teeth: int) -> float:
        """The normal distance between adjacent flanks, ``(2 pi / N) C cos(lambda_b)`` (5.3)."""
        return 2.0 * math.pi / teeth * abs(self.rb_sin_lb())

    def normal(self, phi1: float) -> tuple[float, float, float]:
        """The unit normal (2.8): (sin phi1 sin lb, -cos phi1 sin lb, cos lb)."""
        lb = self.base_lead_angle_rad
        return (math.sin(phi1) * math.sin(lb), -math.cos(phi1) * math.sin(lb), math.cos(lb))


@dataclass(frozen=True)
class Gear:
    """An involute cylindrical gear (external), specified in the normal section."""

    normal_module_mm: float
    teeth: int
    helix_angle_deg: float  #: at the reference diameter, >= 0; 0 = spur
    hand: Hand  #: ignored for spur gears
    normal_pressure_angle_deg: float
    face_width_mm: float
    profile_shift: float = 0.0  #: x, in modules; + moves the hob out (thicker teeth)
    tip_diameter_mm: float | None = None  #: default d + 2 m_n (1 + x)
    root_diameter_mm: float | None = None  #: default d - 2 m_n (1.25 - x)

    @property
    def beta_rad(self) -> float:
        return math.radians(self.helix_angle_deg)

    @property
    def is_spur(self) -> bool:
        """Helix angles below SPUR_HELIX_DEG count as spur (a lead of > 1e11 m)."""
        return abs(self.helix_angle_deg) < SPUR_HELIX_DEG

    @property
    def hand_sign(self) -> int:
        """+1 right (and spur), -1 left."""
        return 1 if self.is_spur else self.hand.sign

    @property
    def alpha_n_rad(self) -> float:
        return math.radians(self.normal_pressure_angle_deg)

    @property
    def transverse_module_mm(self) -> float:
        return self.normal_module_mm / math.cos(self.beta_rad)

    @property
    def pitch_radius_mm(self) -> float:
        """Reference (pitch) radius r = z m_n / (2 cos beta)."""
        return self.teeth * self.transverse_module_mm / 2.0

    @property
    def transverse_pressure_angle_rad(self) -> float:
        """tan(alpha_t) = tan(alpha_n) / cos(beta)."""
        return math.atan(math.tan(self.alpha_n_rad) / math.cos(self.beta_rad))

    @property
    def base_radius_mm(self) -> float:
        return self.pitch_radius_mm * math.cos(self.transverse_pressure_angle_rad)

    @property
    def c_mm_per_rad(self) -> float:
        """C = hand * r / tan(beta) (lead / 2 pi, signed); +inf for spur."""
        if self.is_spur:
            return math.inf
        return self.hand_sign * self.pitch_radius_mm / math.tan(self.beta_rad)

    @property
    def helicoid(self) -> InvoluteHelicoid:
        return InvoluteHelicoid(self.base_radius_mm, self.c_mm_per_rad)

    @property
    def lead_mm(self) -> float:
        return self.helicoid.lead_mm

    @property
    def pitch_lead_angle_rad(self) -> float:
        """lambda_p = hand * (90 deg - beta)."""
        return self.hand_sign * (math.pi / 2 - self.beta_rad)

    @property
    def tip_radius_mm(self) -> float:
        if self.tip_diameter_mm is not None:
            return self.tip_diameter_mm / 2.0
        return self.pitch_radius_mm + self.normal_module_mm * (1.0 + self.profile_shift)

    @property
    def root_radius_mm(self) -> float:
        if self.root_diameter_mm is not None:
            return self.root_diameter_mm / 2.0
        return self.pitch_radius_mm - self.normal_module_mm * (1.25 - self.profile_shift)

    @property
    def normal_base_pitch_mm(self) -> float:
        return self.helicoid.normal_base_pitch_mm(self.teeth)

    @property
    def normal_tooth_thickness_mm(self) -> float:
        """Design normal arc tooth thickness at the reference circle: m_n (pi/2 + 2 x tan alpha_n)."""
        return self.normal_module_mm * (math.pi / 2 + 2.0 * self.profile_shift * math.tan(self.alpha_n_rad))

    def span_teeth(self) -> int:
        """The usual number of teeth k for a span (base tangent) measurement."""
        at = self.transverse_pressure_angle_rad
        zn = self.teeth * inv(at) / inv(self.alpha_n_rad)  # virtual number of teeth
        return max(2, round(zn * self.normal_pressure_angle_deg / 180.0 + 0.5))

    def span_mm(self, k: int, normal_thickness_mm: float | None = None) -> float:
        """Base tangent length W_k over ``k`` teeth, measured normal to the base helix.

        W_k = m_n cos(alpha_n) [pi (k - 1/2) + z inv(alpha_t)] + 2 x m_n sin(alpha_n)
        for the design thickness; for another normal thickness s_n the shift term is
        (s_n - pi m_n / 2) cos(alpha_n).
        """
        mn, an = self.normal_module_mm, self.alpha_n_rad
        sn = self.normal_tooth_thickness_mm if normal_thickness_mm is None else normal_thickness_mm
        return mn * math.cos(an) * (
            math.pi * (k - 0.5) + self.teeth * inv(self.transverse_pressure_angle_rad)
        ) + (sn - math.pi * mn / 2) * math.cos(an)


@dataclass(frozen=True)
class Hob:
    """An involute hob (the 'theoretically correct involute hob'): a worm whose thread
    flanks are involute helicoids, with ``starts`` threads."""

    starts: int
    normal_module_mm: float
    normal_pressure_angle_deg: float
    pitch_diameter_mm: float
    outside_diameter_mm: float
    hand: Hand
    length_mm: float

    @property
    def alpha_n_rad(self) -> float:
        return math.radians(self.normal_pressure_angle_deg)

    @property
    def pitch_radius_mm(self) -> float:
        return self.pitch_diameter_mm / 2.0

    @property
    def lead_angle_rad(self) -> float:
        """gamma = asin(z0 m_n / d0), unsigned, at the pitch diameter."""
        s = self.starts * self.normal_module_mm / self.pitch_diameter_mm
        if not 0 < s < 1:
            raise KinematicsError(
                f"hob: starts x module / pitch diameter = {s:.6g} must be in (0, 1) for a real lead angle"
            )
        return math.asin(s)

    @property
    def transverse_pressure_angle_rad(self) -> float:
        """In the hob's transverse plane (normal to its axis): tan = tan(alpha_n) / sin(gamma)."""
        return math.atan(math.tan(self.alpha_n_rad) / math.sin(self.lead_angle_rad))

    @property
    def base_radius_mm(self) -> float:
        return self.pitch_radius_mm * math.cos(self.transverse_pressure_angle_rad)

    @property
    def c_mm_per_rad(self) -> float:
        """C' = hand * r0 tan(gamma) = hand * z0 m_n / (2 cos gamma)."""
        return self.hand.sign * self.pitch_radius_mm * math.tan(self.lead_angle_rad)

    @property
    def lead_mm(self) -> float:
        return 2.0 * math.pi * abs(self.c_mm_per_rad)

    @property
    def helicoid(self) -> InvoluteHelicoid:
        return InvoluteHelicoid(self.base_radius_mm, self.c_mm_per_rad)

    @property
    def pitch_lead_angle_rad(self) -> float:
        """lambda_p' = hand * gamma."""
        return self.hand.sign * self.lead_angle_rad

    @property
    def normal_base_pitch_mm(self) -> float:
        return self.helicoid.normal_base_pitch_mm(self.starts)

    @property
    def tip_radius_mm(self) -> float:
        return self.outside_diameter_mm / 2.0

    @property
    def reference_thickness_rad(self) -> float:
        """Angular thread thickness at the pitch radius, in the hob's transverse plane:
        half the angular pitch, pi / z0 (a standard hob's thread is half the normal pitch)."""
        return math.pi / self.starts
