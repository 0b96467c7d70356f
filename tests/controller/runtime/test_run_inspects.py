"""`hobsync run` of the README's main job ends with the inspection of the gear it cut."""

import re
from pathlib import Path

import pytest

from hobsync.controller.cli import main


def test_main_job_runs_and_prints_the_inspection(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "example-quick", "--record", str(tmp_path / "quick")]) == 0
    out = capsys.readouterr().out
    assert "completed" in out
    m = re.search(r"cut gear: (\d+) teeth, (\w+) hand, beta ([\d.]+) deg", out)
    assert m, out
    assert (int(m.group(1)), m.group(2), float(m.group(3))) == (30, "right", pytest.approx(20.0, abs=1e-3))
    cls = re.search(r"ISO 1328-1:2013 class (\d+)", out)
    assert cls and int(cls.group(1)) <= 7  # a finishing-quality gear from the recorded motion
    assert (tmp_path / "quick.npz").is_file() and (tmp_path / "quick.events.jsonl").is_file()
