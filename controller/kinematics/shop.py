"""Shop calculations from Sec. 5 of Poritsky & Dudley (1948).

G is the work gear, G' the hob (as in the rest of this package).  Angular tooth
thicknesses are in the transverse plane of their own member, in rad; thicknesses in mm
are normal arc thicknesses at the gear's reference circle unless named otherwise.
``delta_d_mm > 0`` means the hob is further out (centre distance larger): thicker teeth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hobsync.controller.errors import KinematicsError

from .helicoid import Gear, Hob, inv, inv_inverse
from .hobbing import design_shaft_angle, swivel_from_shaft_angle
from .mesh import pitch_point


def design_center_distance_mm(gear: Gear, hob: Hob) -> float:
    """D for the design tooth thickness: R_p + R_p' (5.11) plus the profile shift x m_n."""
    return gear.pitch_radius_mm + hob.pitch_radius_mm + gear.profile_shift * gear.normal_module_mm


def backlash_gear_rad(gear: Gear, hob: Hob, delta_d_mm: float, shaft_angle_rad: float | None = None) -> float:
    """(5.28): backlash as a rotation of G, 2 dD sin(phi1) / R_b.  Also the increase of
    G's angular tooth thickness when a generating tool shaped like G' is moved out by dD."""
    sigma = design_shaft_angle(gear, hob) if shaft_angle_rad is None else shaft_angle_rad
    pp = pitch_point(gear.helicoid, hob.helicoid, sigma)
    return 2.0 * delta_d_mm * math.sin(abs(pp.phi1_rad)) / gear.base_radius_mm


def backlash_tool_rad(gear: Gear, hob: Hob, delta_d_mm: float, shaft_angle_rad: float | None = None) -> float:
    """(5.29): the same backlash as a rotation of G', 2 dD sin(phi1') / R_b'."""
    sigma = design_shaft_angle(gear, hob) if shaft_angle_rad is None else shaft_angle_rad
    pp = pitch_point(gear.helicoid, hob.helicoid, sigma)
    return 2.0 * delta_d_mm * math.sin(abs(pp.phi1_tool_rad)) / hob.base_radius_mm


def thickness_change_mm(gear: Gear, delta_theta_rad: float) -> float:
    """A change of G's angular thickness as a normal arc thickness at the reference circle."""
    return delta_theta_rad * gear.pitch_radius_mm * math.cos(gear.beta_rad)


def infeed_from_span_mm(gear: Gear, measured_span_mm: float, target_span_mm: float | None = None) -> float:
    """Radial correction dX (mm, + = out) that turns the measured span W_k into the target.

    From (5.28) the angular thickness changes by 2 dD sin(phi1) / R_b; on the base
    cylinder that is 2 dD sin(alpha_t), and normal to the base helix
    dW = 2 dD sin(alpha_t) cos(beta_b) = 2 dD sin(alpha_n).
    """
    target = gear.span_mm(gear.span_teeth()) if target_span_mm is None else target_span_mm
    cos_bb = math.cos(gear.helicoid.base_helix_angle_rad)
    return (target - measured_span_mm) / (2.0 * math.sin(gear.transverse_pressure_angle_rad) * cos_bb)


def infeed_from_thickness_mm(
    gear: Gear, measured_thickness_mm: float, target_thickness_mm: float | None = None
) -> float:
    """Radial correction dX from a measured normal arc tooth thickness at the reference
    circle: ds_n = 2 dD tan(alpha_n)."""
    target = gear.normal_tooth_thickness_mm if target_thickness_mm is None else target_thickness_mm
    return (target - measured_thickness_mm) / (2.0 * math.tan(gear.alpha_n_rad))


def _hob_thickness_at(hob: Hob, radius_mm: float, ref_radius_mm: float, ref_thickness_rad: float) -> float:
    """Angular thread thickness of G' at ``radius_mm`` from its value at a reference radius
    (5.19)-(5.20): along an involute phi2 is constant, so psi(r) = psi_ref + 2 (inv a_ref - inv a(r))."""
    rb = hob.base_radius_mm
    if radius_mm < rb:
        raise KinematicsError(f"hob radius {radius_mm:.4f} mm is inside its base cylinder {rb:.4f} mm")
    return ref_thickness_rad + 2.0 * (inv(math.acos(rb / ref_radius_mm)) - inv(math.acos(rb / radius_mm)))


@dataclass(frozen=True)
class GeneratedThickness:
    """The tooth thickness a hob produces at a setting (Sigma_bar, D)."""

    shaft_angle_rad: float
    center_distance_mm: float
    pitch_radius_mm: float  #: R_p_bar (5.13) for Sigma_bar
    pitch_radius_tool_mm: float  #: R_p'_bar (5.14)
    zero_backlash_distance_mm: float  #: D_bar (5.11)
    angular_thickness_rad: float  #: G's angular thickness at its reference radius
    normal_thickness_mm: float  #: normal arc thickness at the reference radius


def generated_thickness(
    gear: Gear,
    hob: Hob,
    shaft_angle_rad: float,
    center_distance_mm: float,
    *,
    hob_reference_radius_mm: float | None = None,
    hob_reference_thickness_rad: float | None = None,
) -> GeneratedThickness:
    """The worked example at the end of Sec. 5, as a procedure.

    1. phi1_bar, phi1'_bar from (3.9)-(3.10) with Sigma_bar; R_p_bar, R_p'_bar (5.13)-(5.14);
       D_bar = R_p_bar + R_p'_bar (5.11).
    2. The hob's angular thickness at R_p'_bar via the involute function (5.20).
    3. (5.18): G's angular thickness at R_p_bar for zero backlash at D_bar.
    4. Move G' by dD = D - D_bar and add (5.28).
    5. Carry the thickness to G's reference radius with (5.20).

    The profile stays an involute of the same base cylinder (Theorem A holds at any
    Sigma); only the thickness changes.  A resharpened hob is described by its new
    reference radius and the thickness there (see :func:`resharpened_hob`).
    """
    r_ref = hob.pitch_radius_mm if hob_reference_radius_mm is None else hob_reference_radius_mm
    psi_ref = (
        hob.reference_thickness_rad if hob_reference_thickness_rad is None else hob_reference_thickness_rad
    )
    pp = pitch_point(gear.helicoid, hob.helicoid, shaft_angle_rad)
    phi1 = abs(pp.phi1_rad)
    psi_tool = _hob_thickness_at(hob, pp.pitch_radius_tool_mm, r_ref, psi_ref)
    n, n2 = gear.teeth, hob.starts
    theta_bar = (2 * math.pi / n) * (1.0 - psi_tool / (2 * math.pi / n2))  # (5.18)
    dd = center_distance_mm - pp.center_distance_mm
    theta_bar += 2.0 * dd * math.sin(phi1) / gear.base_radius_mm  # (5.28)
    theta_ref = theta_bar + 2.0 * (inv(phi1) - inv(gear.transverse_pressure_angle_rad))  # (5.20)
    return GeneratedThickness(
        shaft_angle_rad,
        center_distance_mm,
        pp.pitch_radius_mm,
        pp.pitch_radius_tool_mm,
        pp.center_distance_mm,
        theta_ref,
        thickness_change_mm(gear, theta_ref),
    )


def distance_for_thickness_mm(
    gear: Gear,
    hob: Hob,
    shaft_angle_rad: float,
    target_thickness_mm: float | None = None,
    **hob_reference: float,
) -> float:
    """The centre distance D that gives the target normal thickness at ``shaft_angle_rad``
    (thickness is linear in D by (5.28))."""
    target = gear.normal_tooth_thickness_mm if target_thickness_mm is None else target_thickness_mm
    d0 = design_center_distance_mm(gear, hob)
    t0 = generated_thickness(gear, hob, shaft_angle_rad, d0, **hob_reference).normal_thickness_mm
    pp = pitch_point(gear.helicoid, hob.helicoid, shaft_angle_rad)
    slope = thickness_change_mm(gear, 2.0 * math.sin(abs(pp.phi1_rad)) / gear.base_radius_mm)
    return d0 + (target - t0) / slope


@dataclass(frozen=True)
class ResharpenedHob:
    """What resharpening changes and what it does not."""

    new_outside_diameter_mm: float
    new_pitch_diameter_mm: float
    lead_angle_rad: float  #: at the new pitch diameter: tan = |C'| / r0_new (lead unchanged)
    old_lead_angle_rad: float
    ratio_unchanged: bool  #: the flanks are the same involute helicoids: N'/N holds
    recommended_shaft_angle_rad: float  #: lambda_p + lambda_p'(new)
    recommended_swivel_angle_rad: float
    recommended_center_distance_mm: float  #: for the design thickness at the recommended Sigma
    unchanged_sigma_center_distance_mm: float  #: D for the design thickness if Sigma is left as it was
    unchanged_sigma_thickness_error_mm: float  #: thickness error if Sigma is left and D set as recommended


def resharpened_hob(gear: Gear, hob: Hob, new_outside_diameter_mm: float) -> ResharpenedHob:
    """A hob ground back to a smaller outside diameter.

    Radial relief moves the profile inward by dr = (d_a - d_a,new)/2: each flank stays the
    same involute helicoid (Theorem D: a relieved flank moved radially is the same
    surface rotated), so R_b', C', the lead and the normal base pitch do not change, and
    neither does the ratio.  The pitch radius (where the thread is half the pitch) drops by
    dr, so the lead angle there grows: tan(gamma_new) = |C'| / r0_new.
    """
    dr = (hob.outside_diameter_mm - new_outside_diameter_mm) / 2.0
    if dr < 0:
        raise KinematicsError("a resharpened hob cannot grow: new outside diameter > old")
    r0_new = hob.pitch_radius_mm - dr
    if r0_new <= hob.base_radius_mm:
        raise KinematicsError("resharpened past the hob's base cylinder")
    c2 = hob.c_mm_per_rad
    gamma_new = math.atan(abs(c2) / r0_new)
    ref = {"hob_reference_radius_mm": r0_new, "hob_reference_thickness_rad": hob.reference_thickness_rad}
    sigma_old = design_shaft_angle(gear, hob)
    sigma_new = gear.pitch_lead_angle_rad + hob.hand.sign * gamma_new
    d_new = distance_for_thickness_mm(gear, hob, sigma_new, **ref)
    d_old_sigma = distance_for_thickness_mm(gear, hob, sigma_old, **ref)
    err = (
        generated_thickness(gear, hob, sigma_old, d_new, **ref).normal_thickness_mm
        - gear.normal_tooth_thickness_mm
    )
    return ResharpenedHob(
        new_outside_diameter_mm,
        2.0 * r0_new,
        gamma_new,
        hob.lead_angle_rad,
        True,
        sigma_new,
        swivel_from_shaft_angle(sigma_new)[0],
        d_new,
        d_old_sigma,
        err,
    )


# -- over balls (pins): M_dK ------------------------------------------------------------------
def _ball_terms(gear: Gear, ball_diameter_mm: float) -> tuple[float, float]:
    """(inv alpha_t + D_M / (m_n z cos alpha_n) - pi / z, the factor of 2 r_M in M_dK)."""
    z, mn = gear.teeth, gear.normal_module_mm
    if ball_diameter_mm <= 0:
        raise KinematicsError(f"ball diameter {ball_diameter_mm!r} mm must be > 0")
    base = inv(gear.transverse_pressure_angle_rad) + ball_diameter_mm / (mn * z * math.cos(gear.alpha_n_rad))
    factor = 1.0 if z % 2 == 0 else math.cos(math.pi / (2 * z))
    return base - math.pi / z, factor


def over_balls_mm(gear: Gear, ball_diameter_mm: float, normal_thickness_mm: float | None = None) -> float:
    """The dimension over two balls (pins) M_dK of an external gear, mm.

    The ball's centre lies on the space's centre line, D_M / 2 from each flank along the
    flank's normal; that normal lies in the base tangent plane at the base helix angle
    beta_b to the transverse plane, so in the transverse plane the centre lies on the flank's
    involute shifted by D_M / (2 cos beta_b) along the base circle:

        inv alpha_Mt = inv alpha_t + s_n / (m_n z) + D_M / (m_n z cos alpha_n) - pi / z
        (using d_b cos beta_b = m_n z cos alpha_n and s_t / d = s_n / (m_n z))
        r_M = r_b / cos alpha_Mt;   M_dK = 2 r_M + D_M (z even),
        M_dK = 2 r_M cos(pi / (2 z)) + D_M (z odd: the balls sit in gaps half a pitch off
        the diametral line).

    ``normal_thickness_mm``: the normal arc thickness at the reference circle (default the
    zero-backlash design thickness).  Both balls lie in one transverse plane; the formula is
    that of DIN 3960 and agrees with a ball placed numerically against the helicoid flanks
    (tests/controller/shop_targets/test_over_balls.py)."""
    s_n = gear.normal_tooth_thickness_mm if normal_thickness_mm is None else normal_thickness_mm
    base, factor = _ball_terms(gear, ball_diameter_mm)
    inv_m = base + s_n / (gear.normal_module_mm * gear.teeth)
    if inv_m <= 0:
        raise KinematicsError(f"a ball of {ball_diameter_mm:g} mm does not reach the flanks (inv a_Mt <= 0)")
    alpha_m = inv_inverse(inv_m)
    return 2.0 * gear.base_radius_mm / math.cos(alpha_m) * factor + ball_diameter_mm


def thickness_from_over_balls_mm(gear: Gear, ball_diameter_mm: float, over_balls: float) -> float:
    """The normal arc thickness at the reference circle that gives ``over_balls`` (M_dK, mm):
    the exact inverse of :func:`over_balls_mm`."""
    base, factor = _ball_terms(gear, ball_diameter_mm)
    r_m = (over_balls - ball_diameter_mm) / (2.0 * factor)
    if r_m <= gear.base_radius_mm:
        raise KinematicsError(
            f"M_dK {over_balls:g} mm puts the ball centre inside the base circle {gear.base_radius_mm:.4f} mm"
        )
    return (inv(math.acos(gear.base_radius_mm / r_m)) - base) * gear.normal_module_mm * gear.teeth


def infeed_from_over_balls_mm(
    gear: Gear, ball_diameter_mm: float, measured_mm: float, target_mm: float | None = None
) -> float:
    """Radial correction dX (mm, + = out) that turns a measured M_dK into the target (default
    the zero-backlash nominal): both become normal thicknesses (exact inverse), then
    ds_n = 2 dX tan(alpha_n) (:func:`infeed_from_thickness_mm`)."""
    target = over_balls_mm(gear, ball_diameter_mm) if target_mm is None else target_mm
    return infeed_from_thickness_mm(
        gear,
        thickness_from_over_balls_mm(gear, ball_diameter_mm, measured_mm),
        thickness_from_over_balls_mm(gear, ball_diameter_mm, target),
    )

