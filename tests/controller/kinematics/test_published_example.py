"""Hand-checked values from a published gear-data example.

KHK Gear Technical Reference (Kohara Gear Industry), "Calculation of gear dimensions",
Table 4.4 "The calculation example of helical gears in the normal system":
m_n = 3 mm, alpha_n = 20 deg, beta = 30 deg, z = 12 and 60.  Published results:
alpha_t = 22.79588 deg, d = 41.569 / 207.846 mm, d_b = 38.322 / 191.611 mm.
"""

import math

import pytest

from hobsync.controller.kinematics.helicoid import Gear, Hand, inv, inv_inverse


@pytest.mark.parametrize(("z", "d", "db"), [(12, 41.569, 38.322), (60, 207.846, 191.611)])
def test_khk_helical_normal_system(z: int, d: float, db: float) -> None:
    g = Gear(3.0, z, 30.0, Hand.RIGHT, 20.0, 20.0)
    assert math.degrees(g.transverse_pressure_angle_rad) == pytest.approx(22.79588, abs=5e-6)
    assert 2 * g.pitch_radius_mm == pytest.approx(d, abs=5e-4)
    assert 2 * g.base_radius_mm == pytest.approx(db, abs=5e-4)


def test_normal_base_pitch_is_pi_mn_cos_alpha_n() -> None:
    # (5.3): d = (2 pi / N) C cos(lambda_b) must equal the textbook p_bn = pi m_n cos(alpha_n)
    g = Gear(3.0, 12, 30.0, Hand.RIGHT, 20.0, 20.0)
    assert g.normal_base_pitch_mm == pytest.approx(math.pi * 3.0 * math.cos(math.radians(20)), rel=1e-13)


def test_helix_quantities_from_first_principles() -> None:
    g = Gear(3.0, 12, 30.0, Hand.LEFT, 20.0, 20.0)
    # lead = pi d / tan(beta); C negative for a left hand
    assert g.lead_mm == pytest.approx(math.pi * 41.5692194 / math.tan(math.radians(30)), rel=1e-8)
    assert g.c_mm_per_rad < 0
    # tan(beta_b) = tan(beta) cos(alpha_t)
    bb = math.atan(math.tan(math.radians(30)) * math.cos(g.transverse_pressure_angle_rad))
    assert g.helicoid.base_helix_angle_rad == pytest.approx(bb, rel=1e-13)
    assert math.degrees(g.pitch_lead_angle_rad) == pytest.approx(-60.0)


def test_involute_function_and_inverse() -> None:
    assert inv(math.radians(20)) == pytest.approx(
        0.014904383867336446, rel=1e-14
    )  # inv 20 deg, tables: 0.014904
    for a in (0.01, 0.2, 0.5, 1.2):
        assert inv_inverse(inv(a)) == pytest.approx(a, rel=1e-12)


def test_span_standard_spur() -> None:
    # W_k = m cos(a) [pi (k - 0.5) + z inv(a)] (x = 0); m=3, z=24, k=3 from the formula by hand:
    g = Gear(3.0, 24, 0.0, Hand.RIGHT, 20.0, 20.0)
    hand = 3 * math.cos(math.radians(20)) * (math.pi * 2.5 + 24 * 0.014904383867336446)
    assert g.span_teeth() == 3
    assert g.span_mm(3) == pytest.approx(hand, rel=1e-12)
