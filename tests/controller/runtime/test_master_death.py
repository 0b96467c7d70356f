"""Master death: the controller process is killed mid-cut.  The record survives to within
0.1 s of machine time (rows reach the disk at least every 0.1 s), and ``hobsync replay``
recovers it by itself.  (The drives' own reaction to the lost master, a quick stop without
SYNC, is tested on the simulators: tests/simulators/test_cia402_comm_loss.py and, with the
master a separate process killed by SIGKILL, tests/drivers/cia402/test_cia402_netns.py.)"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from hobsync.controller.cli import main
from hobsync.controller.record.recorder import load
from tests.helpers.runtime import DATA

KILL_AT_FRACTION = 0.5
SCRIPT = """
import os, sys
from pathlib import Path
from hobsync.controller.config.profiles import load_job
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.runner import JobRunner, RunOptions

def die(r, cycle):
    ctx = r.ctx
    if ctx is not None and ctx.phase == "cut" and ctx.face_fraction >= {fraction}:
        print(f"killed at {{cycle.t_s:.6f}}", flush=True)
        os._exit(9)  # no close, no flush: as a SIGKILL would

job = load_job(sys.argv[1])
opts = RunOptions(record_path=Path(sys.argv[2]), hooks=[die])
JobRunner(job, MachineRuntime(job.machine), opts).run(SimClock())
"""


def test_a_killed_run_leaves_its_record_to_within_100_ms(tmp_path: Path, capsys) -> None:
    rec = tmp_path / "killed"
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            SCRIPT.format(fraction=KILL_AT_FRACTION),
            str(DATA / "helical-rh-single.toml"),
            str(rec),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 9, proc.stderr
    killed_at = float(proc.stdout.split("killed at ")[1])
    assert not rec.with_suffix(".npz").exists() and (tmp_path / "killed.npz.part").exists()
    code = main(["replay", str(rec)])  # recovers the .part itself
    err = capsys.readouterr().err
    assert "recovered" in err and "Traceback" not in err, err
    assert code == 1  # a recovered record has no result: not "completed"
    arrays, meta, _events = load(rec)
    assert meta["recovered"] is True
    lost_s = killed_at - float(arrays["t_s"][-1])
    assert 0 <= lost_s <= 0.1, f"the record lost {lost_s * 1e3:.1f} ms of machine time"
