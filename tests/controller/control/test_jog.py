"""Jogs: Z while coupled (in a feed hold, the table follows through the A' terms, as FANUC's
helical compensation does in manual mode), and the uncoupled jogs of the ready machine with
their limits.  Positions come from the simulated drives' actuals in the record."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.state import BadCommand, CommandRefused
from hobsync.controller.inspect import inspect_record
from hobsync.controller.record.format import COUPLING_STATES
from tests.helpers.control import in_cut, operate, rows_between
from tests.helpers.runtime import DATA

JOB = load_job(Path(__file__).parent / "data" / "helical-full.toml")
JOG_MM = 0.5  #: up, against the down feed: the hob goes back over flank it has cut


def _feed_held(c) -> bool:
    return c.runner.ctx.feed_held


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("jog")
    plain = operate(JOB, tmp, [], name="plain")
    refused: list[str] = []

    def jog_while_held(c) -> None:
        for axis, dist in (("X", 1.0), ("C", 1.0), ("B", 1.0)):
            with pytest.raises(CommandRefused) as info:
                c.jog(axis, dist)
            refused.append(info.value.reason)
        c.jog("Z", JOG_MM)
        with pytest.raises(CommandRefused, match="a jog is in progress"):
            c.jog("Z", JOG_MM)

    def try_resume(c) -> None:
        with pytest.raises(CommandRefused, match="a jog is in progress"):
            c.resume()

    def jog_done(c) -> bool:
        ctx = c.runner.ctx
        return ctx.jog is None and not ctx.jogging and ctx.feed_held

    jogged = operate(
        JOB,
        tmp,
        [
            (in_cut(0.5), lambda c: c.hold()),
            (_feed_held, jog_while_held),
            (lambda c: c.runner.ctx.jogging, try_resume),
            (jog_done, lambda c: c.resume()),
        ],
        name="jogged",
    )
    return plain, jogged, refused


def test_jog_z_while_coupled_the_table_follows(runs) -> None:
    _, jogged, refused = runs
    arrays, _, events = jogged.record()
    ctl = jogged.ctl
    rows = rows_between(arrays, events, "jog", "resume")
    i = np.flatnonzero(rows)
    # Z went up by the jog, the coupling stayed engaged, the sync error in the fine window
    d_z = arrays["act_Z"][i[-1]] - arrays["act_Z"][i[0]]
    assert d_z == pytest.approx(JOG_MM, abs=1e-3)
    assert (arrays["coupling"][rows] == COUPLING_STATES.index("engaged")).all()
    fine = ctl.machine.monitor["sync_fine_um"]
    assert np.abs(arrays["sync_error_um"][rows]).max() < fine
    # the table followed Z through the differential term: from the actual positions,
    # dC - K_B dB = K_Z dz (what is left is far below a micrometre at the pitch circle);
    # without the term the table would be off by dz * tan(beta) = 182 um at the pitch circle
    plan = ctl.runner.plan
    d_b = arrays["act_B"][i[-1]] - arrays["act_B"][i[0]]
    d_c = arrays["act_C"][i[-1]] - arrays["act_C"][i[0]]
    k_z_deg_per_mm = math.degrees(plan.rel.k_z_rad_per_mm)
    # the machine axes' senses: docs/sign-conventions.md (Z up +, the gearbox in machine units)
    expected = float(plan.rel.k_b) * d_b + k_z_deg_per_mm * d_z
    r_p = JOB.gear.pitch_radius_mm
    off_um = abs(d_c - expected) * math.pi / 180.0 * r_p * 1000.0
    share_um = abs(k_z_deg_per_mm * d_z) * math.pi / 180.0 * r_p * 1000.0
    assert share_um > 100.0, "the jog did not need the differential term"
    assert off_um < 0.5
    # the refusals said why
    assert all("does not jog with the coupling engaged" in why for why in refused)


def test_the_helix_after_a_coupled_jog(runs) -> None:
    """The hob went back 0.5 mm over the flank and cut on from there: the same class, the
    same lead, and a helix no worse than without the jog.  (Had the table not followed Z
    through the differential term, the re-cut stretch would sit dz * tan(beta) = 182 um
    off the helix.  It comes out better, not equal: the hob dwelling there shaved the
    feed scallops of the coarse 4 mm/rev feed, measured F_beta 24.0 -> 19.1 um.)"""
    plain, jogged, _ = runs
    ref = inspect_record(plain.records[-1])
    ins = inspect_record(jogged.records[-1])
    assert ins.overall_class == ref.overall_class
    s_ref = ref.measurement.summary()["worst"]
    s_ins = ins.measurement.summary()["worst"]
    assert s_ins["F_b"] < s_ref["F_b"] + 0.5
    assert ins.measurement.helix_angle_deg == pytest.approx(ref.measurement.helix_angle_deg, abs=1e-3)


def test_ready_jogs_and_their_limits(tmp_path: Path) -> None:
    """After the job (ready, uncoupled): X, Y, Z jog; the table and the hob do not; soft
    limits and the blank hold; Z only with X at clearance; the machine has no A."""
    job = load_job(DATA / "spur.toml")
    seen: dict[str, object] = {}

    def ready(c) -> bool:
        return c.jobs_ended > 0 and c.state.value == "ready"

    def jogs(c) -> None:
        plan = c.runner.plan
        seen["x0"] = c.runner.ctx.motion["X"].p
        seen["z0"] = c.runner.ctx.motion["Z"].p
        x_lim = c.rt.axes["X"].config.max_position
        cases = [
            (("B", 1.0), CommandRefused, "does not jog"),
            (("C", 1.0), CommandRefused, "does not jog"),
            (("A", 1.0), BadCommand, "no axis 'A'"),
            (("Q", 1.0), BadCommand, "no axis 'Q'"),
            (("X", math.inf), BadCommand, "finite"),
            (("X", x_lim + 10.0 - seen["x0"]), CommandRefused, "soft limits"),
            (("X", plan.x_touch - 0.5 - seen["x0"]), CommandRefused, "would enter the blank"),
        ]
        for (axis, dist), exc, why in cases:
            with pytest.raises(exc, match=why):
                c.jog(axis, dist)
        c.jog("X", -2.0)  # towards the blank, still outside its tip

    def x_moved(c) -> bool:
        return c.runner.activity is None and abs(c.runner.ctx.motion["X"].p - (seen["x0"] - 2.0)) < 1e-3

    def z_refused_then_x_out(c) -> None:
        seen["x1"] = c.rt.axes["X"].act
        with pytest.raises(CommandRefused, match="only with X at its clearance"):
            c.jog("Z", 1.0)
        c.jog("X", 2.0)

    def x_back(c) -> bool:
        return c.runner.activity is None and abs(c.runner.ctx.motion["X"].p - seen["x0"]) < 1e-3

    def z_jog(c) -> None:
        c.jog("Z", 1.0)

    def z_moved(c) -> bool:
        return c.runner.activity is None and abs(c.runner.ctx.motion["Z"].p - (seen["z0"] + 1.0)) < 1e-3

    def running(c) -> None:
        seen["z1"] = c.rt.axes["Z"].act
        seen["state"] = c.status()["state"]

    run = operate(
        job,
        tmp_path,
        [(ready, jogs), (x_moved, z_refused_then_x_out), (x_back, z_jog), (z_moved, running)],
    )
    assert seen["x1"] == pytest.approx(seen["x0"] - 2.0, abs=2e-3)  # the drive's actual
    assert seen["z1"] == pytest.approx(seen["z0"] + 1.0, abs=2e-3)
    assert seen["state"] == "ready"
    assert run.ctl.last_result["completed"] is True


def test_no_jog_while_running(tmp_path: Path) -> None:
    job = load_job(DATA / "spur.toml")
    why: list[str] = []

    def try_jog(c) -> None:
        with pytest.raises(CommandRefused) as info:
            c.jog("Z", 1.0)
        why.append(str(info.value))

    operate(job, tmp_path, [(in_cut(0.2), try_jog)])
    assert why == ["jog refused in state running: legal only in hold, ready"]
