"""The runtime picks lockstep for embedded CiA 402 simulators on a virtual channel: the
drives keep the profile's heartbeat timeouts (they run on the simulated clock), a run is
bit-for-bit repeatable, and ``lockstep=False`` keeps the threaded path working."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.config.profiles import load_job
from hobsync.controller.record.recorder import load
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.runner import JobRunner, RunOptions
from hobsync.drivers.cia402.profile import load_drive_profile
from hobsync.simulators.cia402 import SIM_HEARTBEAT_TIMEOUT_MS

DATA = Path(__file__).resolve().parent / "data"
JOB = DATA / "spur.toml"
RUN_S = 0.6  #: simulated seconds per run: referencing and the start of the approach


def run(tmp_path: Path, name: str, **rt_kwargs: Any) -> tuple[Any, dict[str, np.ndarray], MachineRuntime]:
    job = load_job(JOB)
    rt = MachineRuntime(job.machine, **rt_kwargs)
    runner = JobRunner(job, rt, RunOptions(record_path=tmp_path / name, max_time_s=RUN_S))
    res = runner.run(SimClock())
    arrays, _meta, _events = load(tmp_path / name)
    return res, arrays, rt


def test_embedded_virtual_simulators_get_lockstep_and_the_profile_heartbeats() -> None:
    job = load_job(JOB)
    rt = MachineRuntime(job.machine)
    rt.open()
    try:
        for bus in rt.buses.values():
            assert bus.lockstep_capable  # type: ignore[attr-defined]
        for axis in rt.axes.values():
            drive: Any = axis.drive
            profile = load_drive_profile(drive.profile.path)
            assert drive.profile.master_consumer_ms == profile.master_consumer_ms
            assert drive.profile.drive_consumer_ms == profile.drive_consumer_ms
    finally:
        rt.close()
    rt = MachineRuntime(job.machine, lockstep=False)
    rt.open()
    try:
        for bus in rt.buses.values():
            assert not bus.lockstep_capable  # type: ignore[attr-defined]
        for axis in rt.axes.values():
            assert axis.drive.profile.master_consumer_ms == SIM_HEARTBEAT_TIMEOUT_MS  # type: ignore[attr-defined]
    finally:
        rt.close()


def test_lockstep_runs_repeat_bit_for_bit_and_the_threaded_path_still_runs(tmp_path: Path) -> None:
    res_a, a, _ = run(tmp_path, "a")
    res_b, b, _ = run(tmp_path, "b")
    assert res_a.cycles == res_b.cycles > 250
    keys = sorted(k for k in a if k.startswith(("act_", "cmd_", "vel_")))
    assert keys
    for k in keys:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    moving = [k for k in keys if k.startswith("act_") and np.nanmax(a[k]) > np.nanmin(a[k])]
    assert moving, "nothing moved: the comparison would be empty"

    res_t, t, _ = run(tmp_path, "threaded", lockstep=False)

    # the same job to the same time limit: the stop begins at the same cycle.  How long the
    # stop then takes depends on when the receive threads deliver the actuals that say the
    # axes stand (on a loaded host: 371 instead of 381 cycles), so only its bound is exact.
    def stop_cycle(name: str) -> int:
        return next(e["cycle"] for e in load(tmp_path / name)[2] if e["kind"] == "stop")

    assert stop_cycle("threaded") == stop_cycle("a")
    assert stop_cycle("a") < res_t.cycles <= res_a.cycles + round(0.1 / load_job(JOB).machine.cycle_s)
    assert [al.kind for al in res_t.alarms] == ["operator"], res_t.alarms  # only the time limit
    assert t["t_s"].size == res_t.cycles
