"""Sec. 5 shop calculations."""

import math

import pytest

from hobsync.controller.errors import KinematicsError
from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob
from hobsync.controller.kinematics.hobbing import design_shaft_angle
from hobsync.controller.kinematics.shop import (
    backlash_gear_rad,
    backlash_tool_rad,
    design_center_distance_mm,
    distance_for_thickness_mm,
    generated_thickness,
    infeed_from_span_mm,
    infeed_from_thickness_mm,
    resharpened_hob,
    thickness_change_mm,
)

GEAR = Gear(2.0, 30, 20.0, Hand.RIGHT, 20.0, 20.0, profile_shift=0.3)
HOB = Hob(1, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)


def test_design_setting_gives_design_thickness() -> None:
    # textbook: s_n = m_n (pi/2 + 2 x tan(alpha_n)) at D = r + r0 + x m_n
    t = generated_thickness(GEAR, HOB, design_shaft_angle(GEAR, HOB), design_center_distance_mm(GEAR, HOB))
    assert t.normal_thickness_mm == pytest.approx(
        2.0 * (math.pi / 2 + 0.6 * math.tan(math.radians(20))), rel=1e-12
    )


def test_backlash_5_28_and_5_29_are_the_same_backlash() -> None:
    dd = 0.05
    bg, bt = backlash_gear_rad(GEAR, HOB, dd), backlash_tool_rad(GEAR, HOB, dd)
    # same arc on the common normal: rotation x R_b sin(lb) agrees on both members ((1.13))
    assert bg * GEAR.helicoid.rb_sin_lb() == pytest.approx(abs(bt * HOB.helicoid.rb_sin_lb()), rel=1e-12)
    # as a normal thickness: 2 dD tan(alpha_n) (the textbook profile-shift relation)
    assert thickness_change_mm(GEAR, bg) == pytest.approx(2 * dd * math.tan(math.radians(20)), rel=1e-12)


def test_infeed_from_span_and_thickness_close_the_loop() -> None:
    k = GEAR.span_teeth()
    target = GEAR.span_mm(k)
    too_thick = GEAR.normal_tooth_thickness_mm + 0.04
    dx = infeed_from_span_mm(GEAR, GEAR.span_mm(k, too_thick), target)
    assert dx == pytest.approx(infeed_from_thickness_mm(GEAR, too_thick), rel=1e-12)
    assert dx < 0  # too thick: infeed deeper
    # applying dX to the generated thickness gives back the target
    sigma = design_shaft_angle(GEAR, HOB)
    d0 = design_center_distance_mm(GEAR, HOB) + 0.04 / (2 * math.tan(math.radians(20)))
    after = generated_thickness(GEAR, HOB, sigma, d0 + dx)
    assert after.normal_thickness_mm == pytest.approx(GEAR.normal_tooth_thickness_mm, abs=1e-12)


def test_wrong_shaft_angle_changes_thickness_not_ratio() -> None:
    sigma = design_shaft_angle(GEAR, HOB)
    d = design_center_distance_mm(GEAR, HOB)
    t0 = generated_thickness(GEAR, HOB, sigma, d).normal_thickness_mm
    changes = [
        generated_thickness(GEAR, HOB, sigma + math.radians(e), d).normal_thickness_mm - t0
        for e in (-1, 0.5, 1, 2)
    ]
    # even in the error to first order (a second-order effect about the design angle)
    assert all(c < 0 for c in changes)
    assert abs(changes[2]) > abs(changes[1]) and abs(changes[3]) > 3 * abs(changes[2])
    # the procedure is consistent: the D that restores the thickness at the wrong angle
    d_fix = distance_for_thickness_mm(GEAR, HOB, sigma + math.radians(1))
    assert generated_thickness(
        GEAR, HOB, sigma + math.radians(1), d_fix
    ).normal_thickness_mm == pytest.approx(t0, abs=1e-12)


def test_resharpened_hob() -> None:
    r = resharpened_hob(GEAR, HOB, 54.0)
    assert r.new_pitch_diameter_mm == pytest.approx(49.0)
    assert r.lead_angle_rad > r.old_lead_angle_rad  # same lead, smaller radius
    assert math.tan(r.lead_angle_rad) * 24.5 == pytest.approx(abs(HOB.c_mm_per_rad), rel=1e-12)
    assert r.ratio_unchanged
    assert abs(math.degrees(r.recommended_shaft_angle_rad - design_shaft_angle(GEAR, HOB))) == pytest.approx(
        math.degrees(r.lead_angle_rad - r.old_lead_angle_rad), rel=1e-9
    )
    # leaving Sigma alone costs only a tiny thickness error (Sec. 5's answer to the shop)
    assert abs(r.unchanged_sigma_thickness_error_mm) < 1e-3
    assert r.recommended_center_distance_mm < design_center_distance_mm(GEAR, HOB)
    with pytest.raises(KinematicsError):
        resharpened_hob(GEAR, HOB, 60.0)
