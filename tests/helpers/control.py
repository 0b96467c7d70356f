"""Drive a :class:`MachineController` on the simulated clock in the test's own thread.

:func:`operate` opens the controller of a job's machine, loads the job, and runs the cycle
with a script: a list of ``(condition, action)`` steps, each carried out once, in order,
when its condition is true after a cycle (the action calls the controller's commands, as
an operator or a host would; they take effect at the next cycle).  The run ends when the
job has ended (or after ``max_machine_s``).  Everything is on the simulated clock, so the
results are deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.config.model import Job
from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.controller import MachineController
from hobsync.controller.record.recorder import load
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.runtime.runner import RunOptions

from .runtime import DATA

Step = tuple[Callable[[MachineController], bool], Callable[[MachineController], None]]


@dataclass
class Operated:
    ctl: MachineController
    records: list[Path]
    states: list[tuple[float, str]] = field(default_factory=list)  #: (machine time, state) changes
    statuses: list[dict[str, Any]] = field(default_factory=list)  #: a snapshot every 0.1 s

    def record(self, k: int = -1) -> tuple[dict[str, np.ndarray], dict[str, Any], list[dict[str, Any]]]:
        return load(self.records[k])


def operate(
    job: str | Job,
    tmp_path: Path,
    steps: list[Step],
    *,
    unattended: bool = True,
    name: str = "rec",
    max_machine_s: float = 120.0,
    options: RunOptions | None = None,
    start: bool = True,
) -> Operated:
    """Run ``job`` (a file of the runtime tests' data/ or a Job) through the controller."""
    j = job if isinstance(job, Job) else load_job(DATA / job)
    ctl = MachineController(j.machine, SimClock(), record_dir=tmp_path)
    ctl.open()
    out = Operated(ctl, [])
    pending = list(steps)
    assert ctl.load(j, options) == []
    started = {"done": not start}

    def until() -> bool:
        if not out.states or out.states[-1][1] != ctl.state.value:
            out.states.append((ctl.machine_time_s, ctl.state.value))
        if ctl.cycles % 50 == 0:
            out.statuses.append(ctl.status())
        if not started["done"] and ctl.runner is not None and ctl.runner.job is j:
            started["done"] = True
            ctl.start(unattended=unattended, record_path=tmp_path / name)
        while pending and pending[0][0](ctl):
            pending.pop(0)[1](ctl)
        return (started["done"] and ctl.jobs_ended > 0 and not pending) or ctl.machine_time_s > max_machine_s

    try:
        ctl.run(until=until)
    finally:
        ctl.close()
    assert not pending, f"{len(pending)} script steps never came"
    if ctl.runner is not None:
        out.records = list(ctl.runner.records.paths)
    return out


def rows_between(
    arrays: dict[str, np.ndarray], events: list[dict[str, Any]], first: str, last: str
) -> np.ndarray:
    """The record's rows from the first event of kind ``first`` to the first of ``last``
    (a boolean mask)."""
    t = arrays["t_s"]
    t0 = next(e["t_s"] for e in events if e["kind"] == first)
    t1 = next(e["t_s"] for e in events if e["kind"] == last)
    return (t >= t0) & (t <= t1)


def in_cut(fraction: float) -> Callable[[MachineController], bool]:
    """True once the axial pass has reached ``fraction`` of the face."""

    def cond(ctl: MachineController) -> bool:
        ctx = ctl.runner.ctx if ctl.runner is not None else None
        return ctx is not None and ctx.phase == "cut" and ctx.face_fraction >= fraction

    return cond


def after(delay_s: float) -> Callable[[MachineController], bool]:
    """True ``delay_s`` of machine time after the condition is first asked."""
    t0: list[float] = []

    def cond(ctl: MachineController) -> bool:
        if not t0:
            t0.append(ctl.machine_time_s)
        return ctl.machine_time_s - t0[0] >= delay_s

    return cond


def state_is(state: str) -> Callable[[MachineController], bool]:
    return lambda ctl: ctl.state.value == state
