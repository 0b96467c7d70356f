"""The hobsync CLI: setup sheet JSON, exit codes, no tracebacks for user mistakes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.loader import builtin_dir

HERE = Path(__file__).parent
BAD = HERE.parent / "config" / "bad"  #: the known-bad profiles of the config tests


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hobsync.controller", *args], capture_output=True, text=True, timeout=120
    )


def test_setup_json_has_the_documented_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["setup", "example-helical-rh", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["ratio"]["exact"] == "-1/30" and s["ratio"]["value"] == pytest.approx(-1 / 30)
    for key in (
        "differential_rad_per_mm",
        "shift_rad_per_mm",
        "shaft_angle_deg",
        "swivel_angle_deg",
        "center_distance_mm",
        "contact_case",
        "normal_base_pitch_mm",
        "contact_ratio",
    ):
        assert key in s
    for key in (
        "pitch_radius_mm",
        "base_radius_mm",
        "lead_mm",
        "transverse_pressure_angle_deg",
        "base_lead_angle_deg",
        "pitch_lead_angle_deg",
    ):
        assert isinstance(s["gear"][key], float)
    for key in ("lead_mm", "lead_angle_deg", "base_radius_mm", "base_lead_angle_deg"):
        assert isinstance(s["hob"][key], float)
    assert s["contact_case"] == "V"


def test_spur_lead_is_null(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["setup", "--gear", "spur-m2-z30", "--hob", "hob-m2-1start-lh", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["gear"]["lead_mm"] is None and s["differential_rad_per_mm"] == 0.0
    assert s["ratio"]["exact"] == "1/30"  # left-hand hob: table turns with the hob


def test_bad_input_exits_2_without_traceback() -> None:
    r = run("check", str(BAD / "machine-bad-axes.toml"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "axes.C: missing required axis" in r.stderr
    r = run("setup", str(BAD / "job-base-pitch.toml"))
    assert r.returncode == 2 and "normal base pitches differ" in r.stderr and "Traceback" not in r.stderr
    r = run("setup", "no-such-job")
    assert r.returncode == 2 and "undefined reference 'no-such-job'" in r.stderr
    r = run("setup")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = run("frobnicate")
    assert r.returncode == 2


def test_table_output_and_profiles_listing() -> None:
    r = run("setup", "example-spur")
    assert r.returncode == 0 and "Setup sheet" in r.stdout and "-1/30" in r.stdout
    r = run("profiles")
    assert r.returncode == 0 and "generic-5axis-sim" in r.stdout
    r = run("check", *[str(p) for p in sorted(builtin_dir("jobs").glob("*.toml"))])
    assert r.returncode == 0, r.stderr


def test_output_folder_is_checked_before_the_run(tmp_path: Path) -> None:
    """A --plot or --record into a folder that does not exist is refused before anything
    moves (exit 2, no record), not after a whole run."""
    r = run(
        "run",
        "example-quick",
        "--plot",
        str(tmp_path / "no" / "such" / "p.png"),
        "--record",
        str(tmp_path / "rec"),
    )
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "rec.npz").exists() and not (tmp_path / "rec.events.jsonl").exists()
    r = run("run", "example-quick", "--record", str(tmp_path / "no" / "rec"))
    assert r.returncode == 2 and "--record" in r.stderr
    r = run("inspect", str(tmp_path / "x.npz"), "--plot", str(tmp_path / "no" / "p.png"))
    assert r.returncode == 2 and "--plot" in r.stderr


def test_real_drives_without_a_terminal_need_yes(tmp_path: Path) -> None:
    """`run --bus` (real drives) with no terminal to answer the prompts on, and without
    --yes, is refused before any bus opens: exit 2, the reason, no traceback, no record."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "hobsync.controller",
            "run",
            "example-quick",
            "--bus",
            "virtual:nobody",
            "--record",
            str(tmp_path / "rec"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 2, r.stdout + r.stderr
    assert "--yes" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "rec.npz").exists() and not (tmp_path / "rec.events.jsonl").exists()
