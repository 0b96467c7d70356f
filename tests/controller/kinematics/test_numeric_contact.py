"""Numerical contact of two involute helicoids against Theorems A, A', D of Poritsky & Dudley (1948).

The helicoids are built from (1.3) and (1.6) in the frames of (1.4) (numeric_helicoid.py); contact,
ratio, signs and the contact path are MEASURED there.  The paper's formulas are typed in this file
and marked "FORMULA UNDER TEST"; the measurement never uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers.numeric_helicoid import (
    Contact,
    ContactTracker,
    Helicoid,
    HelicoidPair,
    Motion,
    NumericalError,
    distance_to_axes_mm,
    find_contacts,
    gap,
    helical_gear,
    involute_hob,
    measure_ratio,
    measure_ratio_run,
    pitch_setting,
    select_contact,
    tangent_point_offsets_mm,
)

#: Contact must hold to this signed normal gap (the requirement on the kinematics core).
GAP_TOL_MM = 1e-9
RATIO_REL_TOL = 1e-10


# ---------------------------------------------------------------------------------------------
# FORMULAS UNDER TEST (typed from the paper; never used by the measurement)
# ---------------------------------------------------------------------------------------------


def lead_angle_rad(h: Helicoid) -> float:
    """(1.12) tan lambda_b = C / R_b; +-pi/2 in the spur limit C = +-inf."""
    c = h.lead_mm_per_rad
    return math.atan(c / h.base_radius_mm) if math.isfinite(c) else math.copysign(math.pi / 2.0, c)


def ratio_1_11(pair: HelicoidPair) -> float:
    """FORMULA UNDER TEST (1.11), second form: omega'/omega = R_b sin lb / (R_b' sin lb').

    The second form stays accurate in the spur limit (C -> inf); the first form C cos lb /
    (C' cos lb') is checked against it in test_both_forms_of_1_11_agree."""
    g, t = pair.gear, pair.tool
    return g.base_radius_mm * math.sin(lead_angle_rad(g)) / (t.base_radius_mm * math.sin(lead_angle_rad(t)))


def ratio_1_11_first_form(pair: HelicoidPair) -> float:
    """FORMULA UNDER TEST (1.11), first form: omega'/omega = C cos lb / (C' cos lb')."""
    g, t = pair.gear, pair.tool
    return (g.lead_mm_per_rad * math.cos(lead_angle_rad(g))) / (
        t.lead_mm_per_rad * math.cos(lead_angle_rad(t))
    )


def normal_speed_4_5(h: Helicoid, omega_rad_s: float) -> float:
    """FORMULA UNDER TEST (1.13) with the sign of (4.5): the contact point moves along n (2.8) at
    v = -C omega cos lb (= -R_b omega sin lb, the form usable in the spur limit); |v| = v_n."""
    return -h.base_radius_mm * omega_rad_s * math.sin(lead_angle_rad(h))


def cones_intersect(pair: HelicoidPair, family: int) -> bool:
    """FORMULA UNDER TEST (1.9)-(1.10), read as the cone condition of Sec. 3 (Fig. 4): the normal
    cones of semi-angles |lb| about k and |lb'| about +k' (family +1) or -k' (family -1) meet in
    two lines iff ||lb| - |lb'|| < angle(k, +-k') < |lb| + |lb'|."""
    a, b = abs(lead_angle_rad(pair.gear)), abs(lead_angle_rad(pair.tool))
    axis_angle = pair.shaft_angle_rad if family > 0 else math.pi - pair.shaft_angle_rad
    return abs(a - b) < axis_angle < a + b


def cone_margin_rad(pair: HelicoidPair) -> float:
    """Distance of the shaft angle from the nearest cone tangency (both families)."""
    a, b = abs(lead_angle_rad(pair.gear)), abs(lead_angle_rad(pair.tool))
    edges = (abs(a - b), a + b)
    angles = (pair.shaft_angle_rad, math.pi - pair.shaft_angle_rad)
    return min(abs(x - e) for x in angles for e in edges)


def pitch_offset_5_22(pair: HelicoidPair, phi1p_rad: float, delta_d_mm: float) -> float:
    """FORMULA UNDER TEST (5.22): z-displacement of a contact line l when D exceeds the pitch-point
    distance by delta_d: dz = delta_D cot phi1' / sin Sigma."""
    return delta_d_mm / math.tan(phi1p_rad) / math.sin(pair.shaft_angle_rad)


def phi1p_3_10(pair: HelicoidPair, phi1_rad: float) -> float:
    """FORMULA UNDER TEST (3.10), first two lines: phi1' from phi1."""
    lb, lb2, s = lead_angle_rad(pair.gear), lead_angle_rad(pair.tool), pair.shaft_angle_rad
    sin_p = -math.sin(phi1_rad) * math.sin(lb) / math.sin(lb2)
    cos_p = (-math.cos(phi1_rad) * math.sin(lb) * math.cos(s) + math.cos(lb) * math.sin(s)) / math.sin(lb2)
    return math.atan2(sin_p, cos_p)


# ---------------------------------------------------------------------------------------------
# Cases
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    name: str
    pair: HelicoidPair
    families: tuple[int, ...]  # families expected to have contact


def _hobbing(name: str, gear_hand: int, hob_hand: int, helix_deg: float = 20.0, **kw: float) -> Case:
    gear = helical_gear(3.0, 40, helix_deg, gear_hand)
    hob = involute_hob(3.0, 1, 3.0, hob_hand)
    pair = pitch_setting(gear, hob)
    sigma = pair.shaft_angle_rad + math.radians(kw.get("dsigma_deg", 0.0))
    pair = HelicoidPair(pair.gear, pair.tool, sigma, pair.center_distance_mm + kw.get("dd_mm", 0.0))
    # with a gear-like lb (~70 deg) against a hob-like lb' (~20 deg) only one family can exist: the
    # paper's (+1) for a right-hand gear, where Sigma = lambda_p + lambda_p' is in (0, pi); the other
    # for a left-hand gear, where the textbook setting is pi + lambda_p + lambda_p'
    # a spur gear is its own mirror image (z -> -z): both families exist
    return Case(name, pair, (gear_hand,) if helix_deg else (1, -1))


CASES = [
    # helical gear (m 3, 40 teeth, helix 20 deg) against a 1-start hob (lead angle 3 deg), pitch setting
    _hobbing("gear R / hob R, pitch", 1, 1),
    _hobbing("gear R / hob L, pitch", 1, -1),
    _hobbing("gear L / hob R, pitch", -1, 1),
    _hobbing("gear L / hob L, pitch", -1, -1),
    # the same away from the pitch-point shaft angle and distance
    _hobbing("gear R / hob R, Sigma+6deg D+7mm", 1, 1, dsigma_deg=6.0, dd_mm=7.0),
    _hobbing("gear R / hob L, Sigma-4deg D-3mm", 1, -1, dsigma_deg=-4.0, dd_mm=-3.0),
    _hobbing("gear L / hob L, Sigma+5deg", -1, -1, dsigma_deg=5.0),
    # spur limit: C = inf and C very large
    _hobbing("spur C=inf / hob R", 1, 1, helix_deg=0.0),
    _hobbing("spur C=inf / hob L, Sigma+3deg", 1, -1, helix_deg=0.0, dsigma_deg=3.0),
    Case(
        "spur C=1e9 / hob R",
        HelicoidPair(
            Helicoid(56.38155, 1e9), involute_hob(3.0, 1, 3.0, 1).helicoid, math.radians(93.0), 90.0
        ),
        (1, -1),
    ),
    # other hob and gear sizes: module 2, 25 teeth, helix 30 deg against a 3-start hob, 6 deg
    Case(
        "m2 z25 b30 R / 3-start hob R",
        pitch_setting(helical_gear(2.0, 25, 30.0, 1), involute_hob(2.0, 3, 6.0, 1)),
        (1,),
    ),
    Case(
        "m4 z60 b10 L / 2-start hob R, Sigma+2deg",
        HelicoidPair(
            helical_gear(4.0, 60, 10.0, -1).helicoid,
            involute_hob(4.0, 2, 4.0, 1).helicoid,
            math.pi - math.radians(80.0 - 4.0) + math.radians(2.0),
            170.0,
        ),
        (-1,),
    ),
    # crossed helical gears where both families exist (lb = 60, lb' = 45 deg, Sigma = 90 deg)
    Case(
        "crossed, both families",
        HelicoidPair(
            Helicoid(30.0, 30.0 * math.tan(math.radians(60))), Helicoid(20.0, -20.0), math.pi / 2, 80.0
        ),
        (1, -1),
    ),
]


@pytest.fixture(scope="module", params=CASES, ids=[c.name for c in CASES])
def case(request: pytest.FixtureRequest) -> Case:
    return request.param  # type: ignore[no-any-return]


# ---------------------------------------------------------------------------------------------
# Sanity of the numerical surfaces themselves
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("h", [Helicoid(40.0, 25.0), Helicoid(4.1, -1.5), Helicoid(56.0, math.inf)])
def test_surface_derivatives_and_normal_match_finite_differences(h: Helicoid) -> None:
    p1, w, eps = 0.7, 3.0, 1e-6
    _, r_p1, r_w, _, _, _, n, n_p1 = h.local(p1, w)
    fd_p1 = (h.local(p1 + eps, w)[0] - h.local(p1 - eps, w)[0]) / (2 * eps)
    fd_w = (h.local(p1, w + eps)[0] - h.local(p1, w - eps)[0]) / (2 * eps)
    fd_n = (h.local(p1 + eps, w)[6] - h.local(p1 - eps, w)[6]) / (2 * eps)
    assert np.allclose(r_p1, fd_p1, atol=1e-7) and np.allclose(r_w, fd_w, atol=1e-7)
    assert np.allclose(n_p1, fd_n, atol=1e-7)
    assert abs(np.linalg.norm(n) - 1) < 1e-15 and abs(n @ fd_p1) < 1e-8 and abs(n @ fd_w) < 1e-8
    # the normal does not change along a generator (developable surface, Sec. 2)
    assert np.allclose(h.local(p1, w + 50.0)[6], n, atol=1e-15)


def test_tool_frame_is_1_4() -> None:
    pair = HelicoidPair(Helicoid(10.0, 5.0), Helicoid(3.0, 1.0), math.radians(70.0), 40.0)
    basis = pair.tool_basis
    assert abs(np.linalg.det(basis) - 1.0) < 1e-15
    world = np.array([3.0, -2.0, 5.0])
    # primed coordinates of (1.4) are (x', y', z') = (X, -Y, Z) in the right-handed body frame
    body = basis.T @ (world - pair.tool_origin_mm)
    s = pair.shaft_angle_rad
    assert np.allclose(
        [body[0], -body[1], body[2]],
        [
            40.0 - world[0],
            world[1] * math.cos(s) + world[2] * math.sin(s),
            -world[1] * math.sin(s) + world[2] * math.cos(s),
        ],
        atol=1e-14,
    )


# ---------------------------------------------------------------------------------------------
# Theorem A: measured ratio and signs
# ---------------------------------------------------------------------------------------------


def test_contact_branches_exist_where_the_cones_intersect(case: Case) -> None:
    contacts = find_contacts(case.pair)
    found = sorted({c.family for c in contacts})
    assert found == sorted(case.families)
    for family in (1, -1):
        assert cones_intersect(case.pair, family) == (family in found)
        # two common normals per family (Fig. 4), phi1 of opposite signs (5.4)/(5.5)
        phis = [c.phi1_world_rad for c in contacts if c.family == family]
        assert len(phis) == (2 if family in found else 0)
    for c in contacts:
        assert abs(c.gap_mm) < GAP_TOL_MM


def test_measured_ratio_matches_1_11_with_sign(case: Case) -> None:
    expected = ratio_1_11(case.pair)
    for family in case.families:
        for branch in (0, 1):
            run = measure_ratio_run(case.pair, family, branch)
            # the README's sign note: the other common normal (reversed A') flips omega'
            assert run.ratio == pytest.approx(family * expected, rel=RATIO_REL_TOL)
            # uniform: every step of the travel has the same ratio
            assert np.allclose(run.step_ratios, run.ratio, rtol=1e-10, atol=0)
            assert max(abs(c.gap_mm) for c in run.contacts) < GAP_TOL_MM


def test_both_forms_of_1_11_agree(case: Case) -> None:
    if abs(case.pair.gear.lead_mm_per_rad) < 1e6:
        assert ratio_1_11_first_form(case.pair) == pytest.approx(ratio_1_11(case.pair), rel=1e-13)


def test_measure_ratio_function_and_missing_family() -> None:
    gear, hob = helical_gear(3.0, 40, 20.0, 1), involute_hob(3.0, 1, 3.0, 1)
    pair = pitch_setting(gear, hob)
    args = (
        pair.gear.base_radius_mm,
        pair.gear.lead_mm_per_rad,
        pair.tool.base_radius_mm,
        pair.tool.lead_mm_per_rad,
        pair.shaft_angle_rad,
        pair.center_distance_mm,
    )
    measured = measure_ratio(*args)
    assert measured == pytest.approx(ratio_1_11(pair), rel=RATIO_REL_TOL)
    # (5.2): N/N' for the textbook gear and hob
    assert measured == pytest.approx(gear.teeth / hob.teeth, rel=RATIO_REL_TOL)
    with pytest.raises(NumericalError, match="family -1"):
        measure_ratio(*args, family=-1)


def test_ratio_independent_of_distance_and_inclination() -> None:
    """Theorem A: the ratio does not depend on D nor on Sigma (inside the conditions)."""
    g, t = Helicoid(40.0, 90.0), Helicoid(12.0, 6.0)
    ratios = [
        measure_ratio(40.0, 90.0, 12.0, 6.0, math.radians(sigma), d)
        for sigma in (52.0, 60.0, 75.0, 85.0)
        for d in (52.5, 60.0, 95.0)
    ]
    assert np.allclose(ratios, ratio_1_11(HelicoidPair(g, t, 1.0, 60.0)), rtol=RATIO_REL_TOL, atol=0)


def test_common_normal_directions_2_10_and_3_9(case: Case) -> None:
    lb, lb2 = lead_angle_rad(case.pair.gear), lead_angle_rad(case.pair.tool)
    k, k2 = np.array([0.0, 0.0, 1.0]), case.pair.tool_axis
    for c in find_contacts(case.pair):
        # the normals of S and S' are parallel at the contact; S' normal = family * S normal
        assert np.allclose(c.normal2, c.family * c.normal, atol=1e-12)
        # FORMULA UNDER TEST (2.10): n . k = cos lb; (3.9): n . k' = cos lb' (family -1: -cos lb')
        assert c.normal @ k == pytest.approx(math.cos(lb), abs=1e-12)
        assert c.normal @ k2 == pytest.approx(c.family * math.cos(lb2), abs=1e-12)
        # FORMULA UNDER TEST (3.9) written with phi1: cos phi1 sin lb sin S + cos lb cos S = n . k'
        s = case.pair.shaft_angle_rad
        lhs = math.cos(c.phi1_world_rad) * math.sin(lb) * math.sin(s) + math.cos(lb) * math.cos(s)
        assert lhs == pytest.approx(c.family * math.cos(lb2), abs=1e-12)


# ---------------------------------------------------------------------------------------------
# Theorem A': move both with the formula velocities, translations included
# ---------------------------------------------------------------------------------------------


def _formula_motion(
    pair: HelicoidPair, family: int, omega_bar: float, v: float, v2: float, ratio_scale: float = 1.0
) -> tuple[float, float, float]:
    """FORMULA UNDER TEST (1.20), (1.21) with (1.11): omega = omega_bar - V/C, omega' = ratio omega,
    omega_bar' = omega' + V'/C'.  Returns (omega, omega', omega_bar')."""
    omega = omega_bar - v / pair.gear.lead_mm_per_rad
    omega2 = family * ratio_1_11(pair) * ratio_scale * omega
    return omega, omega2, omega2 + v2 / pair.tool.lead_mm_per_rad


def _run_translating(
    pair: HelicoidPair,
    family: int,
    omega_bar: float,
    v: float,
    v2: float,
    t_end_s: float,
    steps: int,
    **kw: float,
) -> tuple[Contact, list[Contact], np.ndarray]:
    tracker = ContactTracker(pair, family=family)
    start = tracker.initial.motion
    _, _, omega_bar2 = _formula_motion(pair, family, omega_bar, v, v2, **kw)
    times = np.linspace(0.0, t_end_s, steps + 1)[1:]
    contacts = []
    for t in times:
        tracker.gap_mm(Motion(omega_bar * t, v * t, start.theta2_rad + omega_bar2 * t, start.u2_mm + v2 * t))
        contacts.append(tracker.last)
    return tracker.initial, contacts, times


HOBBING_MOTIONS = [
    # (case, omega_bar rad/s, V mm/s (S along A), V' mm/s (S' along A'), duration s)
    ("gear R / hob R, Sigma+6deg D+7mm", 0.05, 2.0, 0.5, 100.0),  # long feed 200 mm and shift 50 mm
    ("gear R / hob L, pitch", 0.3, -1.0, 0.2, 60.0),  # 18 rad of table: ~3 turns, ~115 hob turns
    ("gear L / hob L, Sigma+5deg", -0.2, 1.5, -0.4, 50.0),
    ("spur C=inf / hob L, Sigma+3deg", 0.1, 1.0, 0.3, 80.0),
    ("m2 z25 b30 R / 3-start hob R", 0.1, -0.5, 1.0, 60.0),
    ("crossed, both families", 0.2, 3.0, -2.0, 20.0),
]


@pytest.mark.parametrize(
    ("name", "omega_bar", "v", "v2", "t_end"), HOBBING_MOTIONS, ids=[m[0] for m in HOBBING_MOTIONS]
)
def test_contact_persists_under_formula_velocities(
    name: str, omega_bar: float, v: float, v2: float, t_end: float
) -> None:
    (case,) = [c for c in CASES if c.name == name]
    for family in case.families:
        _, contacts, _ = _run_translating(case.pair, family, omega_bar, v, v2, t_end, 400)
        worst = max(abs(c.gap_mm) for c in contacts)
        assert worst < GAP_TOL_MM, f"family {family:+d}: gap {worst:.2e} mm"


def test_wrong_ratio_or_wrong_differential_breaks_contact() -> None:
    """The check above can fail: a 1e-8 ratio error, or V/C with the wrong sign, opens the gap."""
    (case,) = [c for c in CASES if c.name == "gear R / hob R, Sigma+6deg D+7mm"]
    _, contacts, _ = _run_translating(case.pair, 1, 0.05, 2.0, 0.5, 100.0, 40, ratio_scale=1 + 1e-8)
    assert max(abs(c.gap_mm) for c in contacts) > 1e-7
    _, contacts, _ = _run_translating(case.pair, 1, 0.05, -2.0, 0.5, 100.0, 40)  # control: fine
    assert max(abs(c.gap_mm) for c in contacts) < GAP_TOL_MM
    tracker = ContactTracker(case.pair)
    start = tracker.initial.motion
    omega = 0.05 + 2.0 / case.pair.gear.lead_mm_per_rad  # sign of V/C reversed
    omega_bar2 = ratio_1_11(case.pair) * omega + 0.5 / case.pair.tool.lead_mm_per_rad
    gaps = [
        tracker.gap_mm(Motion(0.05 * t, 2.0 * t, start.theta2_rad + omega_bar2 * t, 0.5 * t))
        for t in (1.0, 2.0)
    ]
    assert max(abs(g) for g in gaps) > 1e-3


def screw_displacement_1_19(h: Helicoid) -> float:
    """FORMULA UNDER TEST (1.19) with (3.3)/(3.4): a rotation d(theta) of a helicoid moves it along its
    normal (2.8) by -C cos lb d(theta) (= -R_b sin lb d(theta)); returns that factor in mm/rad."""
    return -h.base_radius_mm * math.sin(lead_angle_rad(h))


@pytest.mark.parametrize("name", ["gear R / hob L, pitch", "spur C=inf / hob R", "crossed, both families"])
def test_gap_function_is_signed_and_linear_in_the_rotations(name: str) -> None:
    (case,) = [c for c in CASES if c.name == name]
    p = case.pair
    args = (*_pair_args(p), p.shaft_angle_rad, p.center_distance_mm)
    for family in case.families:
        near = select_contact(p, family=family)
        th, th2 = near.motion.theta_rad, near.motion.theta2_rad
        assert gap(*args, near.motion, near) == pytest.approx(0.0, abs=1e-12)
        tracker = ContactTracker(p, family=family)
        for d in (-0.3, 0.002, 0.5):
            # S' turned by d too far: the gap is that of S' moved along n' = family * n
            g2 = gap(*args, Motion(th, 0.0, th2 + d, 0.0), near)
            assert g2 == pytest.approx(family * screw_displacement_1_19(p.tool) * d, rel=1e-10)
            assert tracker.gap_mm(Motion(th, 0.0, th2 + d, 0.0)) == pytest.approx(g2, abs=1e-12)
            # S turned by d: S moves along n, the gap changes the other way
            g1 = gap(*args, Motion(th + d, 0.0, th2, 0.0), near)
            assert g1 == pytest.approx(-screw_displacement_1_19(p.gear) * d, rel=1e-10)
    with pytest.raises(ValueError, match="another pair"):
        gap(*args[:-1], p.center_distance_mm + 1.0, Motion(), near)


def _pair_args(p: HelicoidPair) -> tuple[float, float, float, float]:
    return p.gear.base_radius_mm, p.gear.lead_mm_per_rad, p.tool.base_radius_mm, p.tool.lead_mm_per_rad


# ---------------------------------------------------------------------------------------------
# The contact path: a straight line l along the common normal, speed (1.13); Theorem D
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    [
        "gear R / hob R, Sigma+6deg D+7mm",
        "gear L / hob R, pitch",
        "spur C=inf / hob R",
        "crossed, both families",
    ],
)
def test_contact_point_moves_on_the_common_normal_at_speed_1_13(name: str) -> None:
    (case,) = [c for c in CASES if c.name == name]
    omega_bar, v, v2 = 0.1, 1.2, -0.7
    for family in case.families:
        first, contacts, times = _run_translating(case.pair, family, omega_bar, v, v2, 30.0, 60)
        omega, omega2, _ = _formula_motion(case.pair, family, omega_bar, v, v2)
        n = first.normal
        disp = np.array([c.midpoint_mm - first.midpoint_mm for c in contacts])
        # straight line along n: no component across n
        assert float(np.max(np.linalg.norm(np.cross(disp, n), axis=1))) < 1e-9
        # the normal does not turn
        assert max(float(np.linalg.norm(c.normal - n)) for c in contacts) < 1e-12
        speed = disp @ n / times
        assert np.allclose(speed, normal_speed_4_5(case.pair.gear, omega), rtol=1e-10, atol=1e-12)
        # (1.13) second form: the same |v_n| from S' (signed along S' own normal n' = family n)
        assert np.allclose(family * speed, normal_speed_4_5(case.pair.tool, omega2), rtol=1e-10, atol=1e-12)


def test_line_of_contact_touches_both_base_cylinders(case: Case) -> None:
    """Theorem D / Sec. 3: l lies in the plane pi tangent to the base cylinder of S, and in pi'."""
    for c in find_contacts(case.pair):
        s_gear, s_tool = tangent_point_offsets_mm(c)
        d_gear, _ = distance_to_axes_mm(case.pair, c.midpoint_mm + s_gear * c.normal)
        _, d_tool = distance_to_axes_mm(case.pair, c.midpoint_mm + s_tool * c.normal)
        assert d_gear == pytest.approx(case.pair.gear.base_radius_mm, rel=1e-12)
        assert d_tool == pytest.approx(case.pair.tool.base_radius_mm, rel=1e-12)


@pytest.mark.parametrize("dd_mm", [0.0, 2.0, -1.5])
@pytest.mark.parametrize(("gear_hand", "hob_hand"), [(1, 1), (1, -1)])
def test_pitch_point_5_9_and_its_shift_5_22(gear_hand: int, hob_hand: int, dd_mm: float) -> None:
    gear, hob = helical_gear(3.0, 40, 20.0, gear_hand), involute_hob(3.0, 1, 3.0, hob_hand)
    base = pitch_setting(gear, hob)
    pair = HelicoidPair(base.gear, base.tool, base.shaft_angle_rad, base.center_distance_mm + dd_mm)
    contacts = find_contacts(pair)
    assert len(contacts) == 2
    for c in contacts:
        # the point of l in the plane y = 0
        s = -c.midpoint_mm[1] / c.normal[1]
        q = c.midpoint_mm + s * c.normal
        # x = R_p (5.9) for any D; z = 0 at the pitch distance, else the shift (5.22)
        assert q[0] == pytest.approx(gear.pitch_radius_mm, abs=1e-9)
        phi1p = phi1p_3_10(pair, c.phi1_world_rad)
        assert q[2] == pytest.approx(pitch_offset_5_22(pair, phi1p, dd_mm), abs=1e-9)
        # and phi1' of (3.10) is the measured generator direction of S'
        assert phi1p == pytest.approx(c.phi1p_world_rad, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# Property test over random hands, sizes and angles
# ---------------------------------------------------------------------------------------------


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    rb=st.floats(8.0, 90.0),
    lb_deg=st.floats(8.0, 85.0),
    hand=st.sampled_from([1, -1]),
    rb2=st.floats(2.0, 40.0),
    lb2_deg=st.floats(8.0, 85.0),
    hand2=st.sampled_from([1, -1]),
    sigma_deg=st.floats(5.0, 175.0),
    clearance=st.floats(1.0, 60.0),
)
def test_property_ratio_and_sign_for_random_pairs(
    rb: float,
    lb_deg: float,
    hand: int,
    rb2: float,
    lb2_deg: float,
    hand2: int,
    sigma_deg: float,
    clearance: float,
) -> None:
    pair = HelicoidPair(
        Helicoid(rb, hand * rb * math.tan(math.radians(lb_deg))),
        Helicoid(rb2, hand2 * rb2 * math.tan(math.radians(lb2_deg))),
        math.radians(sigma_deg),
        rb + rb2 + clearance,
    )
    if cone_margin_rad(pair) < math.radians(2.0):
        return  # too close to the line-contact limit (Theorem B) for a point-contact measurement
    contacts = find_contacts(pair)
    for family in (1, -1):
        assert (family in {c.family for c in contacts}) == cones_intersect(pair, family)
    for c in contacts:
        branch = [d for d in contacts if d.family == c.family].index(c)
        run = measure_ratio_run(pair, c.family, branch, travel_rad=0.3, steps=3)
        assert run.ratio == pytest.approx(c.family * ratio_1_11(pair), rel=1e-9)
