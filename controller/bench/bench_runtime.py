"""Benchmark of the controller runtime on the simulated 5-axis machine (not a test).

``run()`` runs a job on the embedded CiA 402 simulators on the simulated clock and
returns:

* ``sync_steady_rms_um`` / ``sync_steady_p99_um`` / ``sync_steady_max_um``: sync error at
  the pitch circle in steady cutting (axial pass, engaged, in sync), µm;
* ``sync_all_max_um``: the largest sync error of all coupled cycles (engage, ramps);
* ``sim_speed_x``: simulated time / wall time (goal >= 20 with a 2 ms cycle);
* ``compute_p50_us`` / ``compute_p99_us`` / ``compute_max_us``: controller compute per
  cycle (the runner's ``step``: read, monitors, sequence, coupling, write, record;
  simulators and bus waits excluded), µs (goal <= 200 µs for 5 axes);
* ``wall_per_cycle_us``: whole run (setup included) per cycle, µs;
* ``setup_s``: opening the machine (simulators, buses, SDO configuration), wall s;
* ``loop_per_cycle_us``: the cyclic part only, per cycle, including the simulators and
  the bus (every CAN frame through python-can and canopen), µs;
* ``lockstep_buses``: buses the engine ran in lockstep (``lockstep=False`` keeps the
  receive threads, for comparison).

Run: ``python -m hobsync.controller.bench.bench_runtime [JOB.toml]``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.config.profiles import Job, load_job, resolve_path
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.runner import JobRunner, RunOptions

DEFAULT_JOB = "example-spur"


def run(job: str = DEFAULT_JOB, *, max_time_s: float | None = 20.0, lockstep: bool = True) -> dict[str, Any]:
    """Run ``job`` (path or built-in name) for at most ``max_time_s`` simulated seconds."""
    return run_job(load_job(resolve_path(job, "jobs")), max_time_s=max_time_s, lockstep=lockstep)


def run_job(j: Job, *, max_time_s: float | None = 20.0, lockstep: bool = True) -> dict[str, Any]:
    """Run a loaded job on the simulated clock and return its figures."""
    job = j.name or j.file
    with tempfile.TemporaryDirectory() as tmp:
        rt = MachineRuntime(j.machine, lockstep=lockstep)
        opened: list[float] = []
        open_machine = rt.open

        def timed_open() -> None:
            t = time.perf_counter()
            open_machine()
            opened.append(time.perf_counter() - t)

        rt.open = timed_open  # type: ignore[method-assign]
        runner = JobRunner(j, rt, RunOptions(record_path=Path(tmp) / "bench", max_time_s=max_time_s))
        t0 = time.perf_counter()
        res = runner.run(SimClock())
        wall = time.perf_counter() - t0
        engine = runner._engine
    c = np.asarray(res.engine.compute_s) * 1e6
    return {
        "job": job,
        "coupling": j.machine.coupling,
        "cycle_s": j.machine.cycle_s,
        "cycles": res.cycles,
        "sim_time_s": res.time_s,
        "wall_s": wall,
        "sim_speed_x": res.time_s / wall if wall > 0 else float("nan"),
        "wall_per_cycle_us": wall / max(res.cycles, 1) * 1e6,
        "setup_s": opened[0] if opened else float("nan"),
        "loop_per_cycle_us": (wall - (opened[0] if opened else 0.0)) / max(res.cycles, 1) * 1e6,
        "lockstep_buses": engine.lockstep_buses if engine is not None else 0,
        "sync_steady_rms_um": res.sync["rms_um"],
        "sync_steady_p99_um": res.sync["p99_um"],
        "sync_steady_max_um": res.sync["max_um"],
        "sync_steady_cycles": res.sync["n"],
        "sync_all_max_um": res.sync_all["max_um"],
        "compute_p50_us": float(np.percentile(c, 50)) if c.size else 0.0,
        "compute_p99_us": float(np.percentile(c, 99)) if c.size else 0.0,
        "compute_max_us": float(c.max()) if c.size else 0.0,
        "overruns": res.engine.overruns,
        "completed": res.completed,
        "stop_reason": res.stop_reason,
    }


if __name__ == "__main__":
    out = run(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_JOB)
    for k, v in out.items():
        print(f"{k:22s} {v:.4g}" if isinstance(v, float) else f"{k:22s} {v}")
