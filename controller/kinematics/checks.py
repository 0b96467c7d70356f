"""Warnings on a gear and hob pair that are legal but that a shop wants to hear about:

* **no hunting tooth**: the teeth z and the hob starts z0 share a factor g > 1, so each
  start cuts only every g-th gap (z/g of them), and one start's error repeats on every g-th
  gap;
* **undercut**: the hob's straight flank cuts into the involute near the root when the
  profile shift x is below the limit of the rack-type tool,
  x_min = h_a0* - z sin^2(alpha_t) / (2 cos beta), with the tool addendum coefficient
  h_a0* = :data:`TOOL_ADDENDUM_COEFFICIENT` (the standard basic rack: the hob's addendum
  is 1.25 m_n, of which 0.25 m_n is the root clearance; undercut starts at the 1.0 m_n
  limit line);
* **pointed tip**: the normal tooth thickness at the tip circle below
  :data:`MIN_TIP_THICKNESS_MODULES` * m_n (0.2: a common workshop limit, an assumption of
  this check, not a standard's value);
* **shift range**: the hob shift the job walks (per part, diagonal) beyond the hob's usable
  length, the hob length less its working zone (the chord of the cutting depth on the
  hob's outside circle, 2 sqrt(h (d_a0 - h)): the same contact length the approach uses).

Each warning has a ``code``, the ``key`` it concerns and a ``message``.  Everything here is
pure geometry of the profiles' numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import gcd

from .helicoid import Gear, Hob, inv

TOOL_ADDENDUM_COEFFICIENT = 1.0  #: h_a0* of the undercut limit (module docstring)
MIN_TIP_THICKNESS_MODULES = 0.2  #: the pointed-tip limit, in normal modules (an assumption)


@dataclass(frozen=True)
class ShopWarning:
    code: str  #: no_hunting_tooth, undercut, pointed_tip, shift_range
    key: str  #: the profile key it concerns (gear.teeth, gear.profile_shift, job.hob_shift_mm)
    message: str

    def to_json(self) -> dict[str, str]:
        return {"code": self.code, "key": self.key, "message": self.message}


def hunting_tooth(gear: Gear, hob: Hob) -> ShopWarning | None:
    g = gcd(gear.teeth, hob.starts)
    if g == 1:
        return None
    return ShopWarning(
        "no_hunting_tooth",
        "gear.teeth",
        f"no hunting tooth: {gear.teeth} teeth and {hob.starts} hob starts share the factor {g}; each "
        f"start cuts only every {_ordinal(g)} gap ({gear.teeth // g} of {gear.teeth}), so an error of one "
        f"start shows on every {_ordinal(g)} gap (without a common factor every start meets every gap)",
    )


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def undercut_limit(gear: Gear) -> float:
    """The least profile shift x without undercut by a rack-type tool (module docstring)."""
    alpha_t = gear.transverse_pressure_angle_rad
    return TOOL_ADDENDUM_COEFFICIENT - gear.teeth * math.sin(alpha_t) ** 2 / (2.0 * math.cos(gear.beta_rad))


def undercut(gear: Gear) -> ShopWarning | None:
    x_min = undercut_limit(gear)
    if gear.profile_shift >= x_min - 1e-9:
        return None
    return ShopWarning(
        "undercut",
        "gear.profile_shift",
        f"undercut: {gear.teeth} teeth with profile shift x = {gear.profile_shift:g} is below the limit "
        f"x_min = {x_min:.3f} of the rack-type hob (h_a0* = {TOOL_ADDENDUM_COEFFICIENT:g}); the root "
        f"flank is cut away; give x >= {x_min:.3f}",
    )


def tip_thickness_mm(gear: Gear) -> float:
    """The normal tooth thickness at the tip circle (zero backlash), mm: the transverse
    thickness s_at = d_a (s_t / d + inv alpha_t - inv alpha_at) turned to the normal
    section with the helix angle at the tip, tan beta_a = tan beta d_a / d.  Negative:
    the flanks cross below the tip circle."""
    r, r_a, r_b = gear.pitch_radius_mm, gear.tip_radius_mm, gear.base_radius_mm
    alpha_t = gear.transverse_pressure_angle_rad
    s_t = gear.normal_tooth_thickness_mm / math.cos(gear.beta_rad)
    alpha_at = math.acos(min(1.0, r_b / r_a))
    s_at = 2 * r_a * (s_t / (2 * r) + inv(alpha_t) - inv(alpha_at))
    beta_a = math.atan(math.tan(gear.beta_rad) * r_a / r)
    return s_at * math.cos(beta_a)


def pointed_tip(gear: Gear) -> ShopWarning | None:
    s_an = tip_thickness_mm(gear)
    limit = MIN_TIP_THICKNESS_MODULES * gear.normal_module_mm
    if s_an >= limit:
        return None
    return ShopWarning(
        "pointed_tip",
        "gear.profile_shift",
        f"pointed tip: the normal tooth thickness at the tip circle is {s_an:.3f} mm, below "
        f"{MIN_TIP_THICKNESS_MODULES:g} m_n = {limit:.3f} mm (less profile shift, or a smaller tip diameter)",
    )


def working_zone_mm(hob: Hob, depth_mm: float) -> float:
    """The hob's working zone along its axis at a cutting depth (module docstring), mm."""
    d_a0 = hob.outside_diameter_mm
    return 2.0 * math.sqrt(max(depth_mm * (d_a0 - depth_mm), 0.0))


def shift_range(hob: Hob, depth_mm: float, shifts_mm: list[float]) -> ShopWarning | None:
    """``shifts_mm``: every hob shift Y the job sets (JobPlan.y_walk)."""
    usable = hob.length_mm - working_zone_mm(hob, depth_mm)
    walked = max(shifts_mm) - min(shifts_mm) if shifts_mm else 0.0
    if walked <= usable + 1e-9:
        return None
    return ShopWarning(
        "shift_range",
        "job.shift_between_parts_mm",
        f"hob shift range {walked:.3f} mm is beyond the hob's usable length {usable:.3f} mm "
        f"(length {hob.length_mm:g} mm less the working zone {working_zone_mm(hob, depth_mm):.3f} mm "
        f"at {depth_mm:g} mm depth)",
    )


def pair_warnings(gear: Gear, hob: Hob) -> list[ShopWarning]:
    """The warnings of a gear and hob pair (hunting tooth, undercut, pointed tip)."""
    found = (hunting_tooth(gear, hob), undercut(gear), pointed_tip(gear))
    return [w for w in found if w is not None]
