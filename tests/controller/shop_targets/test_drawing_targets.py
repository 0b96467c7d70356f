"""Drawing targets (docs/shop.md "Drawing targets"): the gear's span or over-balls target sets
the last cut's depth; a measured span corrects it; the events and the setup sheet show it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.plan import JobPlan, drawing_target, measured_correction_mm
from hobsync.controller.config.profiles import load_job
from hobsync.controller.errors import ProfileError
from hobsync.controller.kinematics.shop import over_balls_mm
from tests.helpers.runtime import run

DATA = Path(__file__).parent / "data"
SIN_A = math.sin(math.radians(20.0))
W0 = 21.505252410904  #: W_4 of m 2, z 30, 20 deg, x 0 (checked by hand in test_quality_loop.py)
AIM = 21.5 + (-0.04 - 0.08) / 2
DX_TARGET = (AIM - W0) / (2 * SIN_A)  #: dW = 2 dX sin(alpha_n): -0.095393 mm


def test_span_target_sets_the_last_cut() -> None:
    job = load_job(DATA / "spur-target-job.toml")
    t = drawing_target(job)
    assert t is not None and (t.kind, t.span_teeth) == ("span", 4) and t.aim_mm == pytest.approx(AIM)
    assert t.zero_backlash_mm(job.gear) == pytest.approx(W0, abs=1e-9)
    assert abs(DX_TARGET - -0.095393) < 1e-6
    plan = JobPlan.of(job)
    assert plan.target_offset_mm == pytest.approx(DX_TARGET, abs=1e-12)
    assert plan.depth_mm(0) == 4.0  # only the last cut
    assert plan.depth_mm(1) == pytest.approx(4.5 - DX_TARGET, abs=1e-12)
    assert plan.x_depth(1) == pytest.approx(plan.x_touch - 4.5 + DX_TARGET, abs=1e-12)


def test_measured_span_against_the_target_and_the_events(tmp_path: Path) -> None:
    job = load_job(DATA / "spur-target-job.toml")
    measured = AIM - 0.020  # 20 µm thin: X goes out by 0.020 / (2 sin 20 deg) = 0.029238 mm
    dx = measured_correction_mm(job, span_mm=measured)
    assert dx == pytest.approx(0.020 / (2 * SIN_A), abs=1e-12)
    assert dx == pytest.approx(0.029238, abs=1e-6)
    _res, _r, _arrays, meta, events = run(job, tmp_path, options={"measured_span_mm": measured})
    depth = 4.5 - DX_TARGET - dx
    cuts = [e["message"] for e in events if e["kind"] == "cut"]
    assert "depth 4 mm" in cuts[0] and f"depth {depth:g} mm" in cuts[1], cuts
    corr = next(e for e in events if e["kind"] == "infeed_correction")
    assert corr["dx_mm"] == pytest.approx(dx)
    assert meta["infeed_correction_mm"] == pytest.approx(dx)


def test_setup_sheet_shows_target_and_depth(capsys: pytest.CaptureFixture[str]) -> None:
    job = str(DATA / "spur-target-job.toml")
    assert main(["setup", job, "--json", "--span-measured", str(AIM + 0.01)]) == 0
    sheet = json.loads(capsys.readouterr().out)
    t = sheet["drawing_target"]
    assert t["aim_mm"] == pytest.approx(AIM) and t["dx_mm"] == pytest.approx(DX_TARGET)
    assert t["last_cut_depth_mm"] == pytest.approx(4.5 - DX_TARGET)
    assert sheet["cuts"][1]["depth_mm"] == pytest.approx(4.5 - DX_TARGET)
    assert sheet["cuts"][0]["depth_mm"] == 4.0
    assert t["span_measured_dx_mm"] == pytest.approx(-0.01 / (2 * SIN_A))
    assert main(["setup", job]) == 0
    out = capsys.readouterr().out
    assert "Drawing target: span W_4" in out and "4.5954" in out


def _job_with_gear(tmp_path: Path, gear_lines: str) -> Path:
    (tmp_path / "g.toml").write_text('[gear]\nextends = "spur-m2-z30"\nface_width_mm = 3.0\n' + gear_lines)
    job = (DATA / "spur-target-job.toml").read_text().replace("spur-target.toml", "g.toml")
    machine = (DATA / "../../runtime/data/test-5axis-sim.toml").resolve()
    job = job.replace("../../runtime/data/test-5axis-sim.toml", str(machine))
    (tmp_path / "j.toml").write_text(job)
    return tmp_path / "j.toml"


def test_over_balls_target(tmp_path: Path) -> None:
    from hobsync.controller.kinematics.helicoid import Gear, Hand

    g = Gear(2.0, 30, 0.0, Hand("right"), 20.0, 3.0, 0.0, None, None)
    m0 = over_balls_mm(g, 3.5)
    path = _job_with_gear(
        tmp_path, f"over_balls_target_mm = {m0:.6f}\nball_diameter_mm = 3.5\n"
        "over_balls_upper_mm = -0.05\nover_balls_lower_mm = -0.15\n"
    )
    plan = JobPlan.of(load_job(path))
    dx = plan.target_offset_mm
    # the thickness the last cut leaves, ds_n = 2 dX tan(alpha_n), gives the aim over the balls
    s = g.normal_tooth_thickness_mm + 2 * dx * math.tan(math.radians(20.0))
    assert over_balls_mm(g, 3.5, s) == pytest.approx(round(m0, 6) - 0.1, abs=1e-9)
    assert -0.1 < dx < 0  # deeper, by less than the M_dK change (dM/dX = 2 tan a dM/ds_n, about 1.4)


@pytest.mark.parametrize(
    ("lines", "key", "rule"),
    [
        ("span_target_mm = 21.5\nover_balls_target_mm = 65.0\nball_diameter_mm = 3.5\n",
         "gear.over_balls_target_mm", "not both"),
        ("span_target_mm = 21.5\nspan_upper_mm = -0.04\n", "gear.span_upper_mm", "or neither"),
        ("span_target_mm = 21.5\nspan_upper_mm = -0.08\nspan_lower_mm = -0.04\n", "gear.span_upper_mm",
         "below"),
        ("ball_diameter_mm = 3.5\n", "gear.ball_diameter_mm", "not given"),
        ("span_upper_mm = 0.0\nspan_lower_mm = -0.1\n", "gear.span_upper_mm", "not given"),
        ("over_balls_target_mm = 65.0\n", "gear.ball_diameter_mm", "required with gear.over_balls_target_mm"),
        ("span_target_mm = 21.5\nspan_teeth = 30\n", "gear.span_teeth", "below the tooth count"),
        ("span_target_mm = 22.5\n", "gear.span_target_mm", "more than 0.25 m_n"),  # W_3 or W_5 misread
        ("span_target_mm = 21.5\nspan_upper_mm = 0.5\nspan_lower_mm = 0.4\n", "gear.span_target_mm", "dX"),
    ],
)
def test_refused(tmp_path: Path, lines: str, key: str, rule: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = _job_with_gear(tmp_path, lines)
    with pytest.raises(ProfileError) as exc:
        load_job(path)
    hits = [p for p in exc.value.problems if p.key == key]
    assert hits and rule in hits[0].rule and hits[0].file.endswith("g.toml"), exc.value.problems
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err
