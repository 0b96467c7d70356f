"""Fixtures of the end-to-end runtime tests (the helpers are in tests/helpers/runtime.py)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hobsync.controller.config.model import Job
from tests.helpers.runtime import at_cut_fraction, check_synchronized_stop, run


@pytest.fixture
def run_job(tmp_path: Path) -> Callable[..., Any]:
    def go(job: str | Job, **kw: Any) -> Any:
        return run(job, tmp_path, **kw)

    return go


@pytest.fixture(name="at_cut_fraction")
def at_cut_fraction_fixture() -> Callable[..., Any]:
    return at_cut_fraction


@pytest.fixture
def check_stop() -> Callable[..., None]:
    return check_synchronized_stop
