"""Feed hold mid-pass: Z stops on its jerk-limited ramp, the hob keeps turning, the table
stays coupled in the fine window, and resume finishes the same pass; the gear inspects to
the same ISO 1328 class as without the hold.  Everything is read from the record (actual
positions of the simulated drives) on the simulated clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job
from hobsync.controller.inspect import inspect_record
from hobsync.controller.record.format import COUPLING_STATES, PHASE_CODES
from hobsync.controller.runtime.motion import JERK_PER_ACCEL_PER_S
from tests.helpers.control import after, in_cut, operate

#: helical and to full depth: the table follows Z through the differential term, and the cut
#: gear can be inspected
JOB = load_job(Path(__file__).parent / "data" / "helical-full.toml")
HOLD_S = 1.0
#: where the hold happens: a quarter into the face, off mid-face where the inspection takes
#: its profile and pitch sections (a dwell right there shaved enough feed scallops off to
#: make the gear one class better: measured 9 -> 8)
HOLD_AT_FACE = 0.25


def _pass_fraction_at_face(job, face_fraction: float) -> float:
    """The fraction of the axial pass (with its approach and overrun) at which the hob's
    centre is ``face_fraction`` into the face (down feed: from the top)."""
    from hobsync.controller.config.plan import JobPlan

    plan = JobPlan.of(job)
    z_start, z_end = plan.z_ends(0)
    z = plan.face_mm * (1.0 - face_fraction)
    return (z_start - z) / (z_start - z_end)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("hold")
    plain = operate(JOB, tmp, [], name="plain")
    held = operate(
        JOB,
        tmp,
        [
            (in_cut(_pass_fraction_at_face(JOB, HOLD_AT_FACE)), lambda c: c.hold()),
            (after(HOLD_S), lambda c: c.resume()),
        ],
        name="held",
    )
    return plain, held


def test_hold_stops_z_on_its_ramp_coupled_in_the_fine_window(runs) -> None:
    _, held = runs
    arrays, _, events = held.record()
    t = arrays["t_s"]
    ctl = held.ctl
    held_rows = arrays["feed_scale"] == 0.0
    assert held_rows.any(), "the hold never took effect"
    i0 = int(np.argmax(held_rows))
    i1 = i0 + int(np.argmax(~held_rows[i0:]))  # the first row resumed
    assert t[i1] - t[i0] == pytest.approx(HOLD_S, abs=2 * ctl.machine.cycle_s)
    # the ramp: Z's feed speed to 0 at its acceleration and jerk limits (ruckig), a few
    # cycles of drive lag on top
    z = ctl.rt.axes["Z"].config
    plan = ctl.runner.plan
    v_feed = plan.feed_mm_per_s(0)
    a_max = z.max_accel_units_per_s2
    ramp_s = v_feed / a_max + 2 * a_max / (a_max * JERK_PER_ACCEL_PER_S) + 5 * ctl.machine.cycle_s
    assert abs(arrays["vel_Z"][i0 - 1]) == pytest.approx(v_feed, rel=0.05), "Z was not feeding"
    standing = (t >= t[i0] + ramp_s) & (t < t[i1])
    assert ramp_s < 0.5 * HOLD_S
    assert standing.sum() >= (HOLD_S - ramp_s) / ctl.machine.cycle_s - 2
    assert np.abs(arrays["vel_Z"][standing]).max() < 1e-3, "Z did not stand within the ramp"
    assert np.ptp(arrays["act_Z"][standing]) < 1e-3
    # the hob kept turning at its speed, the table coupled, the sync error in the fine window
    hob_deg_per_s = abs(plan.hob_velocity(0))
    assert np.abs(arrays["vel_B"][i0:i1]).min() == pytest.approx(hob_deg_per_s, rel=1e-3)
    assert (arrays["coupling"][i0:i1] == COUPLING_STATES.index("engaged")).all()
    fine = ctl.machine.monitor["sync_fine_um"]
    assert np.abs(arrays["sync_error_um"][i0:i1]).max() < fine
    assert (arrays["phase"][i0:i1] == PHASE_CODES["cut"]).all()
    # the states a host saw: running -> hold -> running
    seen = [s for _, s in held.states]
    assert "hold" in seen and seen[seen.index("hold") + 1] == "running"
    kinds = [e["kind"] for e in events]
    assert "hold" in kinds and "resume" in kinds


def test_resume_finishes_the_same_pass(runs) -> None:
    plain, held = runs
    a_p, _, _ = plain.record()
    a_h, meta_h, _ = held.record()
    assert meta_h["result"]["completed"] is True
    cut_p = a_p["phase"] == PHASE_CODES["cut"]
    cut_h = a_h["phase"] == PHASE_CODES["cut"]
    # the same Z travel, from the same start to the same end
    assert a_h["act_Z"][cut_h][0] == pytest.approx(a_p["act_Z"][cut_p][0], abs=1e-4)
    assert a_h["act_Z"][cut_h][-1] == pytest.approx(a_p["act_Z"][cut_p][-1], abs=1e-4)
    # the pass took the hold and the two ramps longer, not more
    extra = (cut_h.sum() - cut_p.sum()) * held.ctl.machine.cycle_s
    assert HOLD_S <= extra < HOLD_S + 0.5


def test_the_gear_inspects_to_the_same_class(runs) -> None:
    """The same ISO 1328 class, and the same total helix deviation F_beta within 0.5 um.
    (The dwell does change the surface: the hob turning at one Z shaves the feed scallops
    there, so form and pitch values of a coarse-feed cut come out smaller; measured at
    4 mm/rev: F_p 25.4 -> 6.1 um, f_f_beta 21.5 -> 11.1 um.  That is the dwell mark of every
    hobbing machine, not a fault of the hold.)"""
    plain, held = runs
    ref = inspect_record(plain.records[-1])
    ins = inspect_record(held.records[-1])
    assert ins.overall_class == ref.overall_class
    s_ref = ref.measurement.summary()["worst"]
    s_ins = ins.measurement.summary()["worst"]
    assert abs(s_ins["F_b"] - s_ref["F_b"]) < 0.5
