"""M_dK over two balls (kinematics.shop.over_balls_mm and its inverse, the infeed from a
measured M_dK): a hand computation, and a ball placed numerically against the flanks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hobsync.controller.errors import KinematicsError
from hobsync.controller.kinematics.helicoid import Gear, Hand
from hobsync.controller.kinematics.shop import (
    infeed_from_over_balls_mm,
    infeed_from_span_mm,
    over_balls_mm,
    thickness_from_over_balls_mm,
)

ALPHA = math.radians(20.0)


def _gear(z: int, beta_deg: float = 0.0, x: float = 0.0) -> Gear:
    return Gear(2.0, z, beta_deg, Hand("right"), 20.0, 10.0, x, None, None)


def _inv(a: float) -> float:
    return math.tan(a) - a


def test_hand_spur_m2_z30_ball_3_5() -> None:
    """By hand: inv a_M = inv 20 deg + s_n/(m z) + D/(m z cos a) - pi/z
    = 0.0149044 + 0.0523599 + 0.0620770 - 0.1047198 = 0.0246215, a_M = 23.48834 deg;
    r_b = 30 cos 20 deg = 28.190779; r_M = r_b / cos a_M = 30.737664; M = 2 r_M + D = 64.975328."""
    g = _gear(30)
    assert _inv(ALPHA) == pytest.approx(0.0149044, abs=1e-7)
    assert 3.5 / (60 * math.cos(ALPHA)) == pytest.approx(0.0620770, abs=1e-7)
    a_m = math.radians(23.48834)
    assert _inv(a_m) == pytest.approx(0.0246215, abs=1e-7)
    assert over_balls_mm(g, 3.5) == pytest.approx(2 * 28.190779 / math.cos(a_m) + 3.5, abs=2e-5)
    assert over_balls_mm(g, 3.5) == pytest.approx(64.975328, abs=1e-6)


def _ball_centre_radius(mn: float, z: int, beta_deg: float, sn: float, d_ball: float) -> float:
    """Independent of the formula: the flank as an involute helicoid (polar angle at radius r
    and axial w: s_t/(2 r_p) + inv a_t - inv a(r) + w tan(beta)/r_p), a ball centred on the
    space's centre line in the plane w = 0; its radius where the least distance to the flank
    (grid search with zoom) is D/2, by bisection."""
    b = math.radians(beta_deg)
    at = math.atan(math.tan(ALPHA) / math.cos(b))
    rp = mn * z / (2 * math.cos(b))
    rb = rp * math.cos(at)
    half = sn / math.cos(b) / (2 * rp) + _inv(at)

    def dist(rc: float) -> float:
        c = np.array([rc * math.cos(math.pi / z), rc * math.sin(math.pi / z), 0.0])
        rlo, rhi, wlo, whi = rb * (1 + 1e-9), rp + 2 * mn, -3 * mn, 3 * mn
        d = np.zeros(1)
        for _ in range(30):
            r, w = np.meshgrid(np.linspace(rlo, rhi, 41), np.linspace(wlo, whi, 41), indexing="ij")
            a = np.arccos(rb / r)
            th = half - (np.tan(a) - a) + w * math.tan(b) / rp
            d = np.linalg.norm(np.stack([r * np.cos(th), r * np.sin(th), w], axis=-1) - c, axis=-1)
            i, j = np.unravel_index(np.argmin(d), d.shape)
            dr, dw = (rhi - rlo) / 8, (whi - wlo) / 8
            rlo, rhi = max(rb * (1 + 1e-9), r[i, j] - dr), r[i, j] + dr
            wlo, whi = w[i, j] - dw, w[i, j] + dw
        return float(d.min())

    lo, hi = rb, rp + 3 * mn
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if dist(mid) < d_ball / 2 else (lo, mid)
    return (lo + hi) / 2


CASES = [(30, 0.0, 0.0), (31, 0.0, 0.0), (30, 15.0, 0.3), (31, 15.0, 0.0)]  #: even, odd; spur, helical


@pytest.mark.parametrize(("z", "beta", "x"), CASES)
def test_against_a_numerical_ball(z: int, beta: float, x: float) -> None:
    g = _gear(z, beta, x)
    d_ball = 3.5
    rc = _ball_centre_radius(2.0, z, beta, g.normal_tooth_thickness_mm, d_ball)
    across = 1.0 if z % 2 == 0 else math.cos(math.pi / (2 * z))  # odd: the gaps are half a pitch off
    assert over_balls_mm(g, d_ball) == pytest.approx(2 * rc * across + d_ball, abs=1e-7)


def test_inverse_and_infeed() -> None:
    g = _gear(31, 15.0)
    s0 = g.normal_tooth_thickness_mm
    for ds in (-0.1, -0.02, 0.0, 0.05):
        m = over_balls_mm(g, 3.5, s0 + ds)
        assert thickness_from_over_balls_mm(g, 3.5, m) == pytest.approx(s0 + ds, abs=1e-10)
    # a part 0.04 mm too thick (normal thickness) asks dX = -0.04 / (2 tan 20 deg) = -0.054950 mm
    thick = over_balls_mm(g, 3.5, s0 + 0.04)
    dx = infeed_from_over_balls_mm(g, 3.5, thick)
    assert dx == pytest.approx(-0.04 / (2 * math.tan(ALPHA)), abs=1e-10)
    assert dx == pytest.approx(-0.054950, abs=1e-6)
    # the same thickness error by span gives the same dX (both are thickness, two methods)
    k = g.span_teeth()
    assert infeed_from_span_mm(g, g.span_mm(k, s0 + 0.04)) == pytest.approx(dx, abs=1e-10)


def test_refused() -> None:
    g = _gear(30)
    with pytest.raises(KinematicsError, match="ball"):
        over_balls_mm(g, 0.0)
    with pytest.raises(KinematicsError, match="base circle"):
        thickness_from_over_balls_mm(g, 3.5, 40.0)
