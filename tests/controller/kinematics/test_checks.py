"""The shop warnings (:mod:`hobsync.controller.kinematics.checks`) on the cases a shop
knows: the textbook undercut limit (z_min = 2 / sin^2 alpha, 17.1 teeth at 20 deg), the tip
thickness against an involute traced point by point, the hunting tooth, the hob shift
range; and how ``hobsync setup`` and ``hobsync check`` report them."""

from __future__ import annotations

import json
import math

import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.loader import builtin_dir
from hobsync.controller.kinematics.checks import (
    hunting_tooth,
    pair_warnings,
    pointed_tip,
    shift_range,
    tip_thickness_mm,
    undercut,
    undercut_limit,
    working_zone_mm,
)
from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob


def gear(z: int, x: float = 0.0, beta_deg: float = 0.0) -> Gear:
    return Gear(2.0, z, beta_deg, Hand.RIGHT, 20.0, 10.0, profile_shift=x)


HOB = Hob(1, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)


def test_the_undercut_limit_of_the_standard_rack() -> None:
    z_min = 2 / math.sin(math.radians(20)) ** 2  # 17.097: 17 teeth undercut a little, 18 do not
    assert 17 < z_min < 18
    assert undercut(gear(17)) is not None and undercut(gear(18)) is None
    assert undercut(gear(4)) is not None and "x_min = 0.766" in undercut(gear(4)).message
    # a positive shift cures it: z 12 needs x >= 1 - 12 sin^2(20 deg) / 2 = 0.298
    assert undercut_limit(gear(12)) == pytest.approx(1 - 12 * math.sin(math.radians(20)) ** 2 / 2)
    assert undercut(gear(12, 0.29)) is not None and undercut(gear(12, 0.30)) is None
    # helical: the virtual number of teeth z / cos^3 beta is what counts (about): fewer teeth
    assert undercut(gear(15, 0.0, 30.0)) is None and undercut(gear(15)) is not None


def _tip_thickness_traced(g: Gear) -> float:
    """The spur tip thickness from the involute traced point by point: the flank point of
    roll angle t is r_b (cos t + t sin t, sin t - t cos t); bisection on its radius."""
    r_b, r_a, r = g.base_radius_mm, g.tip_radius_mm, g.pitch_radius_mm
    lo, hi = 0.0, 3.0
    for _ in range(200):
        t = (lo + hi) / 2
        if r_b * math.hypot(math.cos(t) + t * math.sin(t), math.sin(t) - t * math.cos(t)) < r_a:
            lo = t
        else:
            hi = t
    px, py = r_b * (math.cos(t) + t * math.sin(t)), r_b * (math.sin(t) - t * math.cos(t))
    polar = math.atan2(py, px)
    # the half tooth angle at the base circle: half the pitch-circle thickness + inv(alpha)
    alpha = math.acos(r_b / r)
    psi_b = g.normal_tooth_thickness_mm / (2 * r) + math.tan(alpha) - alpha
    return 2 * r_a * (psi_b - polar)


@pytest.mark.parametrize(("z", "x"), [(30, 0.0), (12, 0.5), (10, 0.8), (60, -0.3)])
def test_the_tip_thickness_against_the_traced_involute(z: int, x: float) -> None:
    g = gear(z, x)
    assert tip_thickness_mm(g) == pytest.approx(_tip_thickness_traced(g), abs=1e-6)


def test_a_pointed_tip() -> None:
    assert tip_thickness_mm(gear(30)) / 2.0 == pytest.approx(0.737, abs=0.001)  # 0.74 m at z 30, x 0
    assert pointed_tip(gear(30)) is None
    w = pointed_tip(gear(10, 0.8))
    assert w is not None and w.key == "gear.profile_shift" and "below 0.2 m_n = 0.400 mm" in w.message


def test_the_hunting_tooth() -> None:
    two = Hob(2, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)
    assert hunting_tooth(gear(31), two) is None and hunting_tooth(gear(30), HOB) is None
    w = hunting_tooth(gear(150), two)
    assert w is not None and "share the factor 2" in w.message and "every 2nd gap (75 of 150)" in w.message
    three = Hob(3, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)
    assert "factor 3" in hunting_tooth(gear(30), three).message


def test_the_shift_range_against_the_usable_hob_length() -> None:
    zone = working_zone_mm(HOB, 4.5)
    assert zone == pytest.approx(2 * math.sqrt(4.5 * 50.5))
    usable = 80.0 - zone
    assert shift_range(HOB, 4.5, [0.0, usable - 0.01]) is None
    w = shift_range(HOB, 4.5, [-1.0, usable])
    assert w is not None
    assert f"{usable + 1:.3f} mm is beyond the hob's usable length {usable:.3f} mm" in w.message


def test_a_clean_pair_has_no_warning() -> None:
    assert pair_warnings(gear(30), HOB) == []


def test_setup_and_check_report_the_warnings(capsys, tmp_path) -> None:
    g = tmp_path / "z8.toml"
    g.write_text(
        '[gear]\nnormal_module_mm = 2.0\nteeth = 8\nhelix_angle_deg = 0.0\nhand = "right"\n'
        "normal_pressure_angle_deg = 20.0\nface_width_mm = 10.0\n"
    )
    assert main(["setup", "--gear", str(g), "--hob", "hob-m2-1start-rh", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [w["code"] for w in out["warnings"]] == ["undercut"]
    assert main(["setup", "--gear", str(g), "--hob", "hob-m2-1start-rh", "--strict"]) == 2
    assert "warning: gear.profile_shift: undercut: 8 teeth" in capsys.readouterr().err
    job = tmp_path / "j.toml"
    job.write_text(  # 8 teeth: a slower hob keeps the table within the machine's 40 rpm
        f'[job]\nextends = "example-quick"\ngear = "{g}"\n'
        "[[cuts]]\ndepth_mm = 4.5\nfeed_mm_per_rev = 2.0\nhob_speed_rpm = 300.0\n"
    )
    assert main(["check", str(job)]) == 0
    assert "undercut" in capsys.readouterr().err
    assert main(["check", "--strict", str(job)]) == 2
    quick = builtin_dir("jobs") / "example-quick.toml"
    assert main(["check", "--strict", str(quick)]) == 0
