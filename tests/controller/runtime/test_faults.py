"""The fault-injection matrix on the embedded CiA 402 simulators.

Each fault is injected mid-cut into the real simulator (through its fault injection or its
drive model) or into the simulated clock; each test asserts (``check_stop``) that the
coupling was never released while the hob could be in the part, that the sync error
stayed inside the coarse window during the stop, that X retracted to clearance, and that
the record is complete and readable.  The Modbus timeout is in test_modbus_job.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.errors import DriveError
from hobsync.controller.record.format import PHASE_CODES, read_events
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.runtime.stop import StopMode


def test_table_falls_behind(run_job, at_cut_fraction, check_stop) -> None:
    """A load above the table drive's torque limit: the table lags its command; the
    following-error monitor stops the machine with the hob following the table."""

    def brake_table(r) -> None:
        v = r.ctx.axes["C"].act_vel_counts_per_s * (1 if r.ctx.axes["C"].per_unit > 0 else -1)
        r.rt.sim_nodes["C"].model.set_load_torque_nm(19.5 if v > 0 else -19.5)

    res, runner, arrays, _m, events = run_job("spur.toml", hooks=[at_cut_fraction(0.3, brake_table)])
    check_stop(res, runner, arrays, events)
    assert runner.ctx.stop_mode is StopMode.TABLE_LEADS
    assert res.alarms[0].axis == "C" and res.alarms[0].kind == "following_error"


def test_hob_drive_fault(run_job, at_cut_fraction, check_stop) -> None:
    """The hob drive faults (overcurrent) and brakes on its own fault reaction; the table
    follows the hob's actual position down to standstill."""
    hook = at_cut_fraction(0.3, lambda r: r.rt.sim_nodes["B"].inject("fault", code=0x2310))
    res, runner, arrays, _m, events = run_job("spur.toml", hooks=[hook])
    check_stop(res, runner, arrays, events)
    assert runner.ctx.stop_mode is StopMode.HOB_LEADS
    assert res.alarms[0].axis == "B"
    # the fault code reaches the record (by EMCY or by 0x603F, whichever arrives first)
    assert any(e.get("axis") == "B" and (e.get("code") == 0x2310 or "2310" in e["message"]) for e in events)


def test_heartbeat_lost_from_one_drive(run_job, at_cut_fraction, check_stop) -> None:
    hook = at_cut_fraction(0.1, lambda r: r.rt.sim_nodes["Z"].inject("stop_heartbeat"))
    res, runner, arrays, _m, events = run_job("spur.toml", hooks=[hook])
    check_stop(res, runner, arrays, events)
    assert any(e["kind"] == "heartbeat_lost" and e.get("axis") == "Z" for e in events)


def test_drive_that_never_booted(tmp_path: Path, capsys, monkeypatch) -> None:
    """Y's drive is not on the bus: the run refuses to start, nothing moved, the record
    says why."""
    from hobsync.controller.cli import main
    from hobsync.controller.config.profiles import load_job
    from hobsync.controller.record.recorder import load
    from hobsync.controller.runtime.machine import MachineRuntime
    from hobsync.controller.runtime.runner import JobRunner, RunOptions

    monkeypatch.setenv("COLUMNS", "200")

    job = load_job(Path(__file__).parent / "data" / "spur.toml")
    rt = MachineRuntime(job.machine, skip_sim_nodes={"Y"})
    runner = JobRunner(job, rt, RunOptions(record_path=tmp_path / "nb"))
    with pytest.raises(DriveError) as info:
        runner.run(SimClock())
    assert info.value.axis == "Y"
    events = read_events(tmp_path / "nb")
    assert events[0]["kind"] == "fault" and events[0].get("axis") == "Y"
    assert events[-1]["kind"] == "end"
    with np.load(tmp_path / "nb.npz") as z:
        assert z["t_s"].size == 0  # no cycle ran: no motion
    assert not (tmp_path / "nb.npz.part").exists()
    # the record is readable: 0 cycles, the events, and why
    arrays, meta, events2 = load(tmp_path / "nb")
    assert arrays["t_s"].size == 0 and events2 == events
    assert meta["result"]["aborted_before_start"] is True and meta["result"]["cycles"] == 0
    assert "machine did not start" in meta["result"]["stop_reason"]
    # and hobsync replay shows it (exit 1: the run did not complete)
    assert main(["replay", str(tmp_path / "nb")]) == 1
    out = capsys.readouterr().out
    assert "0 cycles" in out and "never booted" in out


def test_bus_off_of_one_drive(run_job, at_cut_fraction, check_stop) -> None:
    """Z's CAN controller goes bus-off (silent, then recovers with EMCY 0x8140): its data
    goes stale and the machine stops synchronized."""
    hook = at_cut_fraction(0.2, lambda r: r.rt.sim_nodes["Z"].inject("bus_off", duration_s=0.3))
    res, runner, arrays, _m, events = run_job("spur.toml", hooks=[hook])
    check_stop(res, runner, arrays, events)
    assert any(a.axis == "Z" for a in res.alarms)


def test_loop_overrun(run_job, at_cut_fraction, check_stop) -> None:
    """Ten cycles in a row take 2.5 ms of a 2 ms period: more than max_overruns in a row."""
    clock = SimClock()
    left = 0

    def start(r) -> None:
        nonlocal left
        left = 10

    def slow(r, cycle) -> None:
        nonlocal left
        if left > 0:
            left -= 1
            clock.advance(0.0025)

    res, runner, arrays, _m, events = run_job(
        "spur.toml", hooks=[at_cut_fraction(0.3, start), slow], clock=clock
    )
    check_stop(res, runner, arrays, events)
    assert res.alarms[0].kind == "overrun"
    assert res.engine.overruns >= 6


def test_50ms_stall(run_job, at_cut_fraction, check_stop) -> None:
    clock = SimClock()
    res, runner, arrays, _m, events = run_job(
        "spur.toml", hooks=[at_cut_fraction(0.3, lambda r: clock.advance(0.050))], clock=clock
    )
    check_stop(res, runner, arrays, events)
    assert res.alarms[0].kind == "stall"
    assert res.engine.skipped_periods >= 24
    assert any(e["kind"] == "skip" for e in events)


def test_fault_while_homing(run_job) -> None:
    """Z's drive faults during the homing searches: the other drives get their own quick
    stop (no setpoint is commanded into a homing axis), nothing is coupled, every drive ends
    disabled, and the record says referencing was not done."""
    from hobsync.drivers.base import Lifecycle

    def hook(r, cycle) -> None:
        if r.ctx.phase == "reference" and not r.ctx.homed and not r.ctx.stopping and cycle.n > 40:
            r.rt.sim_nodes["Z"].inject("fault", code=0x2310)

    res, runner, arrays, _meta, events = run_job("spur.toml", hooks=[hook])
    assert not res.completed and res.alarms[0].axis == "Z"
    assert res.homed == () and not runner.ctx.limits_armed and not res.x_retracted
    assert (arrays["coupling"] == 0).all() and arrays["phase"][-1] == PHASE_CODES["done"]
    # a homing axis is never commanded: its command is its own actual position
    stop = arrays["stopping"] > 0
    assert np.array_equal(arrays["cmd_X"][stop], arrays["act_X"][stop], equal_nan=True)
    assert all(a.drive.state is not Lifecycle.ACTIVE for a in runner.ctx.axes.values())
    msgs = [e["message"] for e in events if e["kind"] == "stop"]
    assert "X cannot retract: it is still homing (its drive's quick stop applies)" in msgs
    assert msgs[-1].startswith("axes stopped before referencing was done")
    assert events[-1]["kind"] == "end"


def test_sync_error_leaves_the_coarse_window(run_job, at_cut_fraction) -> None:
    """The axial feed Z drags behind its command on a helical gear: C follows Z's *command*
    (setpoint coupling), so the sync error from the actual positions grows through the
    helical differential long before Z's own following-error limit.  The sync monitor stops
    the machine: coupled stop, X retracted, disengaged only after the hob stopped."""

    def drag_z(r) -> None:  # a load above Z's torque limit (9.5 N m), against its motion
        v = r.ctx.axes["Z"].act_vel_counts_per_s * (1 if r.ctx.axes["Z"].per_unit > 0 else -1)
        r.rt.sim_nodes["Z"].model.set_load_torque_nm(12.0 if v > 0 else -12.0)

    res, runner, arrays, _m, events = run_job(
        "helical-lh-conventional.toml", hooks=[at_cut_fraction(0.3, drag_z)]
    )
    assert not res.completed
    assert res.alarms[0].kind in ("sync_coarse", "sync_retract"), res.alarms
    stopping = arrays["stopping"] > 0
    first = int(np.argmax(stopping))
    coupling = arrays["coupling"]
    assert coupling[first] != 0, "the stop began uncoupled"
    x = arrays["act_X"]
    in_part = stopping & (x < runner.plan.x_clear - 0.01)
    assert (coupling[in_part] != 0).all()
    assert abs(arrays["sync_error_um"][first]) > runner.ctx.monitors.coarse_um
    released = first + int(np.argmax(coupling[first:] == 0))
    assert abs(arrays["vel_B"][released]) < 1.0
    assert res.x_retracted and x[-1] >= runner.plan.x_clear - 0.01
    assert [e["kind"] for e in events][-1] == "end"


def test_an_embedded_simulator_error_is_not_hidden(run_job, at_cut_fraction, check_stop) -> None:
    """An exception inside the simulator's own callbacks (which canopen only logs) is not
    hidden: it becomes the synchronized stop, its reason names the error, and the record
    says so.  It never ends the run with the hob in the part."""

    def break_sim(r) -> None:
        r.rt.simulators["can0"].record_error(RuntimeError("injected simulator bug"), "test hook")

    res, runner, arrays, _meta, events = run_job("spur.toml", hooks=[at_cut_fraction(0.2, break_sim)])
    assert "embedded simulator of bus 'can0' failed in test hook" in (res.stop_reason or "")
    errors = [e for e in events if e["kind"] == "error"]
    assert len(errors) == 1 and "injected simulator bug" in errors[0]["message"]  # reported once
    check_stop(res, runner, arrays, events)
