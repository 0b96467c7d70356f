"""``hobsync inspect`` through its register() hook: report, JSON, plot, bad input."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.cli.inspect import register
from hobsync.controller.errors import ProfileError
from hobsync.controller.record.format import write_record
from tests.helpers.inspect_scenarios import helical, ideal


def _run(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="hobsync")
    sub = p.add_subparsers(dest="command", required=True)
    register(sub)
    args = p.parse_args(argv)
    return args.handler(args)


def test_json_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays, meta = ideal(helical())
    write_record(tmp_path / "rec", arrays, meta)
    png = tmp_path / "charts.png"
    assert (
        _run(
            [
                "inspect",
                str(tmp_path / "rec"),
                "--json",
                "--plot",
                str(png),
                "--profile-points",
                "5",
                "--helix-points",
                "5",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["summary"]["teeth"] == 30 and out["summary"]["hand"] == "right"
    assert out["iso1328_2013"]["overall_class"] == 1
    assert "clause 5.2.3" in out["iso1328_2013"]["rounding"]
    assert out["settings"]["profile_points"] == 5 and out["settings"]["helix_points"] == 5
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_text_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays, meta = ideal(helical())
    write_record(tmp_path / "rec", arrays, meta)
    assert _run(["inspect", str(tmp_path / "rec.npz"), "--profile-points", "5", "--helix-points", "5"]) == 0
    text = capsys.readouterr().out
    assert "ISO 1328-1:2013" in text and "number of teeth" in text
    # one line states the rounding the grading used
    assert len([ln for ln in text.splitlines() if "clause 5.2.3" in ln]) == 1


def test_bad_input_is_a_profile_error(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="no such record"):
        _run(["inspect", str(tmp_path / "missing")])
    with pytest.raises(ProfileError) as exc:
        _run(["inspect", str(tmp_path / "missing"), "--helix-points", "1", "--plot", "x.svg"])
    assert {p.key for p in exc.value.problems} == {"--helix-points", "--plot"}
    # a dry run: X far out, nothing was cut
    arrays, meta = ideal(helical())
    dry = dict(arrays)
    dry["act_X"] = arrays["act_X"] + 10.0
    write_record(tmp_path / "dry", dry, meta)
    with pytest.raises(ProfileError, match="never reached"):
        _run(["inspect", str(tmp_path / "dry")])
    assert np.all(arrays["act_X"] == arrays["cmd_X"])  # the cached record is untouched
