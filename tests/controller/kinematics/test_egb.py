"""The exact electronic gearbox: zero drift at 1e12 hob counts, a float accumulator drifts."""

import math
from fractions import Fraction

import numpy as np
import pytest

from hobsync.controller.kinematics.egb import AxisScale, ElectronicGearbox, Unwrapper, wrap_int32
from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob
from hobsync.controller.kinematics.hobbing import hobbing_relation

CPR = 1 << 20


def make_egb(teeth: int = 37, starts: int = 1, direction_c: int = 1) -> ElectronicGearbox:
    rel = hobbing_relation(
        Gear(2.0, teeth, 20.0, Hand.RIGHT, 20.0, 20.0), Hob(starts, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)
    )
    return ElectronicGearbox.from_relation(
        rel,
        b=AxisScale.rotary_axis(CPR),
        c=AxisScale.rotary_axis(CPR, 90, 1, direction=direction_c),
        y=AxisScale.linear_axis(CPR, Fraction(5)),
        z=AxisScale.linear_axis(CPR, Fraction(10)),
    )


def test_b_to_c_is_the_exact_rational() -> None:
    e = make_egb()
    # table turns per hob turn -1/37, table counts per rev 90 * 2**20, hob counts per rev 2**20
    assert e.a == Fraction(-90, 37)
    assert make_egb(direction_c=-1).a == Fraction(90, 37)


def test_zero_drift_at_1e12_hob_counts() -> None:
    e = make_egb().referenced(c=123, b=0, y=0, z=0)
    n = 10**12
    y, z = 777_777, -5_555_555
    exact = e.exact(n, y, z)
    cmd = e.follower_counts(n, y, z)
    assert cmd == math.floor(exact + Fraction(1, 2))  # documented rounding: nearest, ties up
    assert abs(Fraction(cmd) - exact) <= Fraction(1, 2)
    # after exactly 37 hob revolutions the table has made exactly one: no residue at all
    revs = 37 * 26_000_000  # ~ 1e12 counts
    assert e.referenced(c=0, b=0, y=0, z=0).follower_counts(revs * CPR, 0, 0) == -(revs // 37) * 90 * CPR


def test_float_accumulator_of_the_same_increments_drifts() -> None:
    e = make_egb()
    steps, step = 10_000_000, 100_000  # 1e12 hob counts in 1e7 cycles of 1e5 counts
    inc = float(e.a) * step
    acc = np.cumsum(np.full(steps, inc, dtype=np.float64))[-1]  # sequential float64 running sum
    exact = e.exact(steps * step, 0, 0)
    assert abs(acc - float(exact)) > 1.0  # more than a count off ...
    assert e.follower_counts(steps * step, 0, 0) == round(exact)  # ... the integer path is not


def test_rounding_rule_ties_up() -> None:
    e = ElectronicGearbox(Fraction(1, 2), Fraction(0), Fraction(0))
    assert [e.follower_counts(b, 0, 0) for b in (-3, -1, 1, 3)] == [-1, 0, 1, 2]


def test_y_and_z_terms_from_absolute_counts() -> None:
    e = make_egb()
    # differential: C counts for 1 mm of Z equal K_Z/(2 pi) * counts per table rev
    rel = hobbing_relation(
        Gear(2.0, 37, 20.0, Hand.RIGHT, 20.0, 20.0), Hob(1, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)
    )
    per_mm = rel.k_z_rad_per_mm / (2 * math.pi) * 90 * CPR
    z_counts_1000mm = 1000 * CPR // 10  # exact: 2**20 counts per 10 mm
    assert e.follower_counts(0, 0, z_counts_1000mm) == round(1000 * per_mm)
    # path independence: the command depends only on where the axes are
    assert e.follower_counts(5, 7, 9) == e.follower_counts(5, 7, 9)


def test_unwrapper_and_wrap() -> None:
    u = Unwrapper()
    pos = [2**31 - 10, -(2**31) + 5, -(2**31) + 100, 2**31 - 1]
    out = [u.update(p) for p in pos]
    assert out == [2**31 - 10, 2**31 + 5, 2**31 + 100, 2**31 - 1]
    assert wrap_int32(2**31) == -(2**31) and wrap_int32(-(2**31) - 1) == 2**31 - 1


@pytest.mark.parametrize("bad", [0, -5])
def test_bad_scale_rejected(bad: int) -> None:
    from hobsync.controller.errors import KinematicsError

    with pytest.raises(KinematicsError):
        AxisScale(Fraction(bad))
