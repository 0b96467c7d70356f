"""The drives' own stop ramps (0x6085) are set so that the coupled axes, stopping on their
own, reach standstill together: each decelerates at its speed in the present cut over one
common stopping time.  The values change only from cut to cut (no RPDO traffic while a job
runs)."""

from __future__ import annotations

import pytest


def test_stop_ramps_share_one_stopping_time_and_stay_constant(run_job) -> None:
    seen: list[dict[str, int]] = []

    def watch(r, _cycle) -> None:
        ctx = r.ctx
        if ctx is not None and ctx.phase == "cut":
            seen.append({x: a.stop_decel_counts_per_s2 for x, a in ctx.axes.items()})

    res, runner, _arrays, _meta, _events = run_job("diagonal-crowned.toml", hooks=[watch])
    assert res.completed and seen
    assert all(s == seen[0] for s in seen), "a stop ramp changed during the pass"
    plan, ax = runner.plan, runner.ctx.axes
    t_stop = plan.stop_time_s
    decel = {x: seen[0][x] / abs(ax[x].per_unit) for x in ("B", "C", "Z", "Y")}  # deg/s^2, mm/s^2
    assert decel["B"] * t_stop == pytest.approx(abs(plan.hob_velocity(0)), rel=1e-6)
    assert decel["C"] * t_stop == pytest.approx(abs(plan.table_velocity(0)), rel=1e-6)
    assert decel["Z"] * t_stop == pytest.approx(plan.feed_mm_per_s(0), rel=1e-6)
    assert decel["Y"] * t_stop == pytest.approx(
        abs(runner.job.diagonal_shift_per_feed) * plan.feed_mm_per_s(0), rel=1e-6
    )
    # every coupled axis within its own acceleration limit
    for x in ("B", "C", "Z", "Y"):
        assert decel[x] <= ax[x].config.max_accel_units_per_s2 * (1 + 1e-9), x
    # X and A are not coupled: their own limit
    assert seen[0]["X"] == round(ax["X"].config.max_accel_units_per_s2 * abs(ax["X"].per_unit))
