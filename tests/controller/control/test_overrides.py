"""Feed and hob overrides, read from the actual positions of the simulated drives.

* The hob override changes the hob speed; the table follows through the coupling with the
  exact ratio, and the axial feed follows the hob, so the feed per work revolution stays as
  programmed.
* The feed override scales the axial feed: the feed per work revolution scales with it.
* Both are limited by the machine profile's ``[overrides]`` and shown in the record.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.state import BadCommand
from hobsync.controller.record.format import PHASE_CODES
from tests.helpers.control import in_cut, operate
from tests.helpers.runtime import DATA

JOB = load_job(DATA / "spur.toml")  # spur: table = K_B * hob exactly (no differential)
HOB_OVERRIDE = 1.2
FEED_OVERRIDE = 0.5


def _steady(arrays: dict[str, np.ndarray], column: str, value: float, v_hob: float) -> np.ndarray:
    """Rows of the axial pass with ``column == value`` and the hob at ``v_hob`` (actual)."""
    cut = arrays["phase"] == PHASE_CODES["cut"]
    rows = cut & (arrays[column] == value) & (np.abs(np.abs(arrays["vel_B"]) - v_hob) < 1e-3 * v_hob)
    vz = arrays["vel_Z"]
    v_med = np.median(vz[rows])
    rows &= np.abs(vz - v_med) < 5e-3 * abs(v_med)  # Z at its feed, not ramping
    # the longest contiguous stretch
    i = np.flatnonzero(rows)
    runs = np.split(i, np.flatnonzero(np.diff(i) != 1) + 1)
    best = max(runs, key=len)
    out = np.zeros_like(rows)
    out[best] = True
    return out


def _ratios(arrays: dict[str, np.ndarray], rows: np.ndarray) -> tuple[float, float, float, float]:
    """(table travel deg, hob travel deg, feed per table revolution mm, hob speed deg/s)
    over ``rows``, from the actual positions at the first and the last of them."""
    i = np.flatnonzero(rows)
    assert i.size > 100, "too short a steady stretch"
    a, b = i[0], i[-1]
    assert (np.diff(i) == 1).all(), "the stretch is not contiguous"
    d_b = arrays["act_B"][b] - arrays["act_B"][a]
    d_c = arrays["act_C"][b] - arrays["act_C"][a]
    d_z = arrays["act_Z"][b] - arrays["act_Z"][a]
    dt = arrays["t_s"][b] - arrays["t_s"][a]
    return d_c, d_b, abs(d_z) / (abs(d_c) / 360.0), abs(d_b) / dt


@pytest.fixture(scope="module")
def hob_run(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("hob")
    return operate(JOB, tmp, [(in_cut(0.35), lambda c: c.set_override(hob=HOB_OVERRIDE))])


def test_hob_override_keeps_ratio_and_feed_per_revolution(hob_run) -> None:
    arrays, _, events = hob_run.record()
    plan = hob_run.ctl.runner.plan
    v_hob = abs(plan.hob_velocity(0))
    k_b = float(plan.rel.k_b)
    feed = JOB.cuts[0].feed_mm_per_rev
    before = _steady(arrays, "hob_override", 1.0, v_hob)
    after = _steady(arrays, "hob_override", HOB_OVERRIDE, HOB_OVERRIDE * v_hob)
    c0, b0, f0, v0 = _ratios(arrays, before)
    c1, b1, f1, v1 = _ratios(arrays, after)
    assert v0 == pytest.approx(v_hob, rel=1e-4)
    assert v1 == pytest.approx(HOB_OVERRIDE * v_hob, rel=1e-4), "the hob did not speed up"
    r_p = JOB.gear.pitch_radius_mm
    for d_c, d_b in ((c0, b0), (c1, b1)):
        # the table followed with the exact ratio starts/teeth: what is left over is the
        # sync error at the two ends of the stretch, far below a micrometre at the pitch circle
        assert abs(d_b) > 1000.0
        off_um = abs(d_c - k_b * d_b) * np.pi / 180.0 * r_p * 1000.0
        assert off_um < 0.5
    for f in (f0, f1):  # the feed per work revolution stays as programmed
        assert f == pytest.approx(feed, rel=2e-3)
    assert any(e["kind"] == "override" and "hob override 120%" in e["message"] for e in events)
    # within the machine's limits: the hob never above the B axis's speed limit
    b_max = hob_run.ctl.rt.axes["B"].config.max_speed_units_per_s
    assert np.abs(arrays["vel_B"]).max() <= b_max
    assert hob_run.ctl.last_result["completed"] is True


def test_feed_override_scales_the_feed(tmp_path: Path) -> None:
    run = operate(JOB, tmp_path, [(in_cut(0.35), lambda c: c.set_override(feed=FEED_OVERRIDE))])
    arrays, _, _ = run.record()
    plan = run.ctl.runner.plan
    v_hob = abs(plan.hob_velocity(0))
    feed = JOB.cuts[0].feed_mm_per_rev
    _, _, f0, _ = _ratios(arrays, _steady(arrays, "feed_scale", 1.0, v_hob))
    _, _, f1, _ = _ratios(arrays, _steady(arrays, "feed_scale", FEED_OVERRIDE, v_hob))
    assert f0 == pytest.approx(feed, rel=2e-3)
    assert f1 == pytest.approx(FEED_OVERRIDE * feed, rel=2e-3)
    # the record shows the override in force, and the hob did not change
    assert set(np.unique(arrays["hob_override"])) == {1.0}


BAD_OVERRIDES = [
    ({"feed": 1.6}, "feed override must be in [0, 1.5]"),
    ({"feed": -0.1}, "feed override must be in [0, 1.5]"),
    ({"hob": 0.4}, "hob override must be in [0.5, 1.2]"),
    ({"hob": 1.25}, "hob override must be in [0.5, 1.2]"),
    ({"hob": float("nan")}, "hob override must be in"),
    ({"feed": True}, "feed override must be in"),
]


def test_override_limits_come_from_the_machine_profile(tmp_path: Path) -> None:
    """Out of the machine profile's [overrides] limits: refused with the limits, nothing
    changes (the record shows the programmed feed and hob throughout)."""
    tried: list[str] = []

    def try_all(c) -> None:
        for kw, why in BAD_OVERRIDES:
            with pytest.raises(BadCommand) as info:
                c.set_override(**kw)
            assert why in str(info.value)
            tried.append(why)

    run = operate(JOB, tmp_path, [(in_cut(0.05), try_all)])
    arrays, _, _ = run.record()
    assert len(tried) == len(BAD_OVERRIDES)
    assert set(np.unique(arrays["feed_scale"][arrays["phase"] == PHASE_CODES["cut"]])) == {1.0}
    assert set(np.unique(arrays["hob_override"])) == {1.0}
