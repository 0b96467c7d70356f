"""An ideal trajectory gives the nominal gear; deliberate errors are found
and sized against an independent prediction (the kinematics core and the setup sheet)."""

from __future__ import annotations

import math

import pytest

from hobsync.controller.inspect import Inspection, inspect_arrays
from hobsync.controller.inspect import synthetic as sy
from hobsync.controller.kinematics.hobbing import hobbing_relation
from hobsync.controller.kinematics.shop import design_center_distance_mm, generated_thickness
from tests.helpers.inspect_scenarios import FAST, HOB_RH, helical, ideal, spur

# feed marks of the default 1 mm/rev pass: f^2 sin(a_n) / (4 d_a0), um
SCALLOP_UM = 1000 * 1.0**2 * math.sin(math.radians(20.0)) / (4 * HOB_RH.outside_diameter_mm)


def _inspect(arrays: dict, meta: dict) -> Inspection:
    return inspect_arrays(arrays, meta, FAST)


@pytest.fixture(scope="module")
def helical_ideal() -> Inspection:
    return _inspect(*ideal(helical()))


@pytest.mark.parametrize("gear_kind", ["spur", "right", "left"])
def test_ideal_trajectory_gives_the_nominal_gear(gear_kind: str, helical_ideal: Inspection) -> None:
    from hobsync.controller.kinematics.helicoid import Hand

    if gear_kind == "right":
        gear, ins = helical(), helical_ideal
    else:
        gear = spur(6.0) if gear_kind == "spur" else helical(Hand.LEFT)
        ins = _inspect(*ideal(gear))
    s = ins.measurement.summary()
    n = ins.measurement.nominal
    assert s["teeth"] == gear.teeth
    assert s["hand"] == n["hand"]
    assert s["helix_angle_deg"] == pytest.approx(n["helix_angle_deg"], abs=1e-4)
    if gear.is_spur:
        assert s["lead_mm"] is None
    else:
        assert s["lead_mm"] == pytest.approx(gear.lead_mm, rel=1e-5)
    # only feed marks add material: never less than nominal, at most two scallops per flank
    assert 0 <= s["span_mm"]["mean"] - n["span_mm"] < 2 * SCALLOP_UM / 1000
    assert 0 <= s["thickness_mm"]["mean"] - n["thickness_mm"] < 2 * SCALLOP_UM / 1000
    assert ins.overall_class < 2
    assert s["phase_vs_command_um"] == 0.0


def test_ratio_off_by_one_count_per_hob_revolution() -> None:
    gear = spur(20.0)
    arrays, meta = ideal(gear)
    base = _inspect(arrays, meta).measurement.summary()
    bad = _inspect(sy.with_ratio_error(arrays, 1.0), meta).measurement.summary()
    # the table drifts one count per hob turn; the hob crosses L_beta in L_beta / f table turns
    z_lo, z_hi = 1.0, gear.face_width_mm - 1.0  # L_beta = b - 2 min(5 % b, m_n)
    hob_turns = (z_hi - z_lo) / 1.0 * gear.teeth / HOB_RH.starts
    expected_um = hob_turns * 2 * math.pi / sy.table_counts_per_rev() * gear.base_radius_mm * 1000
    for flank in ("left", "right"):
        drift = bad["flanks"][flank]["f_Hb_mean"] - base["flanks"][flank]["f_Hb_mean"]
        assert abs(drift) == pytest.approx(expected_um, rel=0.05)
    # opposite flanks lean the same way round the gear: opposite material signs
    assert bad["flanks"]["left"]["f_Hb_mean"] * bad["flanks"]["right"]["f_Hb_mean"] < 0
    assert bad["teeth"] == gear.teeth and bad["hand"] == "spur"


def test_wrong_sign_on_the_helical_differential() -> None:
    gear = helical()
    arrays, meta = sy.ideal_record(gear, HOB_RH, sy.PassSpec(k_z_sign=-1))
    ins = _inspect(arrays, meta)
    s = ins.measurement.summary()
    assert s["hand"] == "left"  # the gear was meant to be right-hand
    assert s["helix_angle_deg"] == pytest.approx(-gear.helix_angle_deg, abs=0.01)
    assert not s["teeth_intact"]  # the hob's thread is inclined the other way: it cuts the teeth away
    assert ins.overall_class > 11


def test_eccentric_table_10um(helical_ideal: Inspection) -> None:
    gear = helical()
    arrays, meta = ideal(gear)
    e_mm = 0.010
    ins = _inspect(sy.with_eccentric_table(arrays, meta["swivel_deg"], e_mm, phase_deg=30.0), meta)
    s, s0 = ins.measurement.summary(), helical_ideal.measurement.summary()
    # a displaced axis moves every flank by e sin(.) along its normal: 2e / cos(alpha_t) of arc at d
    fp_expected = 2 * e_mm * 1000 / math.cos(gear.transverse_pressure_angle_rad)
    assert s["worst"]["F_p"] == pytest.approx(fp_expected, abs=s0["worst"]["F_p"] + 0.2)
    assert s["runout_um"] == pytest.approx(2 * e_mm * 1000, abs=s0["runout_um"] + 1.0)
    assert s["worst"]["f_pt"] > 2 * s0["worst"]["f_pt"]
    assert ins.classes["F_p"] > helical_ideal.classes["F_p"]


def test_one_ms_latency_on_the_table(helical_ideal: Inspection) -> None:
    gear = helical()
    arrays, meta = ideal(gear)
    latency_s = 0.001
    ins = _inspect(sy.with_latency(arrays, "C", latency_s), meta)
    s, s0 = ins.measurement.summary(), helical_ideal.measurement.summary()
    rel = hobbing_relation(gear, HOB_RH)
    spec = sy.PassSpec()
    w_b = 2 * math.pi * spec.hob_speed_rpm / 60.0  # climb, down: dB/dt > 0
    v_z = -spec.feed_mm_per_rev * spec.hob_speed_rpm / 60.0 / gear.teeth
    dc_dt = float(rel.k_b) * w_b + rel.k_z_rad_per_mm * v_z
    # the table arrives late by dC/dt * latency: the teeth are cut that much further on
    assert s["phase_vs_command_um"] == pytest.approx(
        dc_dt * latency_s * gear.pitch_radius_mm * 1000, rel=1e-3
    )
    # at constant speed a latency is a pure phase: the flanks are unchanged
    for q in ("f_pt", "F_p", "F_a", "F_b"):
        assert s["worst"][q] == pytest.approx(s0["worst"][q], abs=0.05)


def test_wrong_swivel_keeps_the_involute_and_changes_the_thickness(helical_ideal: Inspection) -> None:
    gear = helical()
    arrays, meta = ideal(gear)
    err_deg = 1.0
    ins = _inspect(arrays, sy.with_swivel_error(meta, err_deg))
    s, s0 = ins.measurement.summary(), helical_ideal.measurement.summary()
    rel = hobbing_relation(gear, HOB_RH)
    d = design_center_distance_mm(gear, HOB_RH)
    sheet = (
        generated_thickness(gear, HOB_RH, rel.shaft_angle_rad + math.radians(err_deg), d).normal_thickness_mm
        - generated_thickness(gear, HOB_RH, rel.shaft_angle_rad, d).normal_thickness_mm
    )
    measured = s["thickness_mm"]["mean"] - s0["thickness_mm"]["mean"]
    assert abs(sheet) > 0.01  # a clearly visible change
    assert measured == pytest.approx(sheet, rel=0.01)
    # Sec. 5: still an involute of the same base cylinder, same lead
    assert s["worst"]["F_a"] == pytest.approx(s0["worst"]["F_a"], abs=0.05)
    assert abs(s["flanks"]["left"]["f_Ha_mean"] - s0["flanks"]["left"]["f_Ha_mean"]) < 0.05
    assert s["helix_angle_deg"] == pytest.approx(s0["helix_angle_deg"], abs=1e-4)
