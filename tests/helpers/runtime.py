"""Helpers of the end-to-end runtime tests: run a job on the embedded simulators on the
simulated clock (:func:`run`), a hook that acts at a point of the pass
(:func:`at_cut_fraction`), and the checks every synchronized-stop test makes
(:func:`check_synchronized_stop`).  ``tests/controller/runtime/conftest.py`` offers them
as fixtures."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.config.profiles import Job, load_job
from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.record.recorder import load
from hobsync.controller.runtime.coupling import CouplingState
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.runner import JobRunner, RunOptions, RunResult

DATA = Path(__file__).resolve().parents[1] / "controller" / "runtime" / "data"  #: the runtime tests' jobs


def run(
    job: str | Job,
    tmp_path: Path,
    *,
    hooks: list[Callable[[JobRunner, Any], None]] | None = None,
    clock: Any = None,
    name: str = "rec",
    options: dict[str, Any] | None = None,
    **rt_kwargs: Any,
) -> tuple[RunResult, JobRunner, dict[str, np.ndarray], dict[str, Any], list[dict[str, Any]]]:
    """Run ``job`` (a file in data/ or a Job) on a fresh MachineRuntime; ``options`` are
    more RunOptions fields, ``rt_kwargs`` MachineRuntime keywords."""
    j = job if isinstance(job, Job) else load_job(DATA / job)
    rt = MachineRuntime(j.machine, **rt_kwargs)
    opts = RunOptions(record_path=tmp_path / name, hooks=hooks or [], **(options or {}))
    runner = JobRunner(j, rt, opts)
    res = runner.run(clock or SimClock())
    arrays, meta, events = load(tmp_path / name)
    return res, runner, arrays, meta, events


def at_cut_fraction(fraction: float, action: Callable[[JobRunner], None]) -> Callable[[JobRunner, Any], None]:
    """A hook that calls ``action(runner)`` once, when the pass reaches ``fraction``."""
    done = False

    def hook(r: JobRunner, cycle: Any) -> None:
        nonlocal done
        if not done and r.ctx is not None and r.ctx.phase == "cut" and r.ctx.face_fraction >= fraction:
            done = True
            action(r)

    return hook


def check_synchronized_stop(
    res: RunResult, runner: JobRunner, arrays: dict[str, np.ndarray], events: list[dict[str, Any]]
) -> None:
    """What every fault test asserts: the stop invariants, read from the record."""
    stopping = arrays["stopping"] > 0
    assert stopping.any(), "no synchronized stop happened"
    assert not res.completed and res.stop_reason
    coupling = arrays["coupling"]
    x = arrays["act_X"]
    # 1. the coupling was never released while the hob could be in the part: from the
    # start of the stop until X is at clearance, the table stays coupled
    in_part = stopping & (x < runner.plan.x_clear - 0.01)
    assert (coupling[in_part] != CouplingState.DISENGAGED.value).all()
    first_stop = int(np.argmax(stopping))
    assert coupling[first_stop] != CouplingState.DISENGAGED.value, "the stop began uncoupled"
    released = np.where(coupling[first_stop:] == CouplingState.DISENGAGED.value)[0]
    assert released.size, "never disengaged at the end"
    i_rel = first_stop + int(released[0])
    assert abs(arrays["vel_B"][i_rel]) < 1.0, "disengaged before the hob stopped"
    # 2. the sync error stayed inside the coarse window during the stop
    coarse = runner.ctx.monitors.coarse_um
    coupled_stop = stopping & (coupling != CouplingState.DISENGAGED.value)
    assert np.abs(arrays["sync_error_um"][coupled_stop]).max() <= coarse
    # 3. X retracted to clearance
    assert res.x_retracted and x[-1] >= runner.plan.x_clear - 0.01
    # 4. the record is complete and readable: every cycle, the stop and the end events
    assert arrays["t_s"].size == res.cycles
    assert np.all(np.diff(arrays["t_s"]) > 0)
    kinds = [e["kind"] for e in events]
    assert "stop" in kinds and kinds[-1] == "end"
    assert arrays["phase"][-1] == PHASE_CODES["done"]
