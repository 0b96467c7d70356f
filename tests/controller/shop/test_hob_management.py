"""Hob management (docs/shop.md, "Hob management"): the state file, the shift strategies'
Y sequences, the state across two runs, the life limit, the ``hobsync hob`` commands.

Hand values of the test job (conftest): hob d_a0 = 55 mm, d0 = 50 mm, length 80 mm, one
start, cut 1 mm deep; gear z = 30, face 3 mm, feed 12 mm per table revolution.

* working zone 2 sqrt(1 x 54) = 14.6969 mm, usable length 80 - 14.6969 = 65.3031 mm, so the
  window is |Y| <= 32.6515 mm;
* swivel = lead angle, sin A = 1 x 2 / 50; approach sqrt(1 x 54) / cos A + 1 mm;
  pass length 3 + 2 approach;
* cutting path of one pass: pi x 55 mm x (pass / 12) table revs x 30 hob revs per table rev.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.plan import JobPlan
from hobsync.controller.config.profiles import load_job
from hobsync.controller.errors import ProfileError
from hobsync.controller.shop import hobstate
from hobsync.controller.shop.hobstate import HobState, load_state, save_state, state_dir
from tests.helpers.runtime import run

from .conftest import write_hob, write_job

HOB = "hob-m2-1start-rh"
HALF_WINDOW = (80.0 - 2 * math.sqrt(54.0)) / 2  # 32.6515 mm
COS_A = math.sqrt(1 - (2 / 50) ** 2)
PASS_MM = 3.0 + 2 * (math.sqrt(54.0) / COS_A + 1.0)
PATH_PER_PASS_M = math.pi * 55.0 * (PASS_MM / 12.0) * 30 / 1000.0


def test_hand_values_of_the_plan(tmp_path: Path) -> None:
    plan = JobPlan.of(load_job(write_job(tmp_path, 'strategy = "per_part"\nstep_mm = 10.0')))
    assert plan.shift_window_mm() == pytest.approx((-HALF_WINDOW, HALF_WINDOW), abs=1e-12)
    assert plan.pass_length_mm == pytest.approx(PASS_MM, abs=1e-12)


# -- strategies: Y sequences against hand computation ------------------------------------
def _walk(tmp_path: Path, shift: str, parts: int, extra: str = "") -> list[float]:
    return JobPlan.of(load_job(write_job(tmp_path, shift, parts=parts, extra=extra))).y_walk()


def test_per_part_wraps_at_the_end_of_the_usable_length(tmp_path: Path) -> None:
    walk = _walk(tmp_path, 'strategy = "per_part"\nstep_mm = 10.0', 6)
    # each part: its start, then its pass's end (no Y during the pass)
    starts = walk[::2]
    lo = -HALF_WINDOW
    assert starts == pytest.approx([0.0, 10.0, 20.0, 30.0, lo, lo + 10.0], abs=1e-12)  # 40 > 32.65: wrap
    assert walk[1::2] == pytest.approx(starts, abs=1e-12)


def test_per_part_downwards_wraps_to_the_high_end(tmp_path: Path) -> None:
    walk = _walk(tmp_path, 'strategy = "per_part"\nstep_mm = -20.0', 4, extra="hob_shift_mm = 5.0")
    assert walk[::2] == pytest.approx([5.0, -15.0, HALF_WINDOW, HALF_WINDOW - 20.0], abs=1e-12)


def test_every_n_parts(tmp_path: Path) -> None:
    walk = _walk(tmp_path, 'strategy = "every_n_parts"\nstep_mm = 5.0\nevery_parts = 2', 5)
    assert walk[::2] == pytest.approx([0.0, 0.0, 5.0, 5.0, 10.0], abs=1e-12)


def test_continuous_walks_during_the_pass(tmp_path: Path) -> None:
    walk = _walk(tmp_path, 'strategy = "continuous"\nstep_mm = 3.0', 3)
    assert walk == pytest.approx([0.0, 3.0, 3.0, 6.0, 6.0, 9.0], abs=1e-12)
    plan = JobPlan.of(load_job(write_job(tmp_path, 'strategy = "continuous"\nstep_mm = 3.0')))
    # feed down: Z runs from +(b/2 + ...) to below 0, so Y per Z is negative for a positive step
    assert plan.shift_per_feed(0) == pytest.approx(-3.0 / PASS_MM, rel=1e-12)


def test_diagonal_strategy(tmp_path: Path) -> None:
    """Feed down: each pass walks k (Z_end - Z_start) = -0.5 x pass length; the next part
    goes on from there, and the state's next start too."""
    path = write_job(tmp_path, 'strategy = "diagonal"', parts=3, extra="hob_shift_mm = 20.0")
    path.write_text(path.read_text() + "\n[diagonal]\nshift_per_feed = 0.5\n")
    walk = JobPlan.of(load_job(path)).y_walk()
    d = -0.5 * PASS_MM  # -9.85 mm per part
    assert walk == pytest.approx([20.0, 20 + d, 20 + d, 20 + 2 * d, 20 + 2 * d, 20 + 3 * d], abs=1e-9)


@pytest.mark.parametrize(
    ("shift", "extra", "key"),
    [
        ('strategy = "per_part"', "", "shift.step_mm"),
        ('strategy = "every_n_parts"\nstep_mm = 1.0', "", "shift.every_parts"),
        ('strategy = "diagonal"\nstep_mm = 1.0', "", "shift.step_mm"),
        ('strategy = "diagonal"', "", "shift.strategy"),
        (
            'strategy = "per_part"\nstep_mm = 1.0',
            "shift_between_parts_mm = 1.0",
            "job.shift_between_parts_mm",
        ),
        ('strategy = "per_part"\nstep_mm = 70.0', "", "shift.step_mm"),
        ('strategy = "sideways"', "", "shift.strategy"),
    ],
)
def test_bad_shift_tables_are_refused(tmp_path: Path, shift: str, extra: str, key: str) -> None:
    with pytest.raises(ProfileError) as exc:
        load_job(write_job(tmp_path, shift, extra=extra))
    assert key in [p.key for p in exc.value.problems], exc.value


# -- the state file ----------------------------------------------------------------------
def test_state_dir_resolution(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("HOBSYNC_STATE_DIR", raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    assert state_dir() == tmp_path / "xdg" / "hobsync"
    monkeypatch.delenv("XDG_STATE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert state_dir() == tmp_path / "home" / ".local" / "state" / "hobsync"
    monkeypatch.setenv("HOBSYNC_STATE_DIR", str(tmp_path / "env"))
    assert state_dir() == tmp_path / "env"
    assert state_dir(tmp_path / "opt") == tmp_path / "opt"


def test_round_trip_and_no_temporary_files(tmp_path: Path) -> None:
    s = HobState(HOB, shift_mm=-3.5, parts_on_position=2, parts_since_sharpening=7, cut_path_m=12.25)
    s.sharpened(54.2, "2026-12-01")
    s.parts_since_sharpening = 4
    for _ in range(3):
        save_state(tmp_path, s)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{HOB}.json"]
    back = load_state(tmp_path, HOB)
    assert back == s


def test_a_crash_mid_write_leaves_the_old_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    save_state(tmp_path, HobState(HOB, parts_since_sharpening=3))
    before = (tmp_path / f"{HOB}.json").read_bytes()

    def half_written(obj: object, f: object, **kw: object) -> None:
        f.write('{"format": 1, "hob": "')  # type: ignore[attr-defined]
        raise OSError("disk gone")

    monkeypatch.setattr(hobstate.json, "dump", half_written)
    with pytest.raises(OSError):
        save_state(tmp_path, HobState(HOB, parts_since_sharpening=4))
    monkeypatch.undo()
    monkeypatch.setattr(hobstate.os, "replace", lambda *a: (_ for _ in ()).throw(OSError("killed")))
    with pytest.raises(OSError):
        save_state(tmp_path, HobState(HOB, parts_since_sharpening=5))
    assert (tmp_path / f"{HOB}.json").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{HOB}.json"]
    assert load_state(tmp_path, HOB).parts_since_sharpening == 3


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("{not json", "(file)"),
        ("[]", "(file)"),
        ("parts_since_sharpening=-1", "parts_since_sharpening"),
        ("cut_path_m='x'", "cut_path_m"),
        ("shift_mm=float('nan')", "shift_mm"),
        ("hob='other'", "hob"),
        ("colour='red'", "colour"),
        ("sharpenings=[{'date': '2026-01-01'}]", "sharpenings[0]"),
    ],
)
def test_a_corrupt_state_is_refused_not_reset(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / f"{HOB}.json"
    if text[0] in "{[":
        path.write_text(text)
    else:
        data = HobState(HOB).to_json()
        name, _, value = text.partition("=")
        data[name] = eval(value)
        path.write_text(json.dumps(data))
    before = path.read_bytes()
    with pytest.raises(ProfileError) as exc:
        load_state(tmp_path, HOB)
    (problem,) = exc.value.problems
    assert (problem.file, problem.key) == (str(path), key)
    # a run is refused before anything moves, and the file is left as it was
    job = load_job(write_job(tmp_path, 'strategy = "per_part"\nstep_mm = 1.0'))
    with pytest.raises(ProfileError, match=key.replace("[", r"\[")):
        run(job, tmp_path, options={"state_dir": tmp_path})
    assert main(["hob", "status", HOB, "--state-dir", str(tmp_path)]) == 2
    assert main(["hob", "sharpened", HOB, "--od", "54", "--state-dir", str(tmp_path)]) == 2
    assert path.read_bytes() == before


# -- across runs -------------------------------------------------------------------------
def _y_of_cut(arrays: dict, events: list[dict]) -> float:
    import numpy as np

    t0 = next(e["t_s"] for e in events if e["kind"] == "phase" and e["message"] == "cut")
    i = int(np.searchsorted(arrays["t_s"], t0))
    return float(arrays["act_Y"][i])


def test_the_second_run_starts_where_the_first_ended(tmp_path: Path) -> None:
    state = tmp_path / "state"
    job = load_job(write_job(tmp_path, 'strategy = "per_part"\nstep_mm = 12.5', extra="hob_shift_mm = 1.0"))
    ys = []
    for k in range(3):
        res, _runner, arrays, _meta, events = run(job, tmp_path, name=f"r{k}", options={"state_dir": state})
        assert res.completed
        ys.append(_y_of_cut(arrays, events))
        s = json.loads((state / f"{HOB}.json").read_text())
        assert s["parts_since_sharpening"] == k + 1
        assert s["cut_path_m"] == pytest.approx((k + 1) * PATH_PER_PASS_M, rel=1e-12)
        assert s["shift_mm"] == [1.0, 13.5, 26.0][k]  # the planned end Y, exact
    # 1.0, 13.5, 26.0 (hand); the Y axis's actual within its following
    assert ys == pytest.approx([1.0, 13.5, 26.0], abs=1e-3)
    assert [p.name for p in state.iterdir()] == [f"{HOB}.json"]
    # the fourth would start at 38.5 > 32.65: it wraps to the window's low end
    plan = JobPlan.of(job)
    assert plan.next_part_y(26.0, 1) == pytest.approx((-HALF_WINDOW, 0, True))


def test_a_dry_run_leaves_the_state_alone(tmp_path: Path) -> None:
    job = load_job(write_job(tmp_path, 'strategy = "per_part"\nstep_mm = 5.0'))
    res, *_ = run(job, tmp_path, options={"state_dir": tmp_path / "s", "dry_run": True})
    assert res.completed and not (tmp_path / "s").exists()


def test_without_shift_and_state_folder_nothing_is_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("HOBSYNC_STATE_DIR", raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    res, runner, *_ = run(load_job(write_job(tmp_path)), tmp_path)
    assert res.completed and runner.hob_tracker is None and not (tmp_path / "xdg").exists()


# -- the life limit ------------------------------------------------------------------------
def test_life_limit_unattended_is_an_alarm_before_the_next_part(tmp_path: Path) -> None:
    hob = write_hob(tmp_path, f"life_m = {1.5 * PATH_PER_PASS_M!r}")
    job = load_job(write_job(tmp_path, parts=3, hob=hob.as_posix()))
    from hobsync.controller.runtime.engine import SimClock
    from hobsync.controller.runtime.machine import MachineRuntime
    from hobsync.controller.runtime.runner import JobRunner, RunOptions

    opts = RunOptions(record_path=tmp_path / "rec", state_dir=tmp_path / "s")
    runner = JobRunner(job, MachineRuntime(job.machine), opts)
    res = runner.run(SimClock())
    assert not res.completed
    assert any(a.kind == "hob_life" for a in runner.alarms)
    s = load_state(tmp_path / "s", "hob-life")
    assert s.parts_since_sharpening == 2  # 1 part: 1.0 x the path < 1.5; 2 parts: 2.0 >= 1.5


def test_life_limit_prompts_the_operator(tmp_path: Path) -> None:
    """Attended: before the part, after the tool change, a ``hob_life`` prompt with the
    counts and the limit; confirmed, the part is cut and counted."""
    from hobsync.controller.runtime.runner import RunOptions
    from tests.helpers.control import operate

    hob = write_hob(tmp_path, "life_parts = 1")
    folder = tmp_path / "s"
    save_state(folder, HobState("hob-life", parts_since_sharpening=1))
    job = load_job(write_job(tmp_path, hob=hob.as_posix()))
    seen: list[dict] = []

    def prompt_is(kind: str):  # type: ignore[no-untyped-def]
        def cond(ctl) -> bool:  # type: ignore[no-untyped-def]
            p = ctl.status().get("prompt")
            return p is not None and p["kind"] == kind

        return cond

    def confirm(ctl) -> None:  # type: ignore[no-untyped-def]
        p = ctl.status()["prompt"]
        seen.append(p)
        ctl.confirm(p["id"])

    out = operate(
        job,
        tmp_path,
        [(prompt_is(k), confirm) for k in ("tool_change", "swivel", "hob_life")],
        unattended=False,
        options=RunOptions(unattended=False, state_dir=folder),
    )
    assert ctl_completed(out)
    assert [p["kind"] for p in seen] == ["tool_change", "swivel", "hob_life"]
    life = seen[2]
    assert life["values"]["parts_since_sharpening"] == 1 and life["values"]["life_parts"] == 1
    assert "hob-life" in life["text"] and "1 parts (limit 1)" in life["text"]
    assert load_state(folder, "hob-life").parts_since_sharpening == 2


def ctl_completed(out) -> bool:  # type: ignore[no-untyped-def]
    return bool(out.ctl.last_result and out.ctl.last_result["completed"])


# -- the commands ----------------------------------------------------------------------------
def test_hob_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = ["--state-dir", str(tmp_path)]
    save_state(tmp_path, HobState(HOB, shift_mm=4.0, parts_since_sharpening=9, cut_path_m=99.0))
    assert main(["hob", "sharpened", HOB, "--od", "54.2", "--date", "2026-12-01", *d]) == 0
    s = load_state(tmp_path, HOB)
    assert (s.parts_since_sharpening, s.cut_path_m, s.outside_diameter_mm, s.shift_mm) == (0, 0.0, 54.2, 4.0)
    assert s.sharpenings == [{"date": "2026-12-01", "outside_diameter_mm": 54.2}]
    capsys.readouterr()
    assert main(["hob", "status", HOB, "--json", *d]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["outside_diameter_mm"] == 54.2 and data["life_parts"] is None
    # a hob cannot grow, nor be ground below d0 - 2 m_n = 46 mm
    assert main(["hob", "sharpened", HOB, "--od", "54.5", *d]) == 2
    assert main(["hob", "sharpened", HOB, "--od", "46", *d]) == 2
    assert "(46, 54.2]" in capsys.readouterr().err
    assert main(["hob", "status", HOB, *d]) == 0
    assert "54.2 mm (resharpened)" in capsys.readouterr().out
    assert main(["hob", "reset", HOB, *d]) == 0
    assert load_state(tmp_path, HOB) == HobState(HOB)
    assert sorted(os.listdir(tmp_path)) == [f"{HOB}.json"]


def test_end_of_usable_length_with_stop_unattended_is_an_alarm(tmp_path: Path) -> None:
    """State at Y = 30 mm, step 10: the next start 40 mm is beyond 32.65 mm; ``at_end =
    "stop"`` unattended stops the job before anything of the part moves, state untouched."""
    folder = tmp_path / "s"
    save_state(folder, HobState(HOB, shift_mm=30.0, parts_on_position=1, parts_since_sharpening=4))
    job = load_job(write_job(tmp_path, 'strategy = "per_part"\nstep_mm = 10.0\nat_end = "stop"'))
    res, runner, *_ = run(job, tmp_path, options={"state_dir": folder})
    assert not res.completed
    assert [a.kind for a in runner.alarms][:1] == ["hob_shift_end"]
    assert load_state(folder, HOB) == HobState(
        HOB, shift_mm=30.0, parts_on_position=1, parts_since_sharpening=4
    )


def test_the_environment_names_the_state_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from hobsync.controller.runtime.machine import MachineRuntime
    from hobsync.controller.runtime.runner import JobRunner, RunOptions

    monkeypatch.setenv("HOBSYNC_STATE_DIR", str(tmp_path / "env"))
    save_state(tmp_path / "env", HobState(HOB, shift_mm=-7.0))
    job = load_job(write_job(tmp_path, 'strategy = "every_n_parts"\nstep_mm = 2.0\nevery_parts = 3'))
    runner = JobRunner(job, MachineRuntime(job.machine), RunOptions(record_path=tmp_path / "r"))
    assert runner.hob_tracker.folder == tmp_path / "env"
    # 0 parts at -7 so far: the next part (the first of this run) stays at -7 mm
    assert runner.plan.y_start_mm == -7.0 and runner.plan.y_walk()[0] == -7.0


def test_the_usable_length_must_fit_the_y_travel(tmp_path: Path) -> None:
    """Every strategy may walk the whole window |Y| <= 32.65 mm: a Y soft limit of 30 mm is
    refused at load, naming the table and the limit."""
    from tests.helpers.runtime import DATA

    machine = tmp_path / "short-y.toml"
    base = (DATA / "test-5axis-sim.toml").as_posix()
    machine.write_text(f'[machine]\nextends = "{base}"\nname = "short y"\n[axes.Y]\nmax_position = 30.0\n')
    path = write_job(tmp_path, 'strategy = "per_part"\nstep_mm = 1.0')
    path.write_text(path.read_text().replace(base, machine.as_posix()))
    with pytest.raises(ProfileError) as exc:
        load_job(path)
    (problem,) = exc.value.problems
    assert problem.key == "shift.strategy" and "32.652 mm, above axes.Y's soft limit 30 mm" in problem.rule
