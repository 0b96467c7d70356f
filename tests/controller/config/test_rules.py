"""``hobsync check`` refuses every job that ``hobsync run`` would refuse for machine
reasons, with the same problem, and both exit 2 before anything moves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.loader import builtin_dir
from hobsync.controller.config.plan import JobPlan
from hobsync.controller.config.profiles import load_job
from hobsync.controller.config.rules import job_problems
from hobsync.controller.errors import ProfileError

QUICK = builtin_dir("jobs") / "example-quick.toml"
MACHINE = builtin_dir("machines") / "generic-5axis-sim.toml"


def job_file(tmp_path: Path, text: str, name: str = "job.toml") -> Path:
    """``example-quick`` with ``text`` appended or substituted (references made absolute)."""
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def quick_with(tmp_path: Path, old: str, new: str) -> Path:
    text = QUICK.read_text(encoding="utf-8")
    assert old in text
    return job_file(tmp_path, text.replace(old, new))


def quick_on_machine(tmp_path: Path, machine_text: str, job_extra: str = "") -> Path:
    """``example-quick`` (plus ``job_extra`` keys in [job]) on a modified copy of the
    built-in machine."""
    drive = builtin_dir("drives") / "hobsync-cia402-csp.toml"
    (tmp_path / "m.toml").write_text(
        machine_text.replace('drive = "hobsync-cia402-csp"', f'drive = "{drive}"'), encoding="utf-8"
    )
    quick = QUICK.read_text(encoding="utf-8").replace('machine = "generic-5axis-sim"', 'machine = "m.toml"')
    return job_file(
        tmp_path, quick.replace('feed_direction = "down"', f'feed_direction = "down"\n{job_extra}')
    )


def check_and_run(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    """stderr of ``check`` and of ``run`` (both must exit 2)."""
    assert main(["check", str(path)]) == 2
    check_err = capsys.readouterr().err
    assert main(["run", str(path), "--record", str(path.with_suffix(""))]) == 2
    run_err = capsys.readouterr().err
    assert not path.with_suffix(".npz").exists(), "run must refuse before it records or moves"
    return check_err, run_err


def test_hob_speed_above_the_table_max_speed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = quick_with(tmp_path, "hob_speed_rpm = 900.0", "hob_speed_rpm = 1400.0")
    check_err, run_err = check_and_run(path, capsys)
    rule = (
        r"cuts\[0\]\.hob_speed_rpm: 1400 rpm turns the table at 46\.67 rpm, above axes\.C\.max_speed "
        r"40 rpm of .*generic-5axis-sim\.toml: at most 1200 rpm"
    )
    assert re.search(rule, check_err), check_err
    assert re.search(rule, run_err), run_err
    assert "Traceback" not in check_err + run_err


def test_feed_above_the_z_max_speed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = QUICK.read_text(encoding="utf-8").replace("feed_mm_per_rev = 2.0", "feed_mm_per_rev = 100.0")
    path = job_file(tmp_path, text.replace("hob_speed_rpm = 900.0", "hob_speed_rpm = 1200.0"))
    check_err, run_err = check_and_run(path, capsys)
    for err in (check_err, run_err):
        assert re.search(r"cuts\[0\]\.feed_mm_per_rev: 4000\.0 mm/min is above axes\.Z\.max_speed 3000", err)
        assert "at most 75 mm/rev at 1200 rpm" in err


def test_hob_shift_beyond_the_hob_length(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = quick_with(tmp_path, 'feed_direction = "down"', 'feed_direction = "down"\nhob_shift_mm = 1000.0')
    check_err, run_err = check_and_run(path, capsys)
    for err in (check_err, run_err):
        assert re.search(r"job\.hob_shift_mm: 1000 mm is beyond half the hob's length \(40 mm\)", err), err


def test_shift_between_parts_walks_off_the_hob(tmp_path: Path) -> None:
    path = quick_with(
        tmp_path,
        'feed_direction = "down"',
        'feed_direction = "down"\nparts = 3\nshift_between_parts_mm = 40.0',
    )
    with pytest.raises(
        ProfileError, match=r"job\.shift_between_parts_mm: the hob shift reaches Y = 80\.000 mm"
    ):
        load_job(path)


def test_hob_shift_beyond_the_y_travel(tmp_path: Path) -> None:
    text = MACHINE.read_text(encoding="utf-8").replace(
        "min_position = -60.0\nmax_position = 60.0", "min_position = -20.0\nmax_position = 20.0"
    )
    path = quick_on_machine(tmp_path, text, "hob_shift_mm = 30.0")
    with pytest.raises(ProfileError, match=r"axes\.Y\.max_position: 20 mm: the job needs Y up to 30\.000 mm"):
        load_job(path)


def test_diagonal_passes_move_y_by_their_length() -> None:
    job = load_job(builtin_dir("jobs") / "example-diagonal-crowned.toml")
    plan = JobPlan.of(job)
    walk = plan.y_walk()
    z0, z1 = plan.z_ends(0)
    assert walk[1] - walk[0] == pytest.approx(job.diagonal_shift_per_feed * (z1 - z0))
    assert len(walk) == 1 + job.parts * len(job.cuts) + (job.parts - 1)


def test_a_machine_without_y_refuses_a_hob_shift(tmp_path: Path) -> None:
    text = MACHINE.read_text(encoding="utf-8")
    no_y = text[: text.index("[axes.Y]")] + text[text.index("[axes.Z]") :]
    path = quick_on_machine(tmp_path, no_y, "hob_shift_mm = 5.0")
    with pytest.raises(ProfileError, match=r"job\.hob_shift_mm: 5 mm needs a Y \(shift\) axis"):
        load_job(path)


def test_dry_run_offset_is_checked_against_the_x_travel(tmp_path: Path) -> None:
    """The dry run's X offset is a run option: check passes, run --dry-run is refused."""
    text = MACHINE.read_text(encoding="utf-8").replace("max_position = 200.0", "max_position = 70.0")
    path = quick_on_machine(tmp_path, text)
    job = load_job(path)
    assert job_problems(job) == []
    problems = job_problems(job, dry_run=True)
    assert [p.key for p in problems] == ["axes.X.max_position"]
    assert "the job needs X up to" in problems[0].rule


def test_every_shipped_job_passes_the_rules() -> None:
    for path in sorted(builtin_dir("jobs").glob("*.toml")):
        assert job_problems(load_job(path, machine_rules=False)) == [], path.name
