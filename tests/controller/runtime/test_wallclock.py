"""The wall-clock path of ``hobsync run``: ``--realtime`` with the embedded simulators, and
``--bus SPEC`` against drives the runtime did not start (here a CiA 402 simulator on its
own virtual bus, as a hardware-in-the-loop bench would be).  A tiny job on an 8 ms cycle;
no timing is asserted, only that the job completes, the summary is printed and the record
is complete."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.profiles import load_job
from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.record.recorder import load
from hobsync.controller.runtime.machine import sim_axis
from hobsync.simulators.drive_model import params_for
from tests.helpers.runtime import DATA

JOB = DATA / "tiny-wallclock.toml"


def check_complete_record(path: Path) -> None:
    arrays, meta, events = load(path)
    n = arrays["t_s"].size
    assert n > 100 and meta["result"]["cycles"] == n
    assert np.all(np.diff(arrays["t_s"]) > 0)
    assert meta["realtime"] is True and meta["result"]["completed"] is True
    assert arrays["phase"][-1] == PHASE_CODES["done"]
    assert events[0]["kind"] == "start" and events[-1]["kind"] == "end"
    cut = arrays["phase"] == PHASE_CODES["cut"]
    z = arrays["act_Z"][cut]
    assert z.max() >= 3.0 and z.min() <= 0.0  # the pass covered the 3 mm face
    assert set(meta["result"]["homed"]) == {"B", "C", "X", "Y", "Z"}


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = main(args)
    out, err = capsys.readouterr()
    return rc, out + err


@pytest.fixture(autouse=True)
def wide_console(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "200")  # rich: one table row per line


def test_realtime_run_with_the_embedded_simulators(tmp_path: Path, capsys) -> None:
    rc, out = run_cli(["run", str(JOB), "--realtime", "--record", str(tmp_path / "rt")], capsys)
    assert rc == 0, out
    assert "time (wall clock)" in out and "sync error, steady cutting" in out
    assert "completed" in out and f"record: {tmp_path / 'rt.npz'}" in out
    check_complete_record(tmp_path / "rt")


def test_bus_option_runs_on_drives_it_did_not_start(tmp_path: Path, capsys) -> None:
    from hobsync.simulators.cia402 import Cia402Simulator

    machine = load_job(JOB).machine
    spec = f"virtual:hil-bench-{os.getpid()}"
    params = {cfg.address: params_for(sim_axis(cfg)) for cfg in machine.axes.values()}
    with Cia402Simulator(spec, sorted(params), params=params) as bench:
        rc, out = run_cli(
            ["run", str(JOB), "--bus", spec, "--yes", "--record", str(tmp_path / "hil")], capsys
        )
        bench.check()
        assert all(node.sync_count > 100 for node in bench.nodes.values())  # they were driven
    assert rc == 0, out
    assert "time (wall clock)" in out and "completed" in out
    check_complete_record(tmp_path / "hil")


def test_bus_without_drives_reports_and_leaves_a_readable_record(tmp_path: Path, capsys) -> None:
    """Nothing answers on the bus: the first drive never boots, the run is refused before
    any motion, ``hobsync run`` still prints the summary of the (empty) record and the
    error, and exits 1."""
    spec = f"virtual:empty-bench-{os.getpid()}"
    rc, out = run_cli(["run", str(JOB), "--bus", spec, "--yes", "--record", str(tmp_path / "none")], capsys)
    assert rc == 1
    assert "0 cycles" in out and "machine did not start" in out
    assert "hobsync run: error: axis B: node 1 does not answer SDO" in out
    arrays, meta, events = load(tmp_path / "none")
    assert arrays["t_s"].size == 0 and meta["result"]["aborted_before_start"] is True
    assert events[0]["kind"] == "fault" and events[-1]["kind"] == "end"
