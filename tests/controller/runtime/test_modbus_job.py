"""A job on the embedded Modbus TCP drive simulators (velocity mode: the position loop is
closed in the controller), and the Modbus timeout of the fault matrix."""

from __future__ import annotations

import numpy as np

from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.runtime.coupling import CouplingState
from hobsync.drivers.base import Mode


def test_spur_job_on_modbus(run_job) -> None:
    res, runner, arrays, meta, events = run_job("spur-modbus.toml")
    assert res.completed, res.stop_reason
    assert all(a.mode is Mode.CSV for a in runner.ctx.axes.values())
    assert meta["cycle_s"] == 0.008
    assert res.sync["n"] > 100 and res.sync["max_um"] <= runner.ctx.monitors.fine_um
    coupled = arrays["coupling"] != CouplingState.DISENGAGED.value
    assert np.abs(arrays["sync_error_um"][coupled]).max() <= runner.ctx.monitors.coarse_um
    cut = arrays["phase"] == PHASE_CODES["cut"]
    assert arrays["act_Z"][cut].min() <= 0.0 <= runner.plan.face_mm <= arrays["act_Z"][cut].max()
    # the Modbus register maps offer no homing: every axis is referenced at its present
    # position, and the event log says so
    assert res.homed == ()
    refs = {e["axis"]: e for e in events if e["kind"] == "reference"}
    assert set(refs) == set("BCXYZ")
    assert all(e["homed"] is False and "offers no homing mode" in e["message"] for e in refs.values())


def test_modbus_timeout(run_job, at_cut_fraction, check_stop) -> None:
    """Z's drive stops answering reads (three in a row, more than the map's retries): a
    DriveTimeout after the bounded retries, then the synchronized stop."""
    hook = at_cut_fraction(
        0.3, lambda r: r.rt.simulators["mb"].inject("drop", device_id=5, function_code=3, count=3)
    )
    res, runner, arrays, _m, events = run_job("spur-modbus.toml", hooks=[hook])
    check_stop(res, runner, arrays, events)
    z_alarms = [a for a in res.alarms if a.axis == "Z"]
    assert z_alarms and z_alarms[0].kind in ("drive_fault", "drive_event")
    assert res.alarms[0].axis == "Z"  # the timeout is what started the stop
