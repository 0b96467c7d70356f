"""``hobsync setup``'s Sec. 5 rows take the shop's own values (and say when a row shows an
example instead); the infeed from a measured span is checked against the hand rule
dX = -(W - W_0) / (2 sin alpha_n)."""

from __future__ import annotations

import json
import math

import pytest

from hobsync.controller.cli import main


def _shop(capsys, *args: str) -> dict:
    assert main(["setup", "example-quick", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_without_values_the_rows_are_marked_examples(capsys) -> None:
    s = _shop(capsys)
    assert all(row["example"] for row in s["shop"].values())


def test_the_shops_values(capsys) -> None:
    nominal = _shop(capsys)
    w0 = nominal["gear"]["span_mm"]
    s = _shop(
        capsys,
        "--span-measured",
        f"{w0 + 0.05}",
        "--center-distance-change",
        "0.03",
        "--shaft-angle-error",
        "-0.5",
        "--resharpened-od",
        "54.2",
    )
    sh = s["shop"]
    assert not any(row["example"] for row in sh.values())
    # a span 0.05 mm too big: the teeth are too thick; X goes in by W error / (2 sin alpha_n)
    assert sh["infeed_from_span"]["span_error_mm"] == pytest.approx(0.05)
    by_hand_mm = -0.05 / (2 * math.sin(math.radians(20)))
    assert sh["infeed_from_span"]["infeed_correction_mm"] == pytest.approx(by_hand_mm)
    # the backlash row is linear in dD: three times the example's 0.01 mm
    ex, mine = nominal["shop"]["backlash"], sh["backlash"]
    assert mine["normal_thickness_change_mm"] == pytest.approx(3 * ex["normal_thickness_change_mm"], rel=1e-6)
    assert sh["wrong_shaft_angle"]["shaft_angle_error_deg"] == -0.5
    assert sh["resharpened_hob"]["new_outside_diameter_mm"] == 54.2
    assert sh["resharpened_hob"]["lead_angle_deg"] > sh["resharpened_hob"]["old_lead_angle_deg"]


@pytest.mark.parametrize(
    ("option", "value", "rule"),
    [
        ("--span-measured", "-1", "must be > 0 mm"),
        ("--resharpened-od", "70", "below the hob's outside diameter"),
        ("--shaft-angle-error", "nan", "must be in [-10, 10] deg"),
        ("--center-distance-change", "9", "must be in [-5, 5] mm"),
    ],
)
def test_bad_values_exit_2(capsys, option: str, value: str, rule: str) -> None:
    assert main(["setup", "example-quick", option, value]) == 2
    err = capsys.readouterr().err
    assert option in err and rule in err and "Traceback" not in err


def test_the_1_11_row_reads_as_an_equality(capsys) -> None:
    assert main(["setup", "--gear", "spur-m2-z30", "--hob", "hob-m2-1start-lh"]) == 0
    out = capsys.readouterr().out
    assert "30.000000000 =" in out and out.count("30.000000000") == 2 and "-30.000000000" not in out
