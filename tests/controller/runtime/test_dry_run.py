"""The dry run: every axis moves through the whole job, coupled, but X stays clear of the
blank, so nothing is cut; the record says it was a dry run."""

from __future__ import annotations

import numpy as np

from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.runtime.coupling import CouplingState


def test_dry_run_moves_everything_and_cuts_nothing(run_job) -> None:
    res, runner, arrays, meta, events = run_job("spur.toml", options={"dry_run": True})
    assert res.completed, res.stop_reason
    job = runner.job
    clearance_x = runner.plan.x_touch + job.clearance_mm  # the real clearance position
    # once referenced (the machine frame exists from then on), X never came nearer than
    # the clearance: the hob tip never reached the blank's tip
    referenced = np.arange(arrays["t_s"].size) >= np.argmax(arrays["phase"] == PHASE_CODES["approach"])
    assert arrays["act_X"][referenced].min() >= clearance_x - 0.005
    assert arrays["cmd_X"][referenced].min() >= clearance_x - 2e-5  # one count: 1e-5 mm
    cut = arrays["phase"] == PHASE_CODES["cut"]
    assert np.allclose(arrays["cmd_X"][cut], clearance_x, atol=2e-5)  # "depth" 1 mm -> still clear
    # ... but everything else ran: the pass covered the face, coupled and in sync
    z = arrays["act_Z"][cut]
    assert z.max() >= runner.plan.face_mm and z.min() <= 0.0
    assert (arrays["coupling"][cut] == CouplingState.ENGAGED.value).all()
    assert res.sync["n"] > 500 and res.sync["max_um"] <= runner.ctx.monitors.fine_um
    # the record says dry run: meta, the start event, an event of its own
    assert meta["dry_run"] is True
    assert events[0]["kind"] == "start" and events[0]["dry_run"] is True
    assert any(e["kind"] == "dry_run" for e in events)


def test_dry_run_with_crowning_and_taper_stays_clear_by_construction(run_job) -> None:
    """Crowning and taper move X deeper at the face ends; the dry run's offset covers them,
    so X never comes nearer than the clearance anywhere on the pass (the record's meta has
    the positions to check against)."""
    res, runner, arrays, meta, _events = run_job("diagonal-crowned.toml", options={"dry_run": True})
    assert res.completed, res.stop_reason
    lo, hi = runner.plan.x_excursion_mm()
    assert hi - lo > 0.01  # the job's crowning and taper do move X
    clear = meta["x_touch_mm"] + runner.job.clearance_mm
    referenced = np.arange(arrays["t_s"].size) >= np.argmax(arrays["phase"] == PHASE_CODES["approach"])
    assert arrays["cmd_X"][referenced].min() >= clear - 2e-5
    assert arrays["act_X"][referenced].min() >= clear - 0.005


def test_dry_run_invariant_stops_an_x_that_moves_inside(run_job, at_cut_fraction) -> None:
    """Checked every cycle, not only in the summary: a dry run whose X is commanded inside
    the clearance (here by a hook, as a bug would) stops at once and retracts."""

    def push_in(r) -> None:
        r.ctx.motion["X"].move_to(r.ctx.t, r.plan.x_touch + 0.5)

    res, runner, arrays, meta, _events = run_job(
        "spur.toml", options={"dry_run": True}, hooks=[at_cut_fraction(0.3, push_in)]
    )
    assert not res.completed
    assert res.stop_reason is not None and res.stop_reason.startswith("dry_run: dry run: X at")
    clear = meta["x_touch_mm"] + runner.job.clearance_mm
    # stopped before the hob reached the blank's tip, and retracted
    assert arrays["act_X"][np.isfinite(arrays["act_X"])].min() > meta["x_touch_mm"]
    assert res.x_retracted and arrays["act_X"][-1] >= clear - 0.01
