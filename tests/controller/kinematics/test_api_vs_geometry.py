"""hobsync's kinematics API against the independent numerical geometry of numeric_helicoid.py.

The measurement moves the two surfaces of (1.3)/(1.6) and keeps them in contact numerically;
it never evaluates (1.11).  Here it checks, for every hand pairing at the signed shaft angle
the API chooses (docs/sign-conventions.md):
* the ratio and its sign (mesh.velocity_ratio, HobbingRelation.ratio_1_11);
* the machine coupling sign K_B = s * omega/omega' (k' = s h), the number the EGB uses;
* Theorem A' with translations (K_Y, K_Z) by the measured gap under the API's velocities;
* independence of the ratio from D;
* the Sec. 5 wrong-shaft-angle thickness (shop.generated_thickness) against the measured one.
"""

import math

import numpy as np
import pytest

from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob
from hobsync.controller.kinematics.hobbing import hobbing_relation
from hobsync.controller.kinematics.shop import design_center_distance_mm, generated_thickness
from tests.helpers.numeric_helicoid import (
    ContactTracker,
    Motion,
    _pair,
    measure_ratio,
    measure_thickness_change,
)

CASES = [(gh, hh) for gh in ("right", "left", None) for hh in ("right", "left")]


def pair(gh: str | None, hh: str) -> tuple[Gear, Hob]:
    g = Gear(2.0, 30, 20.0 if gh else 0.0, Hand(gh or "right"), 20.0, 20.0)
    return g, Hob(1, 2.0, 20.0, 50.0, 55.0, Hand(hh), 80.0)


@pytest.mark.parametrize(("gh", "hh"), CASES)
def test_ratio_and_machine_sign_measured_from_the_surfaces(gh: str | None, hh: str) -> None:
    g, h = pair(gh, hh)
    rel = hobbing_relation(g, h)
    c = g.c_mm_per_rad if not g.is_spur else math.inf
    d = rel.pitch.center_distance_mm
    measured = measure_ratio(g.base_radius_mm, c, h.base_radius_mm, h.c_mm_per_rad, rel.shaft_angle_rad, d)
    assert measured == pytest.approx(rel.ratio_1_11, rel=1e-9)  # omega'/omega with its sign
    # machine: dC/dB = omega / (s omega') with k' = s h
    assert float(rel.k_b) == pytest.approx(1.0 / (rel.axis_sign * measured), rel=1e-9)
    # D does not enter: the same ratio 3 mm further out and 1 mm further in
    for dd in (3.0, -1.0):
        other = measure_ratio(
            g.base_radius_mm, c, h.base_radius_mm, h.c_mm_per_rad, rel.shaft_angle_rad, d + dd
        )
        assert other == pytest.approx(measured, rel=1e-9)


@pytest.mark.parametrize(("gh", "hh"), CASES[:4])
@pytest.mark.parametrize("sigma_error_deg", [0.5, 2.0])
def test_wrong_shaft_angle_thickness_matches_the_geometry(gh: str, hh: str, sigma_error_deg: float) -> None:
    g, h = pair(gh, hh)
    rel = hobbing_relation(g, h)
    sigma, d = rel.shaft_angle_rad, design_center_distance_mm(g, h)
    sigma_bar = sigma + math.copysign(math.radians(sigma_error_deg), sigma)
    predicted = (
        generated_thickness(g, h, sigma_bar, d).angular_thickness_rad
        - generated_thickness(g, h, sigma, d).angular_thickness_rad
    )
    measured = measure_thickness_change(
        g.base_radius_mm, g.c_mm_per_rad, h.base_radius_mm, h.c_mm_per_rad, sigma, d, sigma_bar, d
    )
    assert predicted < 0
    assert predicted == pytest.approx(measured, rel=1e-6, abs=1e-12)


def test_sign_is_not_assumed_a_wrong_machine_sign_fails() -> None:
    g, h = pair("right", "right")
    rel = hobbing_relation(g, h)
    measured = measure_ratio(
        g.base_radius_mm,
        g.c_mm_per_rad,
        h.base_radius_mm,
        h.c_mm_per_rad,
        rel.shaft_angle_rad,
        rel.pitch.center_distance_mm,
    )
    assert not np.isclose(-float(rel.k_b), 1.0 / (rel.axis_sign * measured))


def machine_path_gaps(gh: str | None, hh: str, kz_factor: float = 1.0) -> list[float]:
    """Move the machine axes (B, y, z) and C by the API's position form; map to the paper's
    motions (theta = C, u = -z, theta' = s B, u' = s y) and return the measured gaps."""
    g, h = pair(gh, hh)
    rel = hobbing_relation(g, h)
    c = g.c_mm_per_rad if not g.is_spur else math.inf
    hp = _pair(
        g.base_radius_mm,
        c,
        h.base_radius_mm,
        h.c_mm_per_rad,
        rel.shaft_angle_rad,
        rel.pitch.center_distance_mm,
    )
    tracker = ContactTracker(hp)
    th2_0 = tracker.initial.motion.theta2_rad
    s = rel.axis_sign
    gaps = []
    for k in range(1, 121):
        b, y, z = 4 * math.pi * k / 120, 30.0 * k / 120, -40.0 * k / 120
        cc = float(rel.k_b) * b + rel.k_y_rad_per_mm * y + kz_factor * rel.k_z_rad_per_mm * z
        gaps.append(tracker.gap_mm(Motion(theta_rad=cc, u_mm=-z, theta2_rad=th2_0 + s * b, u2_mm=s * y)))
    return gaps


@pytest.mark.parametrize(("gh", "hh"), CASES)
def test_machine_axes_keep_contact_with_feed_and_shift(gh: str | None, hh: str) -> None:
    """Theorem A' on the machine axes: two hob turns, 30 mm shift, 40 mm feed, contact kept."""
    assert max(abs(x) for x in machine_path_gaps(gh, hh)) < 1e-9


def test_a_wrong_differential_sign_opens_the_gap() -> None:
    assert max(abs(x) for x in machine_path_gaps("right", "right", kz_factor=-1.0)) > 1e-3
