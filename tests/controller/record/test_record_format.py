"""The record format: round trip, the recorder's temporary-name contract, validation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.errors import ProfileError
from hobsync.controller.inspect.synthetic import gear_meta, hob_meta
from hobsync.controller.record.format import (
    REQUIRED_ARRAYS,
    gear_and_hob,
    read_events,
    read_record,
    record_files,
    write_record,
)
from tests.helpers.inspect_scenarios import HOB_RH, helical


def _arrays(n: int = 5) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    out = {name: rng.normal(size=n) for name in REQUIRED_ARRAYS}
    out["t_s"] = np.arange(n) * 0.002
    return out


def _meta() -> dict:
    return {
        "gear": gear_meta(helical()),
        "hob": hob_meta(HOB_RH),
        "job": {},
        "machine": {},
        "cycle_s": 0.002,
        "swivel_deg": -17.7,
    }


def test_round_trip_with_events(tmp_path: Path) -> None:
    arrays, meta = _arrays(), _meta()
    meta["job"] = {"x": float("nan")}  # non-finite meta values become null, not invalid JSON
    npz = write_record(
        tmp_path / "run1", arrays, meta, events=[{"t_s": 0.0, "kind": "start", "message": "go"}]
    )
    assert npz == tmp_path / "run1.npz"
    got, m = read_record(tmp_path / "run1")
    assert set(got) == set(arrays)
    for k, v in arrays.items():
        np.testing.assert_array_equal(got[k], v)
        assert got[k].dtype == np.float64
    assert m["swivel_deg"] == -17.7 and m["job"] == {"x": None}
    assert read_events(tmp_path / "run1.npz") == [{"t_s": 0.0, "kind": "start", "message": "go"}]
    gear, hob = gear_and_hob(m, "run1")
    ref = helical()
    assert hob == HOB_RH
    assert (gear.teeth, gear.helix_angle_deg, gear.hand, gear.face_width_mm) == (
        30,
        20.0,
        ref.hand,
        ref.face_width_mm,
    )
    assert gear.tip_radius_mm == pytest.approx(ref.tip_radius_mm) and gear.root_radius_mm == pytest.approx(
        ref.root_radius_mm
    )


def test_exact_npz_name_for_the_recorder(tmp_path: Path) -> None:
    # the runtime's recorder writes NAME.npz.tmp.npz and renames it; no events file appears
    tmp = tmp_path / "job.npz.tmp.npz"
    assert write_record(tmp, _arrays(), _meta()) == tmp
    assert tmp.is_file() and not record_files(tmp)[1].exists()
    assert [p.name for p in tmp_path.iterdir()] == [tmp.name]


def test_folder_record(tmp_path: Path) -> None:
    folder = tmp_path / "cut7"
    folder.mkdir()
    write_record(folder / "cut7.npz", _arrays(), _meta())
    arrays, _ = read_record(folder)
    assert arrays["t_s"].size == 5


def test_every_problem_is_reported(tmp_path: Path) -> None:
    arrays = _arrays()
    del arrays["act_Z"]
    arrays["act_B"][2] = np.nan
    arrays["t_s"][3] = arrays["t_s"][2]
    meta = _meta()
    del meta["swivel_deg"]
    meta["cycle_s"] = -1.0
    path = tmp_path / "bad.npz"
    np.savez(path, meta_json=np.array(json.dumps(meta)), extra=np.zeros(4), **arrays)
    with pytest.raises(ProfileError) as exc:
        read_record(path)
    keys = {p.key for p in exc.value.problems}
    assert keys == {
        "arrays.act_Z",
        "arrays.act_B",
        "arrays.t_s",
        "arrays.extra",
        "meta.swivel_deg",
        "meta.cycle_s",
    }
    assert all(p.file == str(path) for p in exc.value.problems)


def test_missing_record_and_unequal_arrays(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="no such record"):
        read_record(tmp_path / "nothing")
    arrays = _arrays()
    arrays["act_C"] = np.zeros(3)
    with pytest.raises(ValueError, match="unequal lengths"):
        write_record(tmp_path / "x", arrays, _meta())


def test_bad_gear_in_meta_names_the_key() -> None:
    meta = _meta()
    meta["gear"]["teeth"] = 0
    meta["gear"]["colour"] = "red"
    with pytest.raises(ProfileError) as exc:
        gear_and_hob(meta, "rec")
    assert {p.key for p in exc.value.problems} == {"meta.gear.teeth", "meta.gear.colour"}
