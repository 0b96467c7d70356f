"""Modbus RTU: the driver and the simulator on the two ends of a socat pty pair."""

from __future__ import annotations

import pytest

from hobsync.controller.errors import BusError, DriveTimeout
from hobsync.drivers.base import EventKind, Lifecycle, Mode, Setpoint
from hobsync.drivers.modbus.regmap import rtu_cycle_s
from tests.helpers.pair_modbus import DELTA, HAVE_SOCAT, RTU_BAUD, Cycler, modbus_pair

pytestmark = pytest.mark.skipif(not HAVE_SOCAT, reason="socat is not installed (.ci/run installs it)")

V = 300_000  #: counts/s


def test_rtu_round_trip_streams_velocity_with_position_feedback() -> None:
    with modbus_pair("rtu") as p:
        c = Cycler(p)
        p.sim.model.set_position_counts(77_777)
        c.configure()
        assert p.drive.read().position_counts == 77_777
        # the minimum cycle is the RTU wire time at this baud rate, not the map's 2 ms
        assert p.drive.capabilities.min_cycle_s == pytest.approx(rtu_cycle_s(p.drive.map, RTU_BAUD))
        assert p.drive.capabilities.min_cycle_s > 0.01
        c.enable(Mode.CSV)
        positions = []
        for _ in range(40):
            a = c.cycle(Setpoint(velocity_counts_per_s=V))
            positions.append(a.position_counts)
        assert a.velocity_counts_per_s == pytest.approx(V, rel=0.01)
        assert p.sim.model.velocity_counts_per_s == pytest.approx(V, rel=0.01)
        step = positions[-1] - positions[-2]
        assert step == pytest.approx(V * p.cycle_s, rel=0.02)
        assert a.age_cycles == 0 and c.kinds(EventKind.FAULT) == []


def test_two_drives_share_one_rtu_line() -> None:
    with modbus_pair("rtu", device_ids=(3, 7), cycle_s=0.04) as p:
        c = Cycler(p)
        d3, d7 = p.drives[3], p.drives[7]
        c.configure(d3, d7)
        one = p.drive.capabilities.min_cycle_s
        assert one == pytest.approx(2 * rtu_cycle_s(d3.map, RTU_BAUD))  # the line is shared
        c.enable(Mode.PROFILE_VELOCITY, d3, d7)
        for _ in range(30):
            out = c.cycle_all({d3: Setpoint(velocity_counts_per_s=V), d7: Setpoint(velocity_counts_per_s=-V)})
        assert p.sim.drive(3).model.velocity_counts_per_s == pytest.approx(V, rel=0.01)
        assert p.sim.drive(7).model.velocity_counts_per_s == pytest.approx(-V, rel=0.01)
        a3, a7 = out[d3], out[d7]
        assert not isinstance(a3, Exception) and not isinstance(a7, Exception)
        assert a3.age_cycles == 0 and a7.age_cycles == 0
        assert a3.velocity_counts_per_s == pytest.approx(V, rel=0.01)
        assert a7.velocity_counts_per_s == pytest.approx(-V, rel=0.01)


def test_rtu_silence_is_a_timeout_after_bounded_retries() -> None:
    with modbus_pair("rtu") as p:
        c = Cycler(p)
        c.configure()
        p.sim.inject("drop", function_code=3)
        exc = c.until_error()
        assert isinstance(exc, DriveTimeout) and "no answer after 3 attempt(s)" in str(exc)
        assert len(c.kinds(EventKind.RETRY)) == 2


def test_rtu_line_loss_is_bus_error() -> None:
    with modbus_pair("rtu") as p:
        c = Cycler(p)
        c.configure()
        c.enable(Mode.CSV)
        assert p.pty is not None
        p.pty.close()  # the USB adapter / cable is gone
        exc = c.until_error(Setpoint(velocity_counts_per_s=V))
        assert isinstance(exc, BusError)
        assert p.drive.state is Lifecycle.FAULT
        assert len(c.kinds(EventKind.BUS)) == 1


def test_rtu_server_gone_silent_is_a_timeout_not_a_bus_error() -> None:
    # on a serial line a dead drive is silence: the port itself is still there
    with modbus_pair("rtu") as p:
        c = Cycler(p)
        c.configure()
        p.sim.inject("disconnect")
        exc = c.until_error()
        assert isinstance(exc, DriveTimeout)


def test_delta_map_over_rtu_with_its_inter_frame_silence() -> None:
    with modbus_pair("rtu", map_path=DELTA, cycle_s=0.1) as p:
        c = Cycler(p)
        assert p.drive.capabilities.min_cycle_s == pytest.approx(rtu_cycle_s(p.drive.map, RTU_BAUD))
        assert p.drive.capabilities.min_cycle_s > 0.08
        sent_before = p.bus.transactions
        c.configure()
        assert p.bus.transactions - sent_before == 2 * len(p.drive.map.init) + 3
        c.enable(Mode.PROFILE_VELOCITY)
        for _ in range(3):
            a = c.cycle(Setpoint(velocity_counts_per_s=500_000))
        assert a.state == "OPERATION ENABLED"
        assert p.sim.model.velocity_counts_per_s == pytest.approx(500_000, rel=0.01)
