"""Re-cutting and correcting: a stored tooth-gap phase, measure-and-correct infeed from the
setup sheet's span calculation, the phase measured by a tooth-gap sensor, and referencing
through the drives' CiA 402 homing mode; all end to end on the embedded simulators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job
from hobsync.controller.errors import ProfileError
from hobsync.controller.kinematics.shop import infeed_from_span_mm
from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.runtime.coupling import CouplingState
from hobsync.controller.runtime.machine import MachineRuntime, sim_axis
from hobsync.controller.runtime.runner import JobRunner, RunOptions
from hobsync.controller.runtime.sensors import DriveInputToothGapSensor, SimulatedToothGapProbe
from hobsync.simulators.drive_model import params_for
from tests.helpers.runtime import DATA, run

STORED_PHASE_DEG = 4.321  #: job.phase_deg of spur-two-cuts-phase.toml
SPAN_EXCESS_MM = 0.06  #: the measured span is this much above the target: 0.088 mm deeper


def law_at_zero_deg(runner: JobRunner, arrays: dict[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
    """The coupling law's table angle at B = Y = Z = 0 from the *actual* positions of the
    record (the hobbing relation of kinematics.hobbing, not the gearbox), modulo one pitch."""
    rel = runner.plan.rel
    c = np.radians(arrays["act_C"][rows]) - (
        float(rel.k_b) * np.radians(arrays["act_B"][rows])
        + rel.k_y_rad_per_mm * arrays["act_Y"][rows]
        + rel.k_z_rad_per_mm * arrays["act_Z"][rows]
    )
    return np.degrees(c) % (360.0 / runner.job.gear.teeth)


def phase_distance_deg(a: np.ndarray | float, b: float, pitch: float) -> np.ndarray:
    d = (np.asarray(a) - b) % pitch
    return np.minimum(d, pitch - d)


def tol_deg(runner: JobRunner) -> float:
    """The fine window as a table angle: the engaged table is inside it."""
    return runner.ctx.monitors.fine_um / runner.ctx.monitors.um_per_table_deg()


@pytest.fixture(scope="module")
def two_cuts(tmp_path_factory: pytest.TempPathFactory):
    job = load_job(DATA / "spur-two-cuts-phase.toml")
    target = job.gear.span_mm(job.gear.span_teeth())
    res, runner, arrays, meta, events = run(
        job,
        tmp_path_factory.mktemp("two_cuts"),
        options={"measured_span_mm": target + SPAN_EXCESS_MM},
    )
    assert res.completed, res.stop_reason
    return res, runner, arrays, meta, events


def rows_of(arrays: dict[str, np.ndarray], phase: str, cut: int | None = None) -> np.ndarray:
    rows = arrays["phase"] == PHASE_CODES[phase]
    if cut is not None:
        rows &= arrays["cut"] == cut
    return rows


def test_stored_phase_aligns_the_table_before_cutting(two_cuts) -> None:
    res, runner, arrays, _meta, events = two_cuts
    pitch = 360.0 / runner.job.gear.teeth
    # the engaged table is at the stored phase (actual positions) already on the infeed of
    # the first cut, before the hob enters the part, and stays there in both passes
    engaged = arrays["coupling"] == CouplingState.ENGAGED.value
    for rows in (
        rows_of(arrays, "infeed", 0) & engaged,
        rows_of(arrays, "cut", 0) & engaged,
        rows_of(arrays, "cut", 1) & engaged,
    ):
        assert rows.sum() > 20
        got = law_at_zero_deg(runner, arrays, rows)
        assert phase_distance_deg(got, STORED_PHASE_DEG, pitch).max() < tol_deg(runner)
    assert phase_distance_deg(res.phase_deg, STORED_PHASE_DEG, pitch) < 1e-5
    engage = next(e for e in events if e["kind"] == "engage")
    assert engage["phase_deg"] == STORED_PHASE_DEG


def test_measure_and_correct_moves_the_finishing_pass(two_cuts) -> None:
    res, runner, arrays, meta, events = two_cuts
    gear = runner.job.gear
    dx = infeed_from_span_mm(gear, gear.span_mm(gear.span_teeth()) + SPAN_EXCESS_MM)
    # too thick by 0.06 mm over the span: X goes in by 0.06 / (2 sin 20 deg) = 0.0877 mm
    assert dx == pytest.approx(-SPAN_EXCESS_MM / (2 * np.sin(np.radians(20.0))), rel=1e-9)
    assert res.infeed_correction_mm == pytest.approx(dx)
    rough, finish = rows_of(arrays, "cut", 0), rows_of(arrays, "cut", 1)
    assert np.allclose(arrays["cmd_X"][rough], runner.plan.x_touch - 0.8, atol=1e-4)  # not corrected
    assert np.allclose(arrays["cmd_X"][finish], runner.plan.x_touch - 1.0 + dx, atol=1e-4)
    # the drive went there: the actual X of the finishing pass is the corrected depth
    assert np.median(arrays["act_X"][finish]) == pytest.approx(runner.plan.x_touch - 1.0 + dx, abs=2e-3)
    assert meta["infeed_correction_mm"] == pytest.approx(dx)
    ev = next(e for e in events if e["kind"] == "infeed_correction")
    assert ev["dx_mm"] == pytest.approx(dx) and ev["measured_span_mm"] == pytest.approx(
        gear.span_mm(gear.span_teeth()) + SPAN_EXCESS_MM
    )


def test_axes_are_homed_through_the_drives_homing_mode(two_cuts) -> None:
    res, runner, arrays, _meta, events = two_cuts
    assert set(res.homed) == {"B", "C", "X", "Y", "Z"}
    ref = rows_of(arrays, "reference")
    # every drive ran its homing search: the linear axes at the simulator's homing speed
    # (15 rad/s of the motor on a 10 mm lead), inside the reference phase
    for letter in ("X", "Z"):
        params = params_for(sim_axis(runner.job.machine.axes[letter]))
        v_search = params.homing_speed_rad_s / (2 * np.pi) * 10.0
        assert np.abs(arrays[f"vel_{letter}"][ref]).max() == pytest.approx(v_search, rel=0.05)
    homed = {e["axis"]: e for e in events if e["kind"] == "reference"}
    assert all(homed[x]["homed"] is True for x in "BCXYZ")
    # the drive's zero is the home position: after homing and the move back, X and Z are at
    # their home (max_position), and the first approach cycle starts there
    first_approach = int(np.argmax(arrays["phase"] == PHASE_CODES["approach"]))
    for letter in ("X", "Z"):
        home = runner.job.machine.axes[letter].max_position
        assert arrays[f"act_{letter}"][first_approach] == pytest.approx(home, abs=0.005)
        # the search ended past the switch (beyond the soft limit) before the move back
        assert np.nanmax(arrays[f"act_{letter}"][ref]) > home + 0.02
    # homing ends before the cyclic mode is used: no alarm, nothing commanded into a homing axis
    assert not res.alarms


def test_phase_from_a_tooth_gap_sensor(tmp_path: Path) -> None:
    """Re-cutting a pre-cut gear: the probe sees the gear's teeth while C turns slowly with
    the hob stopped and X clear; the controller takes the gap centres and engages there."""
    pitch = 12.0
    probe = SimulatedToothGapProbe(teeth=30, precut_phase_deg=7.777, offset_deg=123.4, speed_deg_per_s=24.0)
    res, runner, arrays, meta, events = run("spur.toml", tmp_path, options={"tooth_gap_sensor": probe})
    assert res.completed, res.stop_reason
    edge_tol = probe.speed_deg_per_s * runner.period_s / 2  # each edge is within one cycle's travel / 2
    assert phase_distance_deg(res.phase_measured_deg, 7.777, pitch) <= edge_tol
    assert phase_distance_deg(res.phase_deg, res.phase_measured_deg, pitch) < 1e-5
    # the measuring move: hob stopped, X at clearance, C turning past at most 3.5 pitches
    meas = rows_of(arrays, "measure_phase")
    # sampled once per cycle until two whole gaps were seen, then C ramped down
    assert 100 < probe.samples <= meas.sum()
    assert np.abs(arrays["vel_B"][meas]).max() < 1.0
    assert arrays["act_X"][meas].min() >= runner.plan.x_clear - 0.01
    turned = arrays["act_C"][meas].max() - arrays["act_C"][meas].min()
    assert 2 * pitch * 0.5 < turned <= 3.5 * pitch + 0.01
    # the measurement comes before the hob turns and the coupling engages
    order = [e["kind"] for e in events if e["kind"] in ("phase_measured", "engage", "engaged")]
    assert order == ["phase_measured", "engage", "engaged"]
    ev = next(e for e in events if e["kind"] == "phase_measured")
    assert len(ev["gap_centres_deg"]) == 2
    assert all(abs(w - 0.5 * pitch) <= 2 * edge_tol for w in ev["gap_widths_deg"])
    # the cut runs at the measured phase (actual positions of the record)
    cut = rows_of(arrays, "cut", 0) & (arrays["coupling"] == CouplingState.ENGAGED.value)
    got = law_at_zero_deg(runner, arrays, cut)
    assert phase_distance_deg(got, 7.777, pitch).max() <= edge_tol + tol_deg(runner)
    assert meta["result"]["phase_measured_deg"] == pytest.approx(res.phase_measured_deg)


def test_sensor_refusals_before_any_motion() -> None:
    """A stored phase and a sensor exclude each other; the drive-input sensor is not wired
    yet; a correction that would leave the last cut shallower than the one before is
    refused.  All before the machine is opened (no bus traffic)."""
    job = load_job(DATA / "spur-two-cuts-phase.toml")
    rt = MachineRuntime(job.machine)
    probe = SimulatedToothGapProbe(teeth=30, precut_phase_deg=1.0)
    with pytest.raises(ProfileError, match=r"job\.phase_deg: a stored phase and a tooth-gap sensor"):
        JobRunner(job, rt, RunOptions(tooth_gap_sensor=probe))
    spur = load_job(DATA / "spur.toml")
    with pytest.raises(ProfileError, match="0x60FD bit 16 of axis C: not wired"):
        JobRunner(spur, MachineRuntime(spur.machine), RunOptions(tooth_gap_sensor=DriveInputToothGapSensor()))
    with pytest.raises(ProfileError, match=r"speed_deg_per_s must be in \(0, 240\]"):
        JobRunner(
            spur,
            MachineRuntime(spur.machine),
            RunOptions(
                tooth_gap_sensor=SimulatedToothGapProbe(teeth=30, precut_phase_deg=0, speed_deg_per_s=500)
            ),
        )
    # measured span 0.2 mm too small (too thin): dX = +0.29 mm would make the finishing cut
    # 0.71 mm deep, less than the roughing cut's 0.8 mm
    target = job.gear.span_mm(job.gear.span_teeth())
    with pytest.raises(ProfileError, match=r"cuts\[1\].depth_mm: the correction dX = \+0.29"):
        JobRunner(job, rt, RunOptions(measured_span_mm=target - 0.2))
    assert not rt.buses and not rt.simulators  # nothing was opened
