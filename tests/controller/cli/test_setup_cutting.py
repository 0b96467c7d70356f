"""``hobsync setup JOB``: the process data of each cut, checked against hand formulas from
the profiles' own numbers (rpm, v_c = pi d_a0 n, Z feed = f n_table, the pass over the face
plus an approach and an overrun, the time = pass / feed)."""

from __future__ import annotations

import json
import math

import pytest

from hobsync.controller.cli import main


def _setup(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    assert main(["setup", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_the_cutting_data_of_a_two_cut_job(capsys) -> None:
    s = _setup(capsys, "example-helical-rh")
    teeth, starts, d_a0_mm, face_mm = 30, 1, 55.0, 20.0  # the gear's and the hob's profiles
    # the approach: the hob's contact half-length at the deepest cut, along the swivelled
    # axis, plus 1 mm of safety (docs/runtime.md)
    depth_mm = 4.5
    cos_swivel = math.cos(math.radians(s["swivel_angle_deg"]))
    approach_mm = math.sqrt(depth_mm * (d_a0_mm - depth_mm)) / cos_swivel + 1.0
    total_s = 0.0
    for cut, (hob_rpm, f_mm_per_rev) in zip(s["cuts"], ((400.0, 2.0), (500.0, 1.0)), strict=True):
        table_rpm = hob_rpm * starts / teeth
        assert cut["hob_rpm"] == hob_rpm and cut["table_rpm"] == pytest.approx(table_rpm)
        assert cut["cutting_speed_m_per_min"] == pytest.approx(math.pi * d_a0_mm * hob_rpm / 1000)
        assert cut["feed_mm_per_min"] == pytest.approx(f_mm_per_rev * table_rpm)
        assert cut["approach_mm"] == pytest.approx(approach_mm) == cut["overrun_mm"]
        assert (cut["z_start_mm"], cut["z_end_mm"]) == pytest.approx((face_mm + approach_mm, -approach_mm))
        time_s = (face_mm + 2 * approach_mm) / (f_mm_per_rev * table_rpm) * 60
        assert cut["time_s"] == pytest.approx(time_s)
        total_s += time_s
    assert s["time_per_part_s"] == pytest.approx(total_s) == s["time_total_s"]
    assert s["cuts"][1]["x_depth_mm"] == pytest.approx(s["center_distance_mm"])  # full depth
    assert s["cuts"][0]["x_depth_mm"] == pytest.approx(s["center_distance_mm"] + 0.5)


def test_the_time_of_a_part_loop(capsys, tmp_path) -> None:
    one = _setup(capsys, "example-quick")
    assert one["parts"] == 1 and one["time_total_s"] == pytest.approx(one["time_per_part_s"])
    loop = tmp_path / "loop.toml"
    loop.write_text('[job]\nextends = "example-quick"\nparts = 3\n')
    three = _setup(capsys, str(loop))
    assert three["parts"] == 3 and three["time_per_part_s"] == pytest.approx(one["time_per_part_s"])
    assert three["time_total_s"] == pytest.approx(3 * one["time_per_part_s"])


def test_a_gear_and_hob_pair_has_no_cutting_data(capsys) -> None:
    s = _setup(capsys, "--gear", "spur-m2-z30", "--hob", "hob-m2-1start-rh")
    assert "cuts" not in s and "time_total_s" not in s


def test_the_table_is_printed(capsys) -> None:
    assert main(["setup", "example-quick"]) == 0
    out = capsys.readouterr().out
    assert "Cutting data" in out and "155.5" in out and "cutting time per part 39.6 s" in out


def _cut_job(tmp_path, speed: str):
    p = tmp_path / "vc.toml"
    p.write_text(
        '[job]\nextends = "example-quick"\n[[cuts]]\ndepth_mm = 4.5\nfeed_mm_per_rev = 2.0\n' + speed + "\n"
    )
    return p


def test_a_cut_given_by_its_cutting_speed(capsys, tmp_path) -> None:
    by_rpm = _setup(capsys, "example-quick")["cuts"][0]
    v_c = 120.0
    s = _setup(capsys, str(_cut_job(tmp_path, f"cutting_speed_m_per_min = {v_c}")))
    cut = s["cuts"][0]
    rpm = 1000 * v_c / (math.pi * 55.0)  # the hob's outside diameter
    assert cut["hob_rpm"] == pytest.approx(rpm) and cut["cutting_speed_m_per_min"] == pytest.approx(v_c)
    assert cut["table_rpm"] == pytest.approx(rpm / 30)
    assert cut["time_s"] == pytest.approx(by_rpm["time_s"] * 900 / rpm)


@pytest.mark.parametrize(
    ("speed", "rule"),
    [
        ("hob_speed_rpm = 900.0\ncutting_speed_m_per_min = 150.0", "got both"),
        ("", "got neither"),
    ],
)
def test_exactly_one_speed(capsys, tmp_path, speed: str, rule: str) -> None:
    assert main(["check", str(_cut_job(tmp_path, speed))]) == 2
    err = capsys.readouterr().err
    assert "cuts[0]: give exactly one of hob_speed_rpm and cutting_speed_m_per_min" in err and rule in err


def test_a_cutting_speed_too_fast_is_told_the_highest(capsys, tmp_path) -> None:
    assert main(["check", str(_cut_job(tmp_path, "cutting_speed_m_per_min = 1500.0"))]) == 2
    err = capsys.readouterr().err
    # the built-in machine: B 1500 rpm, C 40 rpm; z30, 1 start: the hob at most 1200 rpm
    highest = 1200 * math.pi * 55.0 / 1000
    assert "cuts[0].cutting_speed_m_per_min" in err and f"at most 1200 rpm = {highest:.4g} m/min" in err
