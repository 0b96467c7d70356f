"""Tests of the shared servo-drive physics model (simulated time only, no wall clock)."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hobsync.simulators.drive_model import (
    FAULT_FOLLOWING_ERROR,
    DriveModel,
    DriveModelParams,
    shortest_int32_diff,
    wrap_int32,
)

PRESETS = {
    "hob_spindle": DriveModelParams.hob_spindle(),
    "table": DriveModelParams.table(),
    "linear_axis": DriveModelParams.linear_axis(),
}
CYCLE_S = 0.002  #: SYNC period used by the tests
TWO_PI = 2.0 * math.pi


def counts_per_rad(p: DriveModelParams) -> float:
    return p.counts_per_rev / TWO_PI


def enabled_model(p: DriveModelParams, mode: str) -> DriveModel:
    m = DriveModel(p)
    m.set_interpolation_period_s(CYCLE_S)
    m.set_mode(mode)
    m.set_enabled(True)
    return m


def run_csp_ramp(
    m: DriveModel, v_counts_per_s: int, cycles: int, *, ff: bool, start_counts: int = 0
) -> list[int]:
    """Send a constant-velocity CSP ramp, one INT32-wrapped target per SYNC; return the
    following error after every cycle."""
    fes = []
    for c in range(1, cycles + 1):
        target = start_counts + (v_counts_per_s * c * 2) // 1000  # exact for CYCLE_S = 2 ms
        m.set_csp_target(wrap_int32(target), v_counts_per_s if ff else 0)
        m.step(CYCLE_S)
        fes.append(m.following_error_counts)
    return fes


# -- helpers of the module -------------------------------------------------------------
def test_wrap_int32_and_shortest_diff() -> None:
    assert wrap_int32(2**31) == -(2**31)
    assert wrap_int32(2**31 - 1) == 2**31 - 1
    assert wrap_int32(-(2**31) - 1) == 2**31 - 1
    assert wrap_int32(5 * 2**32 + 7) == 7
    assert shortest_int32_diff(-(2**31) + 5, 2**31 - 5) == 10
    assert shortest_int32_diff(2**31 - 5, -(2**31) + 5) == -10


def test_params_collect_every_problem() -> None:
    with pytest.raises(ValueError) as info:
        DriveModelParams(inertia_kg_m2=0.0, counts_per_rev=-1, fault_reaction="explode", coulomb_nm=-1.0)
    text = str(info.value)
    for name in ("inertia_kg_m2", "counts_per_rev", "fault_reaction", "coulomb_nm"):
        assert name in text
    with pytest.raises(ValueError, match="substep_s"):
        DriveModelParams.table().replace(substep_s=1.0)
    assert DriveModelParams.hob_spindle().problems() == []


def test_update_params_keeps_state_and_validates() -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csp")
    m.set_csp_target(3 * p.following_error_window_counts)  # beyond the window ...
    m.update_params(following_error_window_counts=8 * p.following_error_window_counts)  # ... not now
    for _ in range(200):
        m.step(CYCLE_S)
    assert m.fault_code == 0 and m.power_stage_on and m.target_reached
    assert m.params.following_error_window_counts == 8 * p.following_error_window_counts
    with pytest.raises(ValueError, match="fault_reaction"):
        m.update_params(fault_reaction="explode")
    with pytest.raises(ValueError, match="counts_per_rev"):
        m.update_params(counts_per_rev=1000)
    m.update_params(fault_reaction="coast")
    m.inject_fault(0x4310)
    assert not m.power_stage_on  # the new reaction applies


def test_bad_api_input_is_refused() -> None:
    m = DriveModel()
    with pytest.raises(ValueError, match="mode"):
        m.set_mode("torque")
    with pytest.raises(ValueError, match="fault code"):
        m.inject_fault(0x10000)
    with pytest.raises(ValueError, match="dt_s"):
        m.step(-0.001)
    with pytest.raises(ValueError, match="dt_s"):
        m.step(math.nan)
    m.step(0.0)  # a simulator clock that did not move: nothing happens
    assert m.time_ns == 0
    with pytest.raises(ValueError, match="homing"):
        m.start_homing()


# -- loops -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_csv_small_step_settles(name: str) -> None:
    p = PRESETS[name]
    m = enabled_model(p, "csv")
    target = round(2.0 * counts_per_rad(p))  # 2 rad/s: small signal, no torque saturation
    m.set_csv_target(target)
    trace = []
    for _ in range(100):  # 200 ms
        m.step(CYCLE_S)
        trace.append(m.velocity_counts_per_s)
    assert max(trace) < 1.15 * target  # modest overshoot
    settle = next(i for i in range(len(trace)) if all(abs(v - target) < 0.02 * target for v in trace[i:]))
    assert settle * CYCLE_S <= 0.04  # within 2 % after 40 ms
    assert m.target_reached
    assert not m.torque_limit_active


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_csp_ramp_feedforward_reduces_following_error(name: str) -> None:
    p = PRESETS[name]
    v = round(20.0 * counts_per_rad(p))
    fe_ff = run_csp_ramp(enabled_model(p, "csp"), v, 500, ff=True)
    fe_no = run_csp_ramp(enabled_model(p, "csp"), v, 500, ff=False)
    assert abs(fe_ff[-1]) <= 5  # steady state with feed-forward: a few counts
    assert fe_no[-1] == pytest.approx(v / p.position_kp_per_s, rel=0.01)  # steady state v/kp
    assert abs(fe_no[-1]) > 1000 * max(1, abs(fe_ff[-1]))


def test_torque_limit_respected_and_acceleration_matches_physics() -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csv")
    m.set_csv_target(round(300.0 * counts_per_rad(p)))
    samples = []
    for _ in range(40):  # 10 ms
        m.step(p.substep_s)
        assert abs(m.torque_nm) <= p.torque_limit_nm
        samples.append((m.velocity_exact_rad_s, m.torque_limit_active))
    assert samples[-1][1]  # still saturated
    # saturated: J dω/dt = T_max - b ω - c (after the current lag has settled)
    w1, w2 = samples[19][0], samples[39][0]
    mean_w = (w1 + w2) / 2
    expected = (p.torque_limit_nm - p.viscous_nm_per_rad_s * mean_w - p.coulomb_nm) / p.inertia_kg_m2
    assert (w2 - w1) / (20 * p.substep_s) == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("mode", ["csv", "pv"])
def test_velocity_limit_respected(mode: str) -> None:
    p = DriveModelParams.linear_axis()
    m = enabled_model(p, mode)
    target = round(2 * p.velocity_limit_rad_s * counts_per_rad(p))
    (m.set_csv_target if mode == "csv" else m.set_pv_target)(target)
    peak = 0.0
    for _ in range(300):
        m.step(CYCLE_S)
        peak = max(peak, abs(m.velocity_exact_rad_s))
    assert peak <= p.velocity_limit_rad_s
    assert m.velocity_exact_rad_s == pytest.approx(p.velocity_limit_rad_s, rel=1e-3)
    assert m.velocity_limit_active


def test_velocity_limit_holds_in_csp_with_huge_feedforward() -> None:
    p = DriveModelParams.hob_spindle().replace(following_error_timeout_s=10.0)
    m = enabled_model(p, "csp")
    fast = round(2 * p.velocity_limit_rad_s * counts_per_rad(p))
    fes = run_csp_ramp(m, fast, 100, ff=True)
    assert abs(m.velocity_exact_rad_s) <= p.velocity_limit_rad_s
    assert fes[-1] > fes[50] > 0  # the demand runs away from the limited axis
    assert m.fault_code == 0
    assert m.velocity_limit_active
    assert m.velocity_exact_rad_s == pytest.approx(p.velocity_limit_rad_s, rel=1e-3)


def test_pv_ramps_at_profile_acceleration() -> None:
    p = DriveModelParams.table()
    m = enabled_model(p, "pv")
    target = round(100.0 * counts_per_rad(p))
    m.set_pv_target(target)
    trace = []
    reached = []
    for _ in range(250):
        m.step(CYCLE_S)
        trace.append(m.velocity_exact_rad_s)
        reached.append(m.target_reached)
    slope = (trace[50] - trace[10]) / (40 * CYCLE_S)
    assert slope == pytest.approx(p.profile_accel_rad_s2, rel=0.02)
    ramp_cycles = 100.0 / p.profile_accel_rad_s2 / CYCLE_S
    assert not any(reached[: int(ramp_cycles)])
    assert reached[-1]
    assert m.velocity_counts_per_s == pytest.approx(target, rel=1e-3)


# -- encoder and wrap ------------------------------------------------------------------
def test_position_crosses_int32_wrap_seamlessly() -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csv")
    m.set_position_counts(2**31 - 3_000_000)
    v = round(100.0 * counts_per_rad(p))  # ~1.67e7 counts/s
    m.set_csv_target(v)
    prev_wrapped, prev_unwrapped = m.position_counts, m.position_unwrapped_counts
    crossed = False
    for _ in range(300):
        m.step(CYCLE_S)
        d_wrapped = shortest_int32_diff(m.position_counts, prev_wrapped)
        assert d_wrapped == m.position_unwrapped_counts - prev_unwrapped
        crossed |= m.position_counts < prev_wrapped
        prev_wrapped, prev_unwrapped = m.position_counts, m.position_unwrapped_counts
        assert m.position_counts == wrap_int32(m.position_unwrapped_counts)
    assert crossed
    assert m.position_unwrapped_counts > 2**31


def test_csp_targets_cross_int32_wrap_seamlessly() -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csp")
    start = 2**31 - 2_000_000
    m.set_position_counts(start)
    m.step(CYCLE_S)
    v = round(60.0 * counts_per_rad(p))
    fes = run_csp_ramp(m, v, 400, ff=True, start_counts=start)
    assert m.position_unwrapped_counts > 2**31 + 5_000_000  # well past the wrap
    assert m.position_counts < 0
    assert max(abs(fe) for fe in fes[150:]) <= 5  # no disturbance at the wrap
    assert m.fault_code == 0


def test_set_position_counts_keeps_fraction_and_does_not_move() -> None:
    m = enabled_model(DriveModelParams.linear_axis(), "csv")
    m.set_csv_target(123_457)
    for _ in range(20):
        m.step(CYCLE_S)
    frac = m.position_exact_counts % 1.0
    speed = m.velocity_exact_rad_s
    m.set_position_counts(-42)
    assert m.position_unwrapped_counts == -42
    assert m.position_exact_counts % 1.0 == pytest.approx(frac, abs=1e-6)
    assert m.velocity_exact_rad_s == speed


# -- interpolation ---------------------------------------------------------------------
@pytest.mark.parametrize("period_s", [0.002, 0.004])
def test_csp_interpolation_is_linear_between_syncs(period_s: float) -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csp")
    m.set_interpolation_period_s(period_s)
    m.step(period_s)
    p0 = m.position_demand_unwrapped_counts
    m.set_csp_target(wrap_int32(round(p0)) + 80_000)
    n = round(period_s / p.substep_s)
    for i in range(1, n + 1):
        m.step(p.substep_s)
        assert m.position_demand_unwrapped_counts == pytest.approx(round(p0) + 80_000 * i / n, abs=1e-6)
    for _ in range(3):  # held at the target after the period
        m.step(p.substep_s)
        assert m.position_demand_unwrapped_counts == round(p0) + 80_000


def test_interpolation_restarts_from_current_demand_when_latched_early() -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csp")
    m.set_interpolation_period_s(0.004)
    m.set_csp_target(100_000)
    m.step(0.002)  # half-way
    assert m.position_demand_unwrapped_counts == pytest.approx(50_000)
    m.set_csp_target(0)
    m.step(0.002)
    assert m.position_demand_unwrapped_counts == pytest.approx(25_000)


# -- following error -------------------------------------------------------------------
def _time_to_fault_after_exceed(m: DriveModel, window: int) -> tuple[int, int]:
    """Step by sub-steps; return (time the window was first exceeded, time of the fault) [ns]."""
    exceeded_ns = None
    for _ in range(20_000):
        m.step(m.params.substep_s)
        if m.fault_code:
            assert exceeded_ns is not None
            return exceeded_ns, m.time_ns
        if exceeded_ns is None and abs(m.position_demand_unwrapped_counts - m.position_exact_counts) > window:
            exceeded_ns = m.time_ns
    raise AssertionError("no following-error fault")


def test_following_error_fault_when_load_blocked() -> None:
    p = DriveModelParams.linear_axis()
    m = enabled_model(p, "csp")
    m.set_load_blocked(True)
    m.set_interpolation_period_s(0.0)
    v = round(30.0 * counts_per_rad(p))
    demand = 0
    exceeded_ns = None
    for _ in range(200):
        demand += v * 2 // 1000
        m.set_csp_target(wrap_int32(demand), v)
        for _ in range(round(CYCLE_S / p.substep_s)):
            m.step(p.substep_s)
            if exceeded_ns is None and m.following_error_counts > p.following_error_window_counts:
                exceeded_ns = m.time_ns
            if m.fault_code:
                break
        if m.fault_code:
            break
    assert m.fault_code == FAULT_FOLLOWING_ERROR
    assert exceeded_ns is not None
    waited_ns = m.time_ns - exceeded_ns
    timeout_ns = round(p.following_error_timeout_s * 1e9)
    assert timeout_ns < waited_ns + round(p.substep_s * 1e9) <= timeout_ns + 2 * round(p.substep_s * 1e9)
    assert m.position_unwrapped_counts == 0  # it never moved
    assert abs(m.torque_nm) == pytest.approx(p.torque_limit_nm, rel=0.05)  # pushed against the block


def test_following_error_fault_when_target_jumps() -> None:
    p = DriveModelParams.hob_spindle().replace(fault_reaction="coast")
    m = enabled_model(p, "csp")
    m.set_interpolation_period_s(0.0)
    m.set_csp_target(4 * p.following_error_window_counts)
    exceeded_ns, fault_ns = _time_to_fault_after_exceed(m, p.following_error_window_counts)
    timeout_ns = round(p.following_error_timeout_s * 1e9)
    assert (
        timeout_ns
        < fault_ns - exceeded_ns + round(p.substep_s * 1e9)
        <= timeout_ns + round(p.substep_s * 1e9)
    )
    assert m.fault_code == FAULT_FOLLOWING_ERROR
    assert not m.power_stage_on  # coast reaction


def test_no_fault_for_jump_inside_window_or_short_excursion() -> None:
    p = DriveModelParams.hob_spindle()
    m = enabled_model(p, "csp")
    m.set_csp_target(p.following_error_window_counts // 2)
    for _ in range(200):
        m.step(CYCLE_S)
    assert m.fault_code == 0
    assert m.target_reached
    # a longer timeout lets the same jump beyond the window pass: the axis catches up in time
    p2 = p.replace(following_error_timeout_s=0.5)
    m2 = enabled_model(p2, "csp")
    m2.set_csp_target(3 * p.following_error_window_counts)
    for _ in range(200):
        m2.step(CYCLE_S)
    assert m2.fault_code == 0
    assert abs(m2.following_error_counts) <= p.position_window_counts


# -- faults, quick stop, homing --------------------------------------------------------
def _spin_up(p: DriveModelParams, speed_rad_s: float) -> DriveModel:
    m = enabled_model(p, "csv")
    m.set_csv_target(round(speed_rad_s * counts_per_rad(p)))
    for _ in range(300):
        m.step(CYCLE_S)
    assert m.velocity_exact_rad_s == pytest.approx(speed_rad_s, rel=1e-3)
    return m


def _decel_slope(trace: list[float], dt_s: float) -> float:
    """Mean deceleration [rad/s²] between 80 % and 20 % of the initial speed."""
    v0 = trace[0]
    i = next(k for k, v in enumerate(trace) if v < 0.8 * v0)
    j = next(k for k, v in enumerate(trace) if v < 0.2 * v0)
    return (trace[i] - trace[j]) / ((j - i) * dt_s)


def test_fault_reaction_ramp_decelerates_then_disables() -> None:
    p = DriveModelParams.hob_spindle().replace(fault_reaction="ramp")
    m = _spin_up(p, 200.0)
    m.inject_fault(0x2310)
    trace = [m.velocity_exact_rad_s]
    powered = []
    for _ in range(400):
        m.step(p.substep_s)
        trace.append(m.velocity_exact_rad_s)
        powered.append(m.power_stage_on)
    assert m.fault_code == 0x2310
    assert _decel_slope(trace, p.substep_s) == pytest.approx(p.quick_stop_decel_rad_s2, rel=0.03)
    assert powered[0] and not powered[-1]  # braked under power, then disabled
    assert m.at_standstill and m.torque_nm == 0.0
    m.set_enabled(True)  # refused while in fault
    m.step(CYCLE_S)
    assert not m.power_stage_on


def test_fault_reaction_coast_disables_at_once() -> None:
    p = DriveModelParams.table().replace(fault_reaction="coast")
    m = _spin_up(p, 100.0)
    m.inject_fault(0x7500)
    trace = [m.velocity_exact_rad_s]
    for _ in range(100):
        m.step(p.substep_s)
        assert not m.power_stage_on and m.torque_nm == 0.0
        trace.append(m.velocity_exact_rad_s)
    # coasting: only friction decelerates, J dω/dt = -(b ω + c)
    w = trace[50]
    expected = (p.viscous_nm_per_rad_s * w + p.coulomb_nm) / p.inertia_kg_m2
    assert (trace[49] - trace[51]) / (2 * p.substep_s) == pytest.approx(expected, rel=0.01)
    assert all(b < a for a, b in itertools.pairwise(trace))


def test_clear_fault_then_reenable() -> None:
    p = DriveModelParams.hob_spindle()
    m = _spin_up(p, 50.0)
    m.inject_fault(0x1234)
    for _ in range(200):
        m.step(CYCLE_S)
    m.clear_fault()
    assert m.fault_code == 0 and not m.enabled
    m.set_enabled(True)
    m.set_csv_target(round(10.0 * counts_per_rad(p)))
    for _ in range(100):
        m.step(CYCLE_S)
    assert m.power_stage_on
    assert m.velocity_exact_rad_s == pytest.approx(10.0, rel=1e-3)


def test_coast_stops_by_friction_and_never_reverses() -> None:
    p = DriveModelParams.table()
    m = _spin_up(p, 20.0)
    m.set_mode("off")
    speeds = []
    for _ in range(500):
        m.step(CYCLE_S)
        speeds.append(m.velocity_exact_rad_s)
    assert min(speeds) >= 0.0
    assert speeds[-1] == 0.0
    # stiction: a load torque below the Coulomb level does not move the stopped axis
    m.set_load_torque_nm(0.9 * p.coulomb_nm)
    before = m.position_exact_counts
    for _ in range(50):
        m.step(CYCLE_S)
    assert m.position_exact_counts == before


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_quick_stop_decelerates_at_set_rate_then_holds(name: str) -> None:
    p = PRESETS[name]
    m = _spin_up(p, 0.5 * p.velocity_limit_rad_s)
    m.quick_stop()
    trace = [m.velocity_exact_rad_s]
    for _ in range(2000):
        m.step(p.substep_s)
        trace.append(m.velocity_exact_rad_s)
    assert _decel_slope(trace, p.substep_s) == pytest.approx(p.quick_stop_decel_rad_s2, rel=0.03)
    assert m.power_stage_on and m.at_standstill and m.target_reached
    held = m.position_unwrapped_counts
    m.set_load_torque_nm(0.3 * p.torque_limit_nm)  # the hold resists a load
    for _ in range(200):
        m.step(CYCLE_S)
    assert abs(m.position_unwrapped_counts - held) < p.position_window_counts


@pytest.mark.parametrize("switch_counts", [1 << 18, -(1 << 18)])  # above and below the start
def test_homing_sets_position_at_switch_edge(switch_counts: int) -> None:
    p = DriveModelParams.linear_axis().replace(home_switch_counts=switch_counts, home_offset_counts=-5000)
    m = enabled_model(p, "homing")
    assert not m.homing_attained
    m.start_homing()
    k = counts_per_rad(p)
    jump = None
    for _ in range(40_000):
        before, omega = m.position_exact_counts, m.velocity_exact_rad_s
        m.step(p.substep_s)
        moved = m.position_exact_counts - before
        if abs(moved) > 100 * p.homing_speed_rad_s * k * p.substep_s:  # the re-reference
            jump = (before, before + m.velocity_exact_rad_s * k * p.substep_s, m.position_exact_counts)
            assert abs(omega) == pytest.approx(p.homing_speed_rad_s, rel=1e-3)
        if m.homing_attained:
            break
    assert jump is not None and m.homing_attained and m.target_reached and m.at_standstill
    pos_before, pos_predicted, pos_after = jump
    switch = p.home_switch_counts
    assert min(pos_before, pos_predicted) < switch <= max(pos_before, pos_predicted) + 1
    # the switch position is now home_offset_counts
    assert pos_after - pos_predicted == pytest.approx(p.home_offset_counts - switch, abs=1e-3)
    # the axis stopped beyond the switch, at v²/(2a) plus the edge's distance
    stop_counts = p.homing_speed_rad_s**2 / (2 * p.profile_accel_rad_s2) * k
    overtravel = abs(m.position_exact_counts - p.home_offset_counts)
    assert overtravel == pytest.approx(stop_counts, rel=0.1)


@pytest.mark.parametrize("direction", [1, -1])
def test_a_rotary_axis_homes_to_the_next_mark_of_its_revolution(direction: int) -> None:
    """A rotary axis (a mark once per axis revolution) that turned many revolutions either
    way homes forward to the next mark, within one revolution, not back over every turn;
    the mark it stops on is then ``home_offset_counts``."""
    period = 4 * (1 << 20)  # one axis revolution: 4 motor revolutions of 2^20 counts
    p = DriveModelParams.hob_spindle().replace(home_index_period_counts=period, home_offset_counts=0)
    m = _spin_up(p, direction * 0.5 * p.velocity_limit_rad_s)
    for _ in range(int(2.0 / CYCLE_S)):
        m.step(CYCLE_S)
    assert abs(m.position_unwrapped_counts) > 10 * period  # many turns from power-on
    m.set_mode("homing")
    m.start_homing()
    travelled = 0.0
    for _ in range(int(30.0 / CYCLE_S)):
        before = m.position_exact_counts
        m.step(CYCLE_S)
        step = m.position_exact_counts - before
        if abs(step) < period / 2:  # not the re-reference jump
            travelled += step
        if m.homing_attained:
            break
    assert m.homing_attained and m.at_standstill
    # forward (after braking from a reverse spin, the braking distance back is added)
    stop = (0.5 * p.velocity_limit_rad_s) ** 2 / (2 * p.profile_accel_rad_s2) * counts_per_rad(p)
    assert travelled < period + (2 * stop if direction < 0 else stop) + 1e5
    assert abs(m.position_unwrapped_counts) < period  # referenced to the mark (offset 0)


def test_homing_requested_before_enable_starts_on_enable() -> None:
    p = DriveModelParams.linear_axis()
    m = DriveModel(p)
    m.set_mode("homing")
    m.start_homing()
    m.step(CYCLE_S)
    assert m.position_exact_counts == 0.0  # power stage off: nothing moves
    m.set_enabled(True)
    for _ in range(2000):
        m.step(CYCLE_S)
        if m.homing_attained:
            break
    assert m.homing_attained
    stop_counts = p.homing_speed_rad_s**2 / (2 * p.profile_accel_rad_s2) * counts_per_rad(p)
    assert m.position_unwrapped_counts - p.home_offset_counts == pytest.approx(stop_counts, rel=0.1)


# -- determinism and invariants --------------------------------------------------------
def _scenario(m: DriveModel) -> list[tuple[float, float, float, int]]:
    trace = []
    m.set_interpolation_period_s(CYCLE_S)
    m.set_mode("csp")
    m.set_enabled(True)
    m.set_load_torque_nm(0.4)
    amplitude = 2e6  # counts
    for c in range(300):
        w = 1.0 / (50 * CYCLE_S)  # rad/s of the cosine profile
        target = amplitude * (1 - math.cos(w * c * CYCLE_S))
        m.set_csp_target(wrap_int32(int(target)), int(amplitude * w * math.sin(w * c * CYCLE_S)))
        m.step(CYCLE_S)
        trace.append((m.position_exact_counts, m.velocity_exact_rad_s, m.torque_nm, m.fault_code))
    m.quick_stop()
    for _ in range(100):
        m.step(0.0013)  # not a whole number of sub-steps
        trace.append((m.position_exact_counts, m.velocity_exact_rad_s, m.torque_nm, m.fault_code))
    return trace


def test_two_runs_are_identical() -> None:
    a = _scenario(DriveModel(DriveModelParams.table()))
    m = DriveModel(DriveModelParams.table())
    m.set_mode("pv")  # leave state behind, then reset
    m.step(0.01)
    m.reset()
    b = _scenario(m)
    assert a == b
    assert len(set(a)) > 350  # the scenario really moves ...
    assert all(f == 0 for *_, f in a)  # ... without a fault


def test_step_sizes_compose_exactly() -> None:
    def run(steps: list[float]) -> tuple[int, float, float]:
        m = enabled_model(DriveModelParams.hob_spindle(), "pv")
        m.set_pv_target(5_000_000)
        for dt in steps:
            m.step(dt)
        return m.time_ns, m.position_exact_counts, m.velocity_exact_rad_s

    whole = run([0.002] * 10)
    parts = run([0.00025] * 80)
    assert whole == parts
    odd = run([0.0013] * 10)
    assert odd[0] == 13_000_000  # the remainder sub-step keeps time exact


OPS = st.one_of(
    st.tuples(st.just("mode"), st.sampled_from(["off", "csp", "csv", "pv", "homing", "quick_stop"])),
    st.tuples(st.just("enable"), st.booleans()),
    st.tuples(st.just("csv"), st.integers(-(2**27), 2**27)),
    st.tuples(st.just("pv"), st.integers(-(2**27), 2**27)),
    st.tuples(st.just("csp"), st.integers(-(2**31), 2**31 - 1)),
    st.tuples(st.just("fault"), st.integers(1, 0xFFFF)),
    st.tuples(st.just("clear"), st.just(0)),
    st.tuples(st.just("home"), st.just(0)),
    st.tuples(st.just("step"), st.sampled_from([0.00025, 0.001, 0.002, 0.0037])),
)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(name=st.sampled_from(sorted(PRESETS)), ops=st.lists(OPS, min_size=1, max_size=40))
def test_invariants_hold_for_any_command_sequence(name: str, ops: list[tuple[str, object]]) -> None:
    p = PRESETS[name]
    m = DriveModel(p)
    m.set_interpolation_period_s(CYCLE_S)
    for op, arg in ops:
        if op == "mode":
            m.set_mode(str(arg))
        elif op == "enable":
            m.set_enabled(bool(arg))
        elif op == "csv":
            m.set_csv_target(int(arg))  # type: ignore[call-overload]
        elif op == "pv":
            m.set_pv_target(int(arg))  # type: ignore[call-overload]
        elif op == "csp":
            m.set_csp_target(int(arg))  # type: ignore[call-overload]
        elif op == "fault":
            m.inject_fault(int(arg))  # type: ignore[call-overload]
        elif op == "clear":
            m.clear_fault()
        elif op == "home" and m.mode == "homing":
            m.start_homing()
        elif op == "step":
            for _ in range(5):
                m.step(float(arg))  # type: ignore[arg-type]
                assert abs(m.velocity_exact_rad_s) <= p.velocity_limit_rad_s
                assert abs(m.torque_nm) <= p.torque_limit_nm
                exact = m.position_exact_counts
                assert m.position_unwrapped_counts == math.floor(exact)
                assert m.position_counts == wrap_int32(math.floor(exact))
                assert -(2**31) <= m.position_counts < 2**31
                assert m.angle_rad * p.counts_per_rev / TWO_PI == pytest.approx(exact, abs=1e-6)
                if m.target_reached:
                    assert m.power_stage_on
                if not m.power_stage_on:
                    assert m.torque_nm == 0.0
