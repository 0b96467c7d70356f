"""The binade-jumping float accumulator is bit-exact with the naive loop it stands for."""

import pytest

from hobsync.controller.bench.bench_drift import float_running_sum, run


@pytest.mark.parametrize("inc", [6 / 37, 0.1, 1 / 3, 2.5e-3, 123.456, 0.7600919552899528])
def test_bit_exact_with_the_loop(inc: float) -> None:
    s = 0.0
    for _ in range(200_000):
        s += inc
    assert float_running_sum(inc, 200_000) == s


def test_drift_report() -> None:
    r = run(cycles=(10**9,))
    # the anchor measurement (reliability.md A3, a C program): -1.5e4 arcsec at 1e9 cycles
    assert r["float64_sum_error_arcsec_at_1e+09"] == pytest.approx(-1.5e4, rel=0.01)
    assert r["exact_drift_counts_at_1e+09"] == 0
    assert abs(r["exact_rounding_residue_counts_at_1e+09"]) <= 0.5
