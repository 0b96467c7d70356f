"""Theorem A: contact case, ratio (1.11) = N/N' (5.2), common normal, pitch point."""

import math

import pytest

from hobsync.controller.errors import KinematicsError
from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob, InvoluteHelicoid
from hobsync.controller.kinematics.hobbing import check_base_pitch, design_shaft_angle, hobbing_relation
from hobsync.controller.kinematics.mesh import (
    ContactCase,
    common_normals,
    contact_case,
    contact_ratio,
    contact_velocity,
    pitch_point,
    rack_velocity,
    tool_frame,
    velocity_ratio,
)

GEARS = [
    Gear(2.0, 30, 20.0, Hand.RIGHT, 20.0, 20.0),
    Gear(2.0, 30, 20.0, Hand.LEFT, 20.0, 20.0),
    Gear(2.0, 30, 0.0, Hand.RIGHT, 20.0, 20.0),
    Gear(3.0, 37, 15.0, Hand.RIGHT, 20.0, 30.0, 0.3),
]
HOBS = [Hob(1, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0), Hob(2, 2.0, 20.0, 60.0, 65.0, Hand.LEFT, 100.0)]


def d2r(x: float) -> float:
    return math.radians(x)


def test_table_one_cases() -> None:
    assert contact_case(d2r(70), d2r(20), d2r(95)) is ContactCase.I
    assert contact_case(d2r(70), d2r(20), d2r(90)) is ContactCase.III
    assert contact_case(d2r(70), d2r(20), d2r(60)) is ContactCase.V
    assert contact_case(d2r(70), d2r(20), d2r(50)) is ContactCase.IV
    assert contact_case(d2r(70), d2r(20), d2r(30)) is ContactCase.II
    assert contact_case(d2r(20), d2r(20), 0.0) is ContactCase.VI
    # hands do not matter for the cones, a negative (mirrored) Sigma neither
    assert contact_case(d2r(-70), d2r(20), d2r(-60)) is ContactCase.V
    assert (
        ContactCase.V.theorem == "A" and ContactCase.III.contact == "line" and ContactCase.I.contact == "none"
    )


@pytest.mark.parametrize("gear", GEARS[:3])
@pytest.mark.parametrize("hob", HOBS)
def test_ratio_equals_teeth_over_starts(gear: Gear, hob: Hob) -> None:
    r = velocity_ratio(gear.helicoid, hob.helicoid)
    assert abs(r) == pytest.approx(gear.teeth / hob.starts, rel=1e-12)
    # sign of (1.11): the sign of C C' (spur counts as right-hand)
    assert (r > 0) == (gear.hand_sign == hob.hand.sign)


def test_base_pitch_mismatch_rejected_with_both_numbers() -> None:
    gear = Gear(2.5, 30, 20.0, Hand.RIGHT, 20.0, 20.0)
    with pytest.raises(
        KinematicsError, match=r"normal base pitches differ: gear 7\.38\d+ mm, hob 5\.90\d+ mm"
    ):
        check_base_pitch(gear, HOBS[0])
    with pytest.raises(KinematicsError, match="N/N'"):
        hobbing_relation(Gear(2.0, 30, 20.0, Hand.RIGHT, 25.0, 20.0), HOBS[0])


@pytest.mark.parametrize("gear", GEARS)
@pytest.mark.parametrize("hob", HOBS[:1])
def test_pitch_point_is_design_pitch(gear: Gear, hob: Hob) -> None:
    """At Sigma = lambda_p + lambda_p' (5.17), (3.9)-(3.10) and (5.13)-(5.15) give back the
    design pitch radii, the transverse pressure angles and both lead angles."""
    sigma = design_shaft_angle(gear, hob)
    pp = pitch_point(gear.helicoid, hob.helicoid, sigma)
    assert pp.pitch_radius_mm == pytest.approx(gear.pitch_radius_mm, rel=1e-12)
    assert pp.pitch_radius_tool_mm == pytest.approx(hob.pitch_radius_mm, rel=1e-12)
    assert abs(pp.phi1_rad) == pytest.approx(gear.transverse_pressure_angle_rad, rel=1e-12)
    assert abs(pp.phi1_tool_rad) == pytest.approx(hob.transverse_pressure_angle_rad, rel=1e-12)
    assert pp.pitch_lead_angle_rad + pp.pitch_lead_angle_tool_rad == pytest.approx(sigma, abs=1e-12)  # (5.17)
    assert pp.center_distance_mm == pytest.approx(gear.pitch_radius_mm + hob.pitch_radius_mm, rel=1e-12)


def test_common_normal_lies_on_both_cones() -> None:
    gear, hob = GEARS[0], HOBS[0]
    sigma = design_shaft_angle(gear, hob)
    for cn in common_normals(gear.helicoid, hob.helicoid, sigma):
        n = cn.n
        _, _, k2 = tool_frame(sigma)
        assert math.fsum(x * x for x in n) == pytest.approx(1.0)
        assert n[2] == pytest.approx(math.cos(gear.helicoid.base_lead_angle_rad))  # (2.10)
        assert sum(a * b for a, b in zip(n, k2, strict=True)) == pytest.approx(
            math.cos(hob.helicoid.base_lead_angle_rad)
        )  # (3.9)
        # and n equals the tool's (3.1) normal built in the tool frame
        i2, j2, _ = tool_frame(sigma)
        lb2 = hob.helicoid.base_lead_angle_rad
        n_tool = [
            i2[k] * math.sin(cn.phi1_tool_rad) * math.sin(lb2)
            + j2[k] * math.cos(cn.phi1_tool_rad) * math.sin(lb2)
            + k2[k] * math.cos(lb2)
            for k in range(3)
        ]
        assert n_tool == pytest.approx(list(n), abs=1e-12)
    p_plus, p_minus = common_normals(gear.helicoid, hob.helicoid, sigma)
    assert p_plus.phi1_rad == -p_minus.phi1_rad and p_plus.phi1_tool_rad < 0 < p_minus.phi1_tool_rad


def test_contact_velocity_both_sides_equal() -> None:
    # (1.13): v_n = C omega cos lb = C' omega' cos lb'
    gear, hob = GEARS[0], HOBS[0]
    w = 3.0
    w2 = velocity_ratio(gear.helicoid, hob.helicoid) * w
    assert contact_velocity(gear.helicoid, w) == pytest.approx(contact_velocity(hob.helicoid, w2), rel=1e-12)
    c, lb = gear.c_mm_per_rad, gear.helicoid.base_lead_angle_rad
    assert contact_velocity(gear.helicoid, w) == pytest.approx(c * w * math.cos(lb), rel=1e-12)


def test_theorem_e_rack() -> None:
    """The rack's tangential speed omega R_p, projected on the flank normal, is v_n."""
    gear = GEARS[0]
    sigma = design_shaft_angle(gear, HOBS[0])
    pp = pitch_point(gear.helicoid, HOBS[0].helicoid, sigma)
    v_t, v_n = rack_velocity(gear.helicoid, 2.0, pp.pitch_radius_mm)
    assert abs(v_t * pp.n[1]) == pytest.approx(abs(v_n), rel=1e-12)  # n . j = -cos(phi1) sin(lb)


def test_contact_ratio_grows_with_tips_and_is_limited_by_face() -> None:
    gear, hob = GEARS[0], HOBS[0]
    g, t = gear.helicoid, hob.helicoid
    sigma = design_shaft_angle(gear, hob)
    base = dict(
        work_tip_radius_mm=gear.tip_radius_mm, tool_tip_radius_mm=hob.tip_radius_mm, tool_length_mm=80.0
    )
    wide = contact_ratio(g, t, sigma, 30, work_face_width_mm=100.0, **base)
    narrow = contact_ratio(g, t, sigma, 30, work_face_width_mm=1.0, **base)
    taller = contact_ratio(
        g, t, sigma, 30, work_face_width_mm=100.0, **{**base, "work_tip_radius_mm": gear.tip_radius_mm + 1}
    )
    assert 1.0 < wide < taller and narrow < wide
    assert (
        contact_ratio(
            g, t, sigma, 30, work_face_width_mm=100.0, **{**base, "work_tip_radius_mm": g.base_radius_mm}
        )
        == 0.0
    )


def test_impossible_contact_raises() -> None:
    with pytest.raises(KinematicsError, match="Table I case I"):
        hobbing_relation(GEARS[0], HOBS[0], shaft_angle_rad=d2r(179))
    with pytest.raises(KinematicsError):
        InvoluteHelicoid(-1.0, 3.0)
