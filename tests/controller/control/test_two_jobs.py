"""Two jobs one after the other on one open machine (the service's everyday case).

The second job's motions start where the machine stands.  Found by the web HMI test: a
second cycle start on a service faulted at once with "setpoint velocity ... does not fit
INT32", because the new job's motions began at 0 and the feed-forward of the first setpoint
was the whole hob travel of the first job over one period.  The stop caught it; now the
second job must run as the first did.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.controller import MachineController
from hobsync.controller.record.recorder import load
from hobsync.controller.runtime.engine import SimClock
from tests.helpers.runtime import DATA

MAX_MACHINE_S = 200.0


def test_a_second_job_on_the_open_machine_runs_like_the_first(tmp_path: Path) -> None:
    job = load_job(DATA / "spur.toml")
    ctl = MachineController(job.machine, SimClock(), record_dir=tmp_path)
    ctl.open()
    runs: list[dict] = []
    paths: list[Path] = []
    step = {"loaded": False}
    assert ctl.load(job) == []

    def until() -> bool:
        if not step["loaded"] and ctl.runner is not None and ctl.runner.job is job:
            step["loaded"] = True
            paths.append(ctl.start(unattended=True, record_path=tmp_path / f"run{len(paths)}"))
        if ctl.jobs_ended > len(runs):
            st = ctl.status()
            runs.append({"result": st["last_result"], "alarms": st["alarms"], "state": st["state"]})
            if len(runs) == 1:
                step["loaded"] = False
                assert ctl.load(job) == []
        return len(runs) == 2 or ctl.machine_time_s > MAX_MACHINE_S

    try:
        ctl.run(until=until)
    finally:
        ctl.close()
    assert len(runs) == 2, runs
    for r in runs:
        assert r["alarms"] == [] and r["result"]["completed"] is True, r
    b_max_deg_per_s = job.machine.axes["B"].max_speed_units_per_s
    for p in paths:
        arrays, _, _ = load(p.with_suffix(".npz") if p.suffix != ".npz" else p)
        assert float(np.max(np.abs(arrays["vel_B"]))) <= b_max_deg_per_s * 1.01
    # the second job cut as the first: the same sync error in its cut, within a tenth
    first, second = (load(p.with_suffix(".npz"))[0] for p in paths)
    e1, e2 = (float(np.max(np.abs(a["sync_error_um"]))) for a in (first, second))
    assert abs(e1 - e2) <= 0.1 * max(e1, e2) + 0.05, (e1, e2)
