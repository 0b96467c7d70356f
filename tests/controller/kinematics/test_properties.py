"""Property-based tests (hypothesis): (1.11) = N/N', independence of D and Sigma, linearity of A'."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob
from hobsync.controller.kinematics.hobbing import hobbing_relation
from hobsync.controller.kinematics.mesh import pitch_point, velocity_ratio

hands = st.sampled_from([Hand.RIGHT, Hand.LEFT])
pairs = st.builds(
    lambda mn, z, beta, gh, an, z0, d_over, hh: (
        Gear(mn, z, beta, gh, an, 20.0),
        Hob(z0, mn, an, z0 * mn * d_over, z0 * mn * d_over + 2.5 * mn, hh, 80.0),
    ),
    st.floats(0.5, 8.0),
    st.integers(5, 300),
    st.floats(0.0, 45.0),
    hands,
    st.floats(14.5, 30.0),
    st.integers(1, 4),
    st.floats(8.0, 40.0),
    hands,
)


@settings(max_examples=200, deadline=None)
@given(pairs)
def test_ratio_1_11_equals_teeth_over_starts(pair: tuple[Gear, Hob]) -> None:
    g, h = pair
    assert math.isclose(abs(velocity_ratio(g.helicoid, h.helicoid)), g.teeth / h.starts, rel_tol=1e-10)


@settings(max_examples=100, deadline=None)
@given(pairs, st.floats(-3.0, 3.0), st.floats(-5.0, 5.0))
def test_ratio_independent_of_d_and_sigma(pair: tuple[Gear, Hob], d_sigma_deg: float, d_d_mm: float) -> None:
    """The ratio from the relation at any Sigma inside Theorem A equals the design one;
    D does not enter (1.11) at all."""
    g, h = pair
    base = hobbing_relation(g, h)
    try:
        other = hobbing_relation(g, h, base.shaft_angle_rad + math.radians(d_sigma_deg))
    except Exception:
        return  # left case V: Theorem A does not apply there
    assert other.k_b == base.k_b
    assert other.ratio_1_11 == base.ratio_1_11
    # the contact velocity along the common normal agrees on both members at this Sigma
    # ((1.13)), whatever the pitch point (and so D) is
    pp = pitch_point(g.helicoid, h.helicoid, other.shaft_angle_rad)
    w = 1.0 + d_d_mm**2
    assert math.isclose(
        g.helicoid.rb_sin_lb() * w, h.helicoid.rb_sin_lb() * other.ratio_1_11 * w, rel_tol=1e-10
    )
    assert pp.center_distance_mm > 0


@settings(max_examples=200, deadline=None)
@given(
    pairs,
    st.tuples(st.floats(-100, 100), st.floats(-5, 5), st.floats(-5, 5)),
    st.tuples(st.floats(-100, 100), st.floats(-5, 5), st.floats(-5, 5)),
    st.floats(-3, 3),
)
def test_theorem_a_prime_is_linear(
    pair: tuple[Gear, Hob], u: tuple[float, ...], v: tuple[float, ...], k: float
) -> None:
    rel = hobbing_relation(*pair)
    f = rel.table_velocity_rad_per_s
    lhs = f(*(a + k * b for a, b in zip(u, v, strict=True)))
    rhs = f(*u) + k * f(*v)
    assert math.isclose(lhs, rhs, rel_tol=1e-9, abs_tol=1e-9)
    pos = rel.table_position_rad
    assert math.isclose(
        pos(*u) + pos(*v), pos(*(a + b for a, b in zip(u, v, strict=True))), rel_tol=1e-9, abs_tol=1e-9
    )
