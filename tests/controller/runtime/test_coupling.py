"""The EGB coupling on its own: exact counts, on-the-fly engage with a jerk-limited
synchronisation onto the exact phase, tooth-gap phase alignment, lock, inverse law."""

from __future__ import annotations

from fractions import Fraction

import pytest

from hobsync.controller.config.profiles import load_gear, load_hob
from hobsync.controller.errors import ControllerError
from hobsync.controller.kinematics.egb import AxisScale, ElectronicGearbox
from hobsync.controller.kinematics.hobbing import hobbing_relation
from hobsync.controller.runtime.coupling import Coupling, CouplingState, Leaders, SyncLimits
from hobsync.controller.runtime.motion import JerkLimitedMove

DT = 0.002
CPR = 1 << 20
B_SCALE = AxisScale.rotary_axis(CPR)
C_SCALE = AxisScale.rotary_axis(CPR, 90, 1)
Y_SCALE = AxisScale.linear_axis(CPR, Fraction(5))
Z_SCALE = AxisScale.linear_axis(CPR, Fraction(10))
C_PER_REV = C_SCALE.counts_per_unit
LIMITS = SyncLimits(0.3 * float(C_PER_REV), 1.0 * float(C_PER_REV), 10.0 * float(C_PER_REV))


def gearbox(
    gear: str = "helical-rh-m2-z30-b20", hob: str = "hob-m2-1start-rh"
) -> tuple[ElectronicGearbox, int]:
    from hobsync.controller.config.profiles import resolve_path

    g = load_gear(resolve_path(gear, "gears"))
    h = load_hob(resolve_path(hob, "hobs"))
    rel = hobbing_relation(g, h)
    return ElectronicGearbox.from_relation(rel, b=B_SCALE, c=C_SCALE, y=Y_SCALE, z=Z_SCALE), g.teeth


def run_engage(
    coupling: Coupling,
    *,
    c0: int = 0,
    b_rate: float = 5400 * CPR / 360,
    cycles: int = 2000,
    z_rate: float = 0.0,
    phase: Fraction | None = None,
) -> list[tuple[int, int, int, float]]:
    """Hob at constant speed (counts/s), table at rest at c0; engage at t = 0."""
    out = []
    t = 0.0
    b = 123_456
    z = -5_000_000
    coupling.engage(t, c0, 0.0, 0.0, Leaders(b, 0, z, b_rate, 0.0, z_rate), phase_counts=phase)
    bf, zf = float(b), float(z)
    for _ in range(cycles):
        res = coupling.update(t, Leaders(round(bf), 0, round(zf), b_rate, 0.0, z_rate))
        assert res is not None
        out.append((res[0], round(bf), round(zf), res[1]))
        t += DT
        bf += b_rate * DT
        zf += z_rate * DT
    return out


def test_engaged_command_is_the_exact_law_of_absolute_counts() -> None:
    gb, teeth = gearbox()
    cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
    trace = run_engage(cp, z_rate=-2000.0 * float(Z_SCALE.counts_per_unit) / 60)
    assert cp.state is CouplingState.ENGAGED
    ref = cp.reference
    engaged = [row for row in trace[-500:]]
    for c, b, z, _ in engaged:
        exact = ref.exact(b, 0, z)
        assert abs(c - exact) <= Fraction(1, 2)  # rounded to the nearest count, no drift
    # a drift check far away: 10^6 hob revolutions later the law is still exact
    b_far = engaged[-1][1] + 10**6 * CPR
    assert abs(ref.follower_counts(b_far, 0, 0) - ref.exact(b_far, 0, 0)) <= Fraction(1, 2)


def test_engage_is_continuous_and_jerk_limited() -> None:
    gb, teeth = gearbox()
    cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
    trace = run_engage(cp)
    c = [row[0] for row in trace]
    v = [(c[i + 1] - c[i]) / DT for i in range(len(c) - 1)]
    a = [(v[i + 1] - v[i]) / DT for i in range(len(v) - 1)]
    # starts at rest where the table was, ends at the hob's ratio
    assert c[0] == 0 and abs(v[0]) < 0.01 * float(C_PER_REV)
    v_star = float(gb.a) * 5400 * CPR / 360
    assert v[-1] == pytest.approx(v_star, rel=1e-4)
    # the synchronising offset respected its acceleration limit (plus rounding noise)
    assert max(abs(x) for x in a) <= LIMITS.max_acceleration_counts_per_s2 * 1.02 + 2 / DT**2
    # engaged within the planned time
    assert cp.engaged_at_s is not None and cp.engaged_at_s < 1.0


def test_phase_alignment_puts_the_tooth_gap_at_the_stored_phase() -> None:
    gb, teeth = gearbox()
    pitch = C_PER_REV / teeth
    for phase in (Fraction(0), pitch / 3, pitch * Fraction(9, 10)):
        cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
        run_engage(cp, c0=777_777, phase=phase)
        got = cp.phase_counts
        assert got is not None
        diff = (got - phase) % pitch
        assert min(diff, pitch - diff) <= 1  # within a count of the stored phase


def test_free_engage_reports_the_phase_obtained() -> None:
    gb, teeth = gearbox()
    cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
    run_engage(cp, c0=1000)
    pc = cp.phase_counts
    assert pc is not None and 0 <= pc < C_PER_REV / teeth
    # re-cutting with that phase gives the same phase (and a different start position)
    cp2 = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
    run_engage(cp2, c0=5_000_000, phase=pc)
    d = (cp2.phase_counts - pc) % (C_PER_REV / teeth)
    assert min(d, C_PER_REV / teeth - d) <= 1


def test_locked_coupling_refuses_disengage() -> None:
    gb, teeth = gearbox()
    cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
    run_engage(cp, cycles=10)
    cp.locked = True
    with pytest.raises(ControllerError, match="locked"):
        cp.disengage()
    assert cp.state is not CouplingState.DISENGAGED
    cp.locked = False
    cp.disengage()
    assert cp.update(0.0, Leaders(0, 0, 0)) is None
    with pytest.raises(ControllerError, match="refused"):
        run_engage(cp, cycles=1)
        run_engage(cp, cycles=1)


def test_error_and_inverse_law_are_consistent() -> None:
    gb, teeth = gearbox()
    cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS)
    trace = run_engage(cp)
    c, b, z, _ = trace[-1]
    assert abs(cp.error_counts(c, b, 0, z)) <= 0.5
    assert cp.error_counts(c + 100, b, 0, z) == pytest.approx(100, abs=0.5)
    b_inv, _ = cp.inverse_b(c, 0, z, 0.0, 0.0, 0.0)
    assert b_inv == pytest.approx(b, abs=1.0 / float(gb.a) + 1)


def test_leaders_from_actuals_extrapolate_by_lead() -> None:
    gb, teeth = gearbox()
    cp = Coupling(gb, c_counts_per_rev=C_PER_REV, teeth=teeth, limits=LIMITS, lead_s=DT)
    ld = cp.leaders_from_actuals(1000, 10, -20, 1e6, 0.0, -500.0)
    assert (ld.b, ld.y, ld.z) == (1000 + 2000, 10, -21)


def test_jerk_limited_move_positioning_and_velocity() -> None:
    m = JerkLimitedMove(
        0.0, 0.0, 0.0, target_position=10.0, max_velocity=5.0, max_acceleration=20.0, max_jerk=200.0
    )
    assert m.sample(m.duration_s) == pytest.approx((10.0, 0.0, 0.0), abs=1e-9)
    peak_v = max(abs(m.sample(i * 0.001)[1]) for i in range(int(m.duration_s / 0.001)))
    assert peak_v <= 5.0 + 1e-9
    r = JerkLimitedMove(
        0.0,
        3.0,
        0.0,
        target_position=None,
        target_velocity=0.0,
        max_velocity=5.0,
        max_acceleration=20.0,
        max_jerk=200.0,
    )
    p_end, v_end, _ = r.sample(r.duration_s + 1.0)
    assert v_end == pytest.approx(0.0, abs=1e-12) and p_end == pytest.approx(r.end_position)
    with pytest.raises(ControllerError, match="max_jerk"):
        JerkLimitedMove(
            0.0, 0.0, 0.0, target_position=1.0, max_velocity=1.0, max_acceleration=1.0, max_jerk=0.0
        )
