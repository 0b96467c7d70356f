"""``inspect_record`` refuses a record whose meta contradicts its motion, naming both: the
tooth count, the hand and the helix angle (measured) and the cycle (time steps), and a
gear the measurement cannot evaluate.  ``inspect_arrays`` grades whatever it is given."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hobsync.controller.cli import main
from hobsync.controller.errors import ProfileError
from hobsync.controller.inspect import inspect_arrays, inspect_record
from hobsync.controller.inspect.consistency import HELIX_TOL_DEG
from hobsync.controller.record.format import write_record
from tests.helpers.inspect_scenarios import FAST, HOB_RH, QUICK, helical, ideal, spur


def _write(tmp_path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], **gear: Any) -> Path:
    meta = copy.deepcopy(meta)
    meta["gear"].update(gear)
    write_record(tmp_path / "rec", arrays, meta)
    return tmp_path / "rec"


def _problem(rec: Path) -> tuple[str, str]:
    with pytest.raises(ProfileError) as exc:
        inspect_record(rec, FAST)
    assert len(exc.value.problems) == 1, exc.value
    p = exc.value.problems[0]
    assert p.file == str(rec.with_suffix(".npz"))
    return p.key, p.rule


def test_a_tooth_count_the_motion_does_not_cut_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    arrays, meta = ideal(helical(), HOB_RH, QUICK)
    rec = _write(tmp_path, arrays, meta, teeth=31)
    key, rule = _problem(rec)
    assert key == "meta.gear.teeth"
    # the spaces per turn are counted on the meta's (wrong) reference circle: near 30
    assert re.fullmatch(
        r"31, but the motion cuts 30 teeth \(tooth spaces per table turn (29\.99|30\.00)\d\d\)", rule
    )
    assert main(["inspect", str(rec), "--profile-points", "5", "--helix-points", "5"]) == 2  # was 0, class 12
    assert "meta.gear.teeth: 31, but the motion cuts 30 teeth" in capsys.readouterr().err
    # the measurement itself still grades what it is given
    bad = copy.deepcopy(meta)
    bad["gear"]["teeth"] = 31
    assert inspect_arrays(arrays, bad, FAST).measurement.teeth == 30


def test_the_hand_and_the_helix_angle_must_agree_with_the_cut(tmp_path: Path) -> None:
    arrays, meta = ideal(helical(), HOB_RH, QUICK)
    key, rule = _problem(_write(tmp_path, arrays, meta, hand="left"))
    assert key == "meta.gear.hand" and rule.startswith("left, but the motion cuts a right-hand helix (+20.")
    beta = 20.0 + 3 * HELIX_TOL_DEG
    key, rule = _problem(_write(tmp_path, arrays, meta, helix_angle_deg=beta))
    assert key == "meta.gear.helix_angle_deg" and rule.startswith(
        f"{beta:g}, but the motion cuts a helix of 2"
    )
    # within the tolerance: inspected (the measured angle is taken at the meta's reference circle)
    beta = 20.0 + HELIX_TOL_DEG / 4
    assert inspect_record(_write(tmp_path, arrays, meta, helix_angle_deg=beta), FAST).measurement.teeth == 30
    # a spur meta on a helical motion, and the other way round
    key, _ = _problem(_write(tmp_path, arrays, meta, helix_angle_deg=0.0))
    assert key == "meta.gear.helix_angle_deg"
    s_arrays, s_meta = ideal(spur(6.0), HOB_RH, QUICK)
    key, rule = _problem(_write(tmp_path, s_arrays, s_meta, helix_angle_deg=20.0, hand="right"))
    assert key == "meta.gear.helix_angle_deg" and "helix of 0.0000 deg" in rule


def test_the_cycle_must_be_the_time_step(tmp_path: Path) -> None:
    arrays, meta = ideal(helical(), HOB_RH, QUICK)
    m = copy.deepcopy(meta)
    m["cycle_s"] = 0.002
    write_record(tmp_path / "rec", arrays, m)
    key, rule = _problem(tmp_path / "rec")
    assert key == "meta.cycle_s" and rule == "0.002 s, but the time step of t_s is 0.05 s"
    # a skipped cycle (a step of two) is allowed; a step shorter than a cycle is not
    t = arrays["t_s"].copy()
    t[100:] += 0.05
    write_record(tmp_path / "skip", dict(arrays, t_s=t), meta)
    assert inspect_record(tmp_path / "skip", FAST).measurement.teeth == 30
    t = arrays["t_s"].copy()
    t[100:] -= 0.025
    write_record(tmp_path / "short", dict(arrays, t_s=t), meta)
    key, rule = _problem(tmp_path / "short")
    assert key == "meta.cycle_s" and "steps by 0.025 s at row 100" in rule


@pytest.mark.parametrize(
    ("change", "key", "words"),
    [
        ({"gear": {"teeth": 60}}, "meta.gear.tip_diameter_mm", "not above the base diameter"),
        ({"job": {"blank_diameter_mm": 1.0}}, "meta.job.blank_diameter_mm", "not above the base diameter"),
        ({"job": {"blank_diameter_mm": 1e9}}, "meta.job.blank_diameter_mm", "does not reach the top"),
        ({"gear": {"normal_pressure_angle_deg": 1e-300}}, "meta.gear", "nominal geometry cannot be computed"),
    ],
)
def test_a_gear_the_measurement_cannot_evaluate_is_refused_before_the_envelope(
    change: dict, key: str, words: str, tmp_path: Path
) -> None:
    """These raised math domain errors, ZeroDivisionError or MemoryError in the measurement."""
    arrays, meta = ideal(helical(), HOB_RH, QUICK)
    meta = json.loads(json.dumps(meta))
    for table, values in change.items():
        meta[table].update(values)
    write_record(tmp_path / "rec", arrays, meta)
    k, rule = _problem(tmp_path / "rec")
    assert k == key and words in rule
