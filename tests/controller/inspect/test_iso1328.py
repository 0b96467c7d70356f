"""ISO 1328-1:2013 tolerance formulae and the class lookup."""

from __future__ import annotations

import math
import random
from typing import Any

import pytest

from hobsync.controller.inspect import iso1328

M, D, B = 2.0, 63.85, 20.0


@pytest.mark.parametrize("name", ["f_pT", "F_pT", "f_HaT", "f_faT", "F_aT", "f_HbT", "f_fbT", "F_bT", "F_rT"])
def test_step_factor_is_sqrt2(name: str) -> None:
    for a in range(1, 11):
        ratio = iso1328.tolerance_um(name, a + 1, M, D, B) / iso1328.tolerance_um(name, a, M, D, B)
        assert ratio == pytest.approx(math.sqrt(2.0), rel=1e-12)


def test_class5_formulae_and_combinations() -> None:
    t = {
        n: iso1328.tolerance_um(n, 5, M, D, B)
        for n in ("f_pT", "F_pT", "f_HaT", "f_faT", "F_aT", "f_HbT", "f_fbT", "F_bT")
    }
    assert t["f_pT"] == pytest.approx(0.001 * D + 0.4 * M + 5)
    assert t["F_pT"] == pytest.approx(0.002 * D + 0.55 * math.sqrt(D) + 0.7 * M + 12)
    assert t["F_aT"] == pytest.approx(math.hypot(t["f_HaT"], t["f_faT"]))
    assert t["F_bT"] == pytest.approx(math.hypot(t["f_HbT"], t["f_fbT"]))
    # the cumulative pitch tolerance grows with the diameter, the helix tolerance with the face
    assert iso1328.tolerance_um("F_pT", 5, M, 2 * D, B) > t["F_pT"]
    assert iso1328.tolerance_um("F_bT", 5, M, D, 2 * B) > t["F_bT"]
    with pytest.raises(KeyError):
        iso1328.tolerance_um("F_xT", 5, M, D, B)


def test_class_lookup_at_the_boundaries() -> None:
    for a in (1, 4, 11):
        tol = iso1328.tolerance_rounded_um("F_aT", a, M, D, B)  # the boundary is the rounded value
        assert iso1328.class_of("F_a", tol, M, D, B) == a
        assert iso1328.class_of("F_a", -tol * 1.001, M, D, B) == a + 1
        exact = iso1328.tolerance_um("F_aT", a, M, D, B)
        assert iso1328.class_exact("F_a", exact, M, D, B) == pytest.approx(a)
    assert iso1328.class_of("F_p", 0.0, M, D, B) == iso1328.CLASS_MIN
    assert iso1328.class_of("F_p", 1e6, M, D, B) == iso1328.CLASS_MAX + 1


def test_range_of_application() -> None:
    assert iso1328.out_of_range(30, M, D, B, 20.0) == []
    notes = iso1328.out_of_range(3, 0.2, 4.0, 2.0, 50.0)
    assert len(notes) == 5


@pytest.mark.parametrize(
    ("value", "rounded"),
    [
        (0.04, 0.0),
        (0.05, 0.1),
        (4.94, 4.9),
        (4.95, 5.0),
        (4.99, 5.0),
        (5.0, 5.0),
        (5.24, 5.0),
        (5.25, 5.5),
        (7.74, 7.5),
        (9.74, 9.5),
        (9.75, 10.0),
        (10.0, 10.0),
        (10.01, 10.0),
        (10.49, 10.0),
        (10.5, 11.0),
        (23.5, 24.0),
    ],
)
def test_clause_5_2_3_rounding_at_the_band_edges(value: float, rounded: float) -> None:
    """Above 10 um to 1 um, 5 to 10 um to 0.5 um, below 5 um to 0.1 um; halves up."""
    assert iso1328.round_tolerance_um(value) == pytest.approx(rounded, abs=1e-12)


def test_grading_uses_the_rounded_tolerance() -> None:
    # F_aT of class 4 for m2 d63.85 b20 is 5.516 um: the standard's tolerance is 5.5 um
    exact = iso1328.tolerance_um("F_aT", 4, M, D, B)
    rounded = iso1328.tolerance_rounded_um("F_aT", 4, M, D, B)
    assert rounded == 5.5 and exact > rounded
    between = (exact + rounded) / 2
    assert iso1328.class_of("F_a", between, M, D, B) == 5  # unrounded it would be class 4
    # class 1: 1.950 um rounds up to 2.0 um
    exact = iso1328.tolerance_um("F_aT", 1, M, D, B)
    rounded = iso1328.tolerance_rounded_um("F_aT", 1, M, D, B)
    assert rounded == 2.0 and exact < rounded
    assert iso1328.class_of("F_a", (exact + rounded) / 2, M, D, B) == 1  # unrounded: class 2


def _unrounded_class(measured: str, v: float, m: float, d: float, b: float) -> int:
    t5 = iso1328.tolerance_um(iso1328.TOLERANCE_OF[measured], 5, m, d, b)
    return next((a for a in range(1, 12) if v <= t5 * math.sqrt(2.0) ** (a - 5)), 12)


def test_how_often_the_rounding_changes_the_class(record_property: Any) -> None:
    """Over gears m_n 0.5..20 mm, z 10..200, b 5..80 mm, every graded quantity and deviations
    spread log-uniformly over classes 1..11, rounded and unrounded tolerances grade about
    3 % of the values differently (docs/inspection.md, section 5)."""
    rng = random.Random(1328)
    n = changed = 0
    for m in (0.5, 1, 2, 3, 5, 8, 12, 20):
        for z in (10, 20, 30, 50, 100, 200):
            for b in (5, 10, 20, 40, 80):
                for q, name in iso1328.TOLERANCE_OF.items():
                    lo = math.log(iso1328.tolerance_um(name, 1, m, m * z, b) / 1.2)
                    hi = math.log(iso1328.tolerance_um(name, 11, m, m * z, b) * 1.2)
                    for _ in range(10):
                        v = math.exp(rng.uniform(lo, hi))
                        n += 1
                        changed += _unrounded_class(q, v, m, m * z, b) != iso1328.class_of(q, v, m, m * z, b)
    record_property("iso1328_rounding_changes", f"{changed} of {n} values ({changed / n:.1%})")
    assert 0.01 < changed / n < 0.06, f"{changed} of {n}"
