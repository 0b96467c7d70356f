"""Theorem A' on the machine axes: the sign table of docs/sign-conventions.md, the
velocity and position forms, climb/conventional."""

import math
from fractions import Fraction

import pytest

from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob
from hobsync.controller.kinematics.hobbing import (
    FeedDirection,
    Method,
    hob_rotation_sign,
    hobbing_relation,
    swivel_from_shaft_angle,
)

B = 20.0  #: helix angle of the helical test gears, deg


def gear(hand: str | None) -> Gear:
    if hand is None:
        return Gear(2.0, 30, 0.0, Hand.RIGHT, 20.0, 20.0)
    return Gear(2.0, 30, B, Hand(hand), 20.0, 20.0)


def hob(hand: str) -> Hob:
    return Hob(1, 2.0, 20.0, 50.0, 55.0, Hand(hand), 80.0)


GAMMA = math.degrees(math.asin(2.0 / 50.0))

# (gear hand, hob hand) -> (sign of K_B, swivel A in deg, sign of K_Z)  -- the docs table
TABLE = {
    ("right", "right"): (-1, GAMMA - B, -1),
    ("right", "left"): (+1, -GAMMA - B, -1),
    ("left", "right"): (-1, GAMMA + B, +1),
    ("left", "left"): (+1, -GAMMA + B, +1),
    (None, "right"): (-1, GAMMA, 0),
    (None, "left"): (+1, -GAMMA, 0),
}


@pytest.mark.parametrize(("hands", "expected"), TABLE.items())
def test_sign_table(hands: tuple[str | None, str], expected: tuple[int, float, int]) -> None:
    g, h = gear(hands[0]), hob(hands[1])
    rel = hobbing_relation(g, h)
    kb_sign, swivel_deg, kz_sign = expected
    assert rel.k_b == Fraction(kb_sign, 30)
    assert math.degrees(rel.swivel_angle_rad) == pytest.approx(swivel_deg, abs=1e-9)
    assert (rel.k_z_rad_per_mm > 0) - (rel.k_z_rad_per_mm < 0) == kz_sign
    # magnitudes of the helical differential and the shift term (anchors.md, practice formulas)
    assert abs(rel.k_z_rad_per_mm) == pytest.approx(
        2 * math.sin(math.radians(B if hands[0] else 0)) / (2.0 * 30)
    )
    assert rel.k_y_rad_per_mm == pytest.approx(2 * math.cos(math.radians(GAMMA)) / (2.0 * 30), rel=1e-12)


def test_swivel_mapping_keeps_hob_axis_in_front() -> None:
    for sigma_deg in (72.3, 92.3, 87.7, -67.7, -72.3):
        a, s = swivel_from_shaft_angle(math.radians(sigma_deg))
        # k' = s h with h = (0, cos A, sin A) and k' = (0, -sin S, cos S)
        sig = math.radians(sigma_deg)
        assert s * math.cos(a) == pytest.approx(-math.sin(sig), abs=1e-12)
        assert s * math.sin(a) == pytest.approx(math.cos(sig), abs=1e-12)
        assert -math.pi / 2 < a <= math.pi / 2


def test_velocity_and_position_forms_agree_and_are_linear() -> None:
    rel = hobbing_relation(gear("right"), hob("right"))
    wb, vy, vz, t = 31.4, 0.2, -0.05, 7.5
    v = rel.table_velocity_rad_per_s(wb, vy, vz)
    p = rel.table_position_rad(wb * t, vy * t, vz * t)
    assert p == pytest.approx(v * t, rel=1e-12)
    # (1.20)-(1.21) on the machine axes: dC/dt = K_B (dB/dt - dy/dt / C') - dz/dt / C
    g, h = gear("right"), hob("right")
    expected = float(rel.k_b) * (wb - vy / h.c_mm_per_rad) - vz / g.c_mm_per_rad
    assert v == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("method", "feed", "sign"),
    [
        (Method.CLIMB, FeedDirection.DOWN, +1),
        (Method.CLIMB, FeedDirection.UP, -1),
        (Method.CONVENTIONAL, FeedDirection.DOWN, -1),
        (Method.CONVENTIONAL, FeedDirection.UP, +1),
    ],
)
def test_climb_and_conventional(method: Method, feed: FeedDirection, sign: int) -> None:
    assert hob_rotation_sign(method, feed) == sign
    # the hob's teeth at the cutting point (its -X side) move along +Z for dB/dt > 0:
    # velocity = omega h x (-R X); climb = against the feed
    a = math.radians(-17.7)
    h = (0.0, math.cos(a), math.sin(a))
    r = (-1.0, 0.0, 0.0)
    vz = sign * (h[0] * r[1] - h[1] * r[0])  # z component of (sign*h) x r
    assert (vz * feed.sign < 0) == (method is Method.CLIMB)
