"""End-to-end jobs on the embedded CiA 402 simulators, on the simulated clock."""

from __future__ import annotations

import numpy as np
import pytest

from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.runtime.coupling import CouplingState, LeaderSource


def phases_in_order(arrays: dict[str, np.ndarray]) -> list[str]:
    names = {v: k for k, v in PHASE_CODES.items()}
    seq: list[str] = []
    for code in arrays["phase"]:
        n = names[int(code)]
        if not seq or seq[-1] != n:
            seq.append(n)
    return seq


def test_spur_job_completes_in_sync(run_job) -> None:
    res, runner, arrays, meta, events = run_job("spur.toml")
    assert res.completed, res.stop_reason
    assert phases_in_order(arrays) == [
        "enable",
        "reference",
        "approach",
        "ramp_hob",
        "engage",
        "infeed",
        "cut",
        "retract",
        "hob_stop",
        "disengage",
        "done",
    ]
    # steady cutting inside the fine window, and the pass covered the whole face
    fine = runner.ctx.monitors.fine_um
    assert res.sync["n"] > 500 and res.sync["max_um"] <= fine
    cut = arrays["phase"] == PHASE_CODES["cut"]
    z = arrays["act_Z"][cut]
    assert z.max() >= runner.plan.face_mm and z.min() <= 0.0
    # X at the cutting depth during the pass, then back at clearance
    assert np.allclose(arrays["cmd_X"][cut], runner.plan.x_touch - 1.0, atol=1e-3)
    assert arrays["act_X"][-1] == pytest.approx(runner.plan.x_clear, abs=0.01)
    # the table turned with the hob at the exact ratio: C / B = -1/30 for this RH hob
    eng = (arrays["coupling"] == CouplingState.ENGAGED.value) & cut
    ratio = np.diff(arrays["act_C"][eng]).sum() / np.diff(arrays["act_B"][eng]).sum()
    assert ratio == pytest.approx(float(runner.plan.rel.k_b), rel=1e-5)
    assert meta["result"]["completed"] is True and meta["result"]["phase_deg"] is not None
    assert meta["swivel_deg"] == pytest.approx(runner.plan.swivel_deg)
    # no A axis: the operator sets the swivel by hand, a prompt (confirmed: unattended run)
    swivel = [e for e in events if e["kind"] == "prompt" and e["prompt_kind"] == "swivel"]
    assert len(swivel) == 1 and swivel[0]["values"]["A_deg"] == pytest.approx(
        runner.plan.swivel_deg, abs=1e-4
    )


def test_operator_stop_mid_cut(run_job, at_cut_fraction, check_stop) -> None:
    hook = at_cut_fraction(0.4, lambda r: r.request_stop("operator stop (test)"))
    res, runner, arrays, _meta, events = run_job("spur.toml", hooks=[hook])
    check_stop(res, runner, arrays, events)
    assert "operator stop (test)" in res.stop_reason


def law_residual_deg(runner, arrays, rows) -> np.ndarray:
    """C_act minus the hobbing relation of B_act, Y_act, Z_act (deg), offset removed:
    an independent check (from kinematics.hobbing, not the gearbox) of ratio and signs."""
    rel = runner.plan.rel
    c = np.radians(arrays["act_C"][rows])
    pred = (
        float(rel.k_b) * np.radians(arrays["act_B"][rows])
        + rel.k_y_rad_per_mm * arrays["act_Y"][rows]
        + rel.k_z_rad_per_mm * arrays["act_Z"][rows]
    )
    r = np.degrees(c - pred)
    return r - r[0]


def fine_deg(runner) -> float:
    """The fine window as a table angle, deg."""
    return runner.ctx.monitors.fine_um / runner.ctx.monitors.um_per_table_deg()


def cut_rows(arrays: dict[str, np.ndarray], cut: int) -> np.ndarray:
    return (
        (arrays["phase"] == PHASE_CODES["cut"])
        & (arrays["cut"] == cut)
        & (arrays["coupling"] == CouplingState.ENGAGED.value)
    )


def test_helical_rh_hob_rh_multicut_both_directions(run_job) -> None:
    res, runner, arrays, _meta, events = run_job("helical-rh-multicut.toml")
    assert res.completed, res.stop_reason
    assert res.sync["max_um"] <= runner.ctx.monitors.fine_um
    rough, finish = cut_rows(arrays, 0), cut_rows(arrays, 1)
    assert rough.sum() > 200 and finish.sum() > 200
    # roughing feeds down, finishing up; depths and hob speeds per cut
    assert np.diff(arrays["act_Z"][rough]).mean() < 0 < np.diff(arrays["act_Z"][finish]).mean()
    assert np.allclose(arrays["cmd_X"][rough], runner.plan.x_touch - 0.6, atol=1e-3)
    assert np.allclose(arrays["cmd_X"][finish], runner.plan.x_touch - 1.0, atol=1e-3)
    # climb both times: the hob turns against the feed, so it reverses between the cuts
    assert np.median(arrays["vel_B"][rough]) == pytest.approx(-runner.plan.hob_velocity(0) * -1, rel=1e-3)
    assert np.sign(np.median(arrays["vel_B"][rough])) == -np.sign(np.median(arrays["vel_B"][finish]))
    assert abs(np.median(arrays["vel_B"][finish])) == pytest.approx(800 * 6.0, rel=1e-3)
    # the helical differential is in: the table follows B and Z per the hobbing relation
    for rows in (rough, finish):
        assert np.abs(law_residual_deg(runner, arrays, rows)).max() < fine_deg(runner)
    assert runner.plan.rel.k_z_rad_per_mm != 0.0
    assert [e["message"].split(":")[0] for e in events if e["kind"] == "cut"] == [
        "cut 1/2 roughing",
        "cut 2/2 finishing",
    ]


def test_helical_lh_hob_rh_conventional(run_job) -> None:
    res, runner, arrays, _meta, _events = run_job("helical-lh-conventional.toml")
    assert res.completed, res.stop_reason
    assert res.sync["max_um"] <= runner.ctx.monitors.fine_um
    rows = cut_rows(arrays, 0)
    assert np.abs(law_residual_deg(runner, arrays, rows)).max() < fine_deg(runner)
    # conventional, feed down: the hob turns with the feed (dB/dt > 0 for dz/dt < 0 is climb)
    assert np.sign(np.median(arrays["vel_B"][rows])) == -1
    # opposite hands: the differential has the opposite sign of the RH gear's
    from hobsync.controller.config.profiles import load_gear, resolve_path
    from hobsync.controller.kinematics.hobbing import hobbing_relation

    rh = hobbing_relation(load_gear(resolve_path("helical-rh-m2-z30-b20", "gears")), runner.job.hob)
    assert np.sign(runner.plan.rel.k_z_rad_per_mm) == -np.sign(rh.k_z_rad_per_mm)
    assert abs(runner.plan.swivel_deg) > abs(np.degrees(rh.swivel_angle_rad))  # opposite hands swivel more


def test_diagonal_crowned_tapered(run_job) -> None:
    res, runner, arrays, _meta, _events = run_job("diagonal-crowned.toml")
    assert res.completed, res.stop_reason
    assert res.sync["max_um"] <= runner.ctx.monitors.fine_um
    rows = cut_rows(arrays, 0)
    z, y, x = arrays["cmd_Z"][rows], arrays["cmd_Y"][rows], arrays["cmd_X"][rows]
    # diagonal: Y = Y0 + 0.5 (Z - Z_start), and the table follows the shift term too
    z_start = runner.plan.z_ends(0)[0]
    assert np.allclose(y, -5.0 + 0.5 * (z - z_start), atol=2e-3)
    assert np.abs(law_residual_deg(runner, arrays, rows)).max() < fine_deg(runner)
    # crowning + taper: X(z) per the formula, deepest at the face ends
    b = runner.plan.face_mm
    xd = runner.plan.x_touch - 1.0
    for zz, xx in zip(z[::50], x[::50], strict=False):
        zc = min(max(zz, 0.0), b) - b / 2
        want = xd - 0.020 / np.tan(np.radians(20.0)) * (2 * zc / b) ** 2 + zc * np.tan(np.radians(0.5))
        assert xx == pytest.approx(want, abs=2e-3)
    assert x.min() < xd - 0.04  # the ends are cut deeper by C_b / tan(alpha_n) = 55 µm (minus taper)


def test_actual_value_coupling_job(run_job) -> None:
    """C follows the leaders' *actual* positions (FANUC/Siemens actual-value coupling): the job
    completes in sync, and the table's command is the EGB of the leaders' recorded actuals."""
    res, runner, arrays, _meta, _events = run_job("spur.toml", options={"coupling": "actual"})
    assert res.completed, res.stop_reason
    assert runner.ctx.coupling.source is LeaderSource.ACTUAL
    assert res.sync["n"] > 500 and res.sync["max_um"] <= runner.ctx.monitors.fine_um
    cut = arrays["phase"] == PHASE_CODES["cut"]
    eng = (arrays["coupling"] == CouplingState.ENGAGED.value) & cut
    ratio = np.diff(arrays["act_C"][eng]).sum() / np.diff(arrays["act_B"][eng]).sum()
    assert ratio == pytest.approx(float(runner.plan.rel.k_b), rel=1e-5)
