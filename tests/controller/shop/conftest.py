"""Jobs of the hob management tests, written into the test's folder: the runtime tests'
short spur job (1 mm deep, 3 mm face, m2 z30, hob m2 1 start: d_a0 55, d0 50, length 80)
with a ``[shift]`` table, and a hob with life limits."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.helpers.runtime import DATA


def write_job(
    folder: Path, shift: str = "", *, parts: int = 1, hob: str = "hob-m2-1start-rh", extra: str = ""
) -> Path:
    gear = (DATA / "spur-m2-z30-b3.toml").as_posix()
    machine = (DATA / "test-5axis-sim.toml").as_posix()
    text = f"""[job]
name = "hob test"
gear = "{gear}"
hob = "{hob}"
machine = "{machine}"
parts = {parts}
{extra}
[[cuts]]
depth_mm = 1.0
feed_mm_per_rev = 12.0
hob_speed_rpm = 900.0
"""
    if shift:
        text += "\n[shift]\n" + shift + "\n"
    path = folder / f"job-{abs(hash((shift, parts, hob, extra)))}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def write_hob(folder: Path, life: str) -> Path:
    path = folder / "hob-life.toml"
    path.write_text(f'[hob]\nextends = "hob-m2-1start-rh"\n{life}\n', encoding="utf-8")
    return path


@pytest.fixture
def job_file(tmp_path: Path) -> Callable[..., Path]:
    def make(shift: str = "", **kw: object) -> Path:
        return write_job(tmp_path, shift, **kw)  # type: ignore[arg-type]

    return make
