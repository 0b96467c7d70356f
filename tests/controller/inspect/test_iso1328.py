"""ISO 1328-1:2013 tolerance formulae and the class lookup."""

from __future__ import annotations

import math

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
        tol = iso1328.tolerance_um("F_aT", a, M, D, B)
        assert iso1328.class_of("F_a", tol, M, D, B) == a
        assert iso1328.class_of("F_a", -tol * 1.001, M, D, B) == a + 1
        assert iso1328.class_exact("F_a", tol, M, D, B) == pytest.approx(a)
    assert iso1328.class_of("F_p", 0.0, M, D, B) == iso1328.CLASS_MIN
    assert iso1328.class_of("F_p", 1e6, M, D, B) == iso1328.CLASS_MAX + 1


def test_range_of_application() -> None:
    assert iso1328.out_of_range(30, M, D, B, 20.0) == []
    notes = iso1328.out_of_range(3, 0.2, 4.0, 2.0, 50.0)
    assert len(notes) == 5
