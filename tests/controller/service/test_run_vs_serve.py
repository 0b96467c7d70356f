"""``hobsync run`` and ``hobsync serve`` are two clients of one controller: for the same job
on the simulated clock they write bit-identical records (every array, the meta, every
event), although the service ran its machine for a while before the job, on the clock
paced to the wall, and was driven over HTTP."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from hobsync.controller.cli import main
from hobsync.controller.record.recorder import load
from tests.helpers.runtime import DATA
from tests.helpers.service import start_service

JOB = DATA / "helical-rh-single.toml"


def test_run_and_serve_write_bit_identical_records(tmp_path: Path, capsys) -> None:
    assert main(["run", str(JOB), "--yes", "--no-inspect", "--record", str(tmp_path / "by-run")]) == 0
    capsys.readouterr()
    records = tmp_path / "served"
    records.mkdir()
    svc = start_service("--machine", str(DATA / "test-5axis-sim.toml"), "--records", str(records))
    try:
        time.sleep(0.7)  # the machine idles first: the job must not depend on that
        assert svc.post("/api/job", {"job": str(JOB)}).status_code == 200
        svc.wait(lambda s: s["job"] is not None)
        r = svc.post("/api/cycle/start", {"unattended": True})
        assert r.status_code == 200, r.text
        st = svc.wait(
            lambda s: s["last_result"] is not None and s["state"] in ("ready", "idle"), timeout_s=120
        )
        assert st["last_result"]["completed"] is True
        name = r.json()["record"]
    finally:
        assert svc.stop() == 0
    a_run, meta_run, ev_run = load(tmp_path / "by-run")
    a_srv, meta_srv, ev_srv = load(records / name)
    assert list(a_run) == list(a_srv)
    for col in a_run:
        assert a_run[col].dtype == a_srv[col].dtype
        assert a_run[col].tobytes() == a_srv[col].tobytes(), col  # bit for bit, NaN included
    assert meta_run == meta_srv
    assert ev_run == ev_srv
    assert a_run["t_s"].size > 3000 and np.isfinite(a_run["act_C"][-1])
