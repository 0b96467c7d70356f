"""EGB drift over 1e9 and 1e12 cycles: the exact integer gearbox against a float64 running sum.

The float reference is the naive controller: every cycle it adds the table increment
``dC = K_B * dB`` (degrees) to a float64 accumulator.  Simulating 1e12 additions one by one
is impossible, but it is not needed: while the accumulator stays inside one binade
[2**e, 2**(e+1)) its unit in the last place is fixed, so every addition rounds the same
way and adds the same amount.  :func:`float_running_sum` therefore jumps a binade at a
time and is *bit-exact* with the one-by-one loop (checked against it in the tests).

The exact gearbox needs no simulation: its command is a function of the absolute hob
count, so at cycle n it is ``follower_counts(n * dB_counts)``.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

#: the anchor case of the drift figure: hob 1000 rpm, 1 kHz cycle, 37 teeth (6/37 deg of table per cycle)
HOB_RPM = 1000.0
CYCLE_S = 0.001
TEETH = 37
COUNTS_PER_REV = 1 << 20


def float_running_sum(increment: float, steps: int) -> float:
    """``s = 0.0; for _ in range(steps): s += increment`` computed binade by binade."""
    if increment <= 0:
        raise ValueError("increment must be positive")
    s, done = 0.0, 0
    while done < steps:
        if s == 0.0:
            s, done = increment, done + 1
            continue
        nxt = s + increment
        step = nxt - s  # what one addition really adds here (exact: Sterbenz)
        # an addition that rounds to a tie may alternate; walk those one by one
        if (s + 2 * step) != (nxt + increment) and step != 0:
            s, done = nxt, done + 1
            continue
        # additions that keep adding `step` until the accumulator reaches the next binade
        top = 2.0 ** (math.frexp(s)[1])
        room = math.floor((top - s) / step) if step > 0 else 0
        n = max(1, min(steps - done, room - 1))
        s, done = s + n * step, done + n  # s + n*step is exact: a multiple of ulp below top
    return s


def run(cycles: tuple[int, ...] = (10**9, 10**12)) -> dict[str, Any]:
    inc_deg = HOB_RPM / 60.0 * CYCLE_S * 360.0 / TEETH  # table degrees per cycle (6/37 deg)
    hob_revs_per_cycle = Fraction(HOB_RPM) / 60 * Fraction(CYCLE_S).limit_denominator(10**9)
    exact_inc = hob_revs_per_cycle * 360 / TEETH
    hob_counts_per_cycle = hob_revs_per_cycle * COUNTS_PER_REV
    out: dict[str, Any] = {"case": f"hob {HOB_RPM:g} rpm, {CYCLE_S * 1e3:g} ms cycle, {TEETH} teeth"}
    for n in cycles:
        f = float_running_sum(inc_deg, n)
        err_arcsec = float((Fraction(f) - exact_inc * n) * 3600)
        # integer gearbox: table counts = round(hob counts / teeth) from the absolute hob count
        hob = hob_counts_per_cycle * n
        table_cmd = math.floor(hob / TEETH + Fraction(1, 2))
        residue = table_cmd - hob / TEETH  # the rounding to whole counts, |residue| <= 1/2
        out[f"float64_sum_error_arcsec_at_{n:.0e}"] = err_arcsec
        out[f"exact_rounding_residue_counts_at_{n:.0e}"] = float(residue)
        out[f"exact_drift_counts_at_{n:.0e}"] = 0 if abs(residue) <= Fraction(1, 2) else float(residue)
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
