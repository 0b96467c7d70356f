"""The honest inspection report (issue 13): the kinematic label, pitch and runout at several
face sections, the feed-mark depth, C_beta and twist, the helix resolution from the feed.
Every number against a hand formula (docs/inspection.md §4)."""

from __future__ import annotations

import argparse
import functools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.cli.inspect import register
from hobsync.controller.inspect import Inspection, InspectionParams, inspect_arrays
from hobsync.controller.inspect import synthetic as sy
from hobsync.controller.kinematics.hobbing import hobbing_relation
from hobsync.controller.record.format import write_record
from tests.helpers.inspect_scenarios import FAST, HOB_RH, helical, ideal, spur

#: a coarse feed keeps the records short; the resolution follows it
COARSE = sy.PassSpec(feed_mm_per_rev=2.0)


def _cli(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="hobsync")
    sub = p.add_subparsers(dest="command", required=True)
    register(sub)
    args = p.parse_args(argv)
    return int(args.handler(args))


@functools.cache
def _inspect(
    gear_kind: str, crowning_um: float = 0.0, per_feed: float = 8.0, diagonal: float = 0.0
) -> Inspection:
    gear = spur(10.0) if gear_kind == "spur" else helical(face_mm=10.0)
    spec = sy.PassSpec(feed_mm_per_rev=2.0, crowning_um=crowning_um, diagonal_shift_per_feed=diagonal)
    arrays, meta = sy.ideal_record(gear, HOB_RH, spec)
    return inspect_arrays(arrays, meta, InspectionParams(profile_points=7, helix_points_per_feed=per_feed))


def _scallop_um(gear_kind: str, feed_mm: float) -> float:
    """Hand formula: f^2 cos^2 A sin(alpha_t) / (8 rho), rho = the hob's reference radius
    (the records cut at the design centre distance, x = 0)."""
    gear = spur(10.0) if gear_kind == "spur" else helical(face_mm=10.0)
    a = hobbing_relation(gear, HOB_RH).swivel_angle_rad
    return feed_mm**2 * math.cos(a) ** 2 * math.sin(gear.transverse_pressure_angle_rad) / (8 * 25.0) * 1000


def test_the_labels_in_text_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays, meta = ideal(helical(), spec=COARSE)
    write_record(tmp_path / "rec", arrays, meta)
    assert _cli(["inspect", str(tmp_path / "rec"), "--json", "--profile-points", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"]["kind"] == "kinematic"
    not_modelled = " ".join(out["model"]["not_modelled"])
    for word in ("gashes", "form and pitch errors", "tip radius", "blank", "deflection", "thermal"):
        assert word in not_modelled
    # the keys records.js reads are still there
    iso = out["iso1328_2013"]
    assert {"classes", "overall_class", "tolerances_of_overall_class_um", "graded_by", "rounding"} <= set(iso)
    assert "runout_um" in out["summary"] and "worst" in out["summary"]
    assert len(out["face_sections"]["sections"]) == 5
    assert "feed marks" in out["face_sections"]["note"]
    assert out["modifications"]["measured"] is False
    assert out["settings"]["helix_points_per_feed_mark"] >= 8.0
    assert _cli(["inspect", str(tmp_path / "rec"), "--profile-points", "5"]) == 0
    text = capsys.readouterr().out
    assert "class is kinematic" in text and "not modelled: hob gashes" in text
    assert "incl. feed marks" in text and "face sections" in text
    # the feed per turn of the table as it turned (with the differential's share): 2.007
    assert re.search(r"feed-mark depth at 2\.00\d mm/rev: theory \d+\.\d\d um", text)
    assert "per feed mark" in text and "C_beta, twist: no crowning" in text


def test_helix_resolution_follows_the_feed() -> None:
    ins = _inspect("spur")
    st = ins.measurement.settings
    # L_beta = b - 2 min(5 % b, m_n) = 9 mm; 8 points per 2 mm mark: ceil(8 * 9 / 2) + 1 = 37
    assert st["helix_points"] == 37
    assert st["helix_points_per_feed_mark"] == pytest.approx(8.0, rel=1e-3)
    assert "at least 8 per feed mark" in st["helix_points_rule"]
    assert InspectionParams(helix_points=9).helix_points == 9  # still given explicitly when asked


def test_feed_mark_depth_against_the_hand_formula() -> None:
    # spur, 2 mm/rev, A = the hob's lead angle 2.2924 deg: 4 * cos^2 A * sin 20 / 200 mm
    hand = 4 * math.cos(math.radians(2.2924428)) ** 2 * math.sin(math.radians(20)) / 200 * 1000
    assert _scallop_um("spur", 2.0) == pytest.approx(hand, rel=1e-6)
    assert hand == pytest.approx(6.8296, abs=1e-3)
    fine = _inspect("spur", 0.0, 24.0).measurement.feed_marks
    assert fine["theory_um"] == pytest.approx(hand, rel=1e-4)
    # the measured helix undulation, 24 points per mark
    assert fine["measured_um"] == pytest.approx(hand, rel=0.02)
    # the default 8 points per mark: a sample falls at most 1/16 mark beside a ridge, (7/8)^2
    coarse = _inspect("spur").measurement.feed_marks
    assert (7 / 8) ** 2 * hand < coarse["measured_um"] <= 1.01 * hand
    assert coarse["measured_um"] == pytest.approx(hand, rel=0.05)
    # crowning is taken out before the marks are measured
    crowned = _inspect("spur", 20.0).measurement.feed_marks
    assert crowned["measured_um"] == pytest.approx(hand, rel=0.06)
    # helical: the derived formula is 11 % above the measured undulation of the test gear;
    # the measured ratio follows cos(beta) cos(beta_b) (an observation over beta 10..30 deg,
    # docs/inspection.md §4), not derived
    hel = _inspect("helical", 0.0, 12.0).measurement.feed_marks
    assert hel["theory_um"] == pytest.approx(_scallop_um("helical", hel["feed_mm_per_rev"]), rel=2e-3)
    gear = helical(face_mm=10.0)
    beta_b = math.atan(math.tan(gear.beta_rad) * math.cos(gear.transverse_pressure_angle_rad))
    observed = math.cos(gear.beta_rad) * math.cos(beta_b)
    assert hel["measured_um"] / hel["theory_um"] == pytest.approx(observed, rel=0.02)


def test_runout_and_pitch_at_every_face_section() -> None:
    gear = helical()
    arrays, meta = ideal(gear, spec=COARSE)
    base = inspect_arrays(arrays, meta, FAST).measurement
    e_mm = 0.010
    ecc = sy.with_eccentric_table(arrays, meta["swivel_deg"], e_mm, phase_deg=30.0)
    m = inspect_arrays(ecc, meta, FAST).measurement
    secs = m.face_sections["sections"]
    zs = [r["z_mm"] for r in secs]
    assert zs == pytest.approx(list(np.linspace(m.helix_z_mm[0], m.helix_z_mm[-1], 5)))
    share = base.face_sections["worst"]["F_r_um"]  # the feed marks' share on perfect motion
    share_fp = base.face_sections["worst"]["F_p_um"]
    assert share > 0.5  # 2 mm/rev: the marks show in a single plane's F_r
    for r in secs:
        # an eccentricity e moves the ball radially by 2e over a turn, in every plane
        assert r["F_r_um"] == pytest.approx(2 * e_mm * 1000, abs=share + 1.0)
        fp_hand = 2 * e_mm * 1000 / math.cos(gear.transverse_pressure_angle_rad)
        assert r["F_p_um"] == pytest.approx(fp_hand, abs=share_fp + 1.0)
    assert m.face_sections["worst"]["F_r_um"] == max(r["F_r_um"] for r in secs)


def test_a_single_planes_runout_on_perfect_motion_is_the_feed_marks() -> None:
    """The ball sits in a valley of the marks in one space and on a ridge in another: at one
    plane F_r is about the radial scallop f^2 cos^2 A / (8 rho) (spur)."""
    m = _inspect("spur").measurement
    radial = m.feed_marks["theory_radial_um"]
    assert radial == pytest.approx(_scallop_um("spur", 2.0) / math.sin(math.radians(20)), rel=1e-4)
    for r in m.face_sections["sections"]:
        assert 0.85 * radial < r["F_r_um"] <= 1.01 * radial
    # the marks' depth changes little from one tooth to the next: f_pt at a plane stays small
    assert all(r["f_pt_um"] < 0.2 * radial for r in m.face_sections["sections"])


def _crowning_hand_um(gear_kind: str, c_um: float, ins: Inspection) -> float:
    """C_beta from the plan's X(Z) = X - K u^2 (K = C / tan alpha_n, u = 2 (z - mid) / b):
    the hob of radius rho / cos^2 A rolling inside the parabola cuts it deeper by
    1 / (1 - 2 k rho'), k = 4 K / b^2; along the base tangent x sin(alpha_t); over L_beta."""
    gear = spur(10.0) if gear_kind == "spur" else helical(face_mm=10.0)
    a = hobbing_relation(gear, HOB_RH).swivel_angle_rad
    b = gear.face_width_mm
    k_mm = c_um / 1000 / math.tan(gear.alpha_n_rad)
    curv = 4 * k_mm / b**2
    deeper = 1 / (1 - 2 * curv * 25.0 / math.cos(a) ** 2)
    zs = ins.measurement.helix_z_mm
    return k_mm * 1000 * math.sin(gear.transverse_pressure_angle_rad) * ((zs[-1] - zs[0]) / b) ** 2 * deeper


def test_crowning_recovered_spur_and_no_twist() -> None:
    ins = _inspect("spur", 20.0)
    mods = ins.measurement.modifications
    assert mods["measured"] and mods["job"] == {"crowning_um": 20.0}
    hand = _crowning_hand_um("spur", 20.0, ins)
    assert hand == pytest.approx(17.10, abs=0.01)  # 15.22 um without the hob's radius
    for flank in ("right", "left"):
        assert mods["C_beta_um"][flank]["mean"] == pytest.approx(hand, rel=0.01)
        # a spur gear's contact lines run parallel to the axis: radial crowning does not twist it
        assert abs(mods["S_alpha_um"][flank]["mean"]) < 0.3
    assert ins.to_dict()["modifications"]["twist_sections_z_mm"] == pytest.approx([0.5, 9.5])


def test_crowning_twists_a_helical_gear() -> None:
    ins = _inspect("helical", 20.0)
    mods = ins.measurement.modifications
    hand = _crowning_hand_um("helical", 20.0, ins)
    c_r, c_l = mods["C_beta_um"]["right"]["mean"], mods["C_beta_um"]["left"]["mean"]
    # the spur derivation, applied to the helical gear, is 1.6 % short (docs/inspection.md §4)
    assert c_r == pytest.approx(hand, rel=0.03) and c_l == pytest.approx(hand, rel=0.03)
    s_r, s_l = mods["S_alpha_um"]["right"]["mean"], mods["S_alpha_um"]["left"]["mean"]
    assert s_r == pytest.approx(-s_l, rel=0.01) and abs(s_r) > 30  # opposite on the two flanks
    # e(s, z) = -C'(2 (z - mid - T s) / b)^2 gives S_alpha / C_beta = 8 T L_alpha dz / L_beta^2;
    # the contact-line offset T lies between cos(alpha_t) tan|A| and tan(beta_b)
    gear = helical(face_mm=10.0)
    m = ins.measurement
    l_a, l_b = m.roll_mm[-1] - m.roll_mm[0], m.helix_z_mm[-1] - m.helix_z_mm[0]
    t_meas = abs(s_r) / c_r * l_b**2 / (8 * l_a * l_b)
    at = gear.transverse_pressure_angle_rad
    a = abs(hobbing_relation(gear, HOB_RH).swivel_angle_rad)
    assert math.cos(at) * math.tan(a) < t_meas < math.tan(gear.beta_rad) * math.cos(at)


def test_a_diagonal_pass_with_a_perfect_hob_neither_crowns_nor_twists() -> None:
    ins = _inspect("helical", diagonal=0.5)
    mods = ins.measurement.modifications
    assert mods["measured"] and mods["job"] == {"diagonal_shift_per_feed": 0.5}
    crowned = _inspect("helical", 20.0).measurement.modifications
    for flank in ("right", "left"):
        # the hob's thread is the same all along: only the feed marks' noise is left
        assert abs(mods["C_beta_um"][flank]["mean"]) < 0.02 * crowned["C_beta_um"][flank]["mean"]
        assert abs(mods["S_alpha_um"][flank]["mean"]) < 0.02 * abs(crowned["S_alpha_um"][flank]["mean"])
    assert ins.measurement.summary()["teeth"] == 30
