"""The embedded simulators a machine run starts for ``simulate = true`` buses, and the drive
model of a simulated axis (:func:`~hobsync.simulators.drive_model.params_for`)."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from hobsync.drivers import registry
from hobsync.drivers.base import Bus, DriverFactory, DriveSpec, EmbeddedSimulator, Mode, Setpoint, SimAxis
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.modbus import ModbusPlugin
from hobsync.simulators.cia402 import SIM_HEARTBEAT_TIMEOUT_MS, Cia402Embedded, Cia402Simulator
from hobsync.simulators.drive_model import DriveModelParams, params_for
from hobsync.simulators.modbus import ModbusEmbedded
from tests.helpers.pair_cia402 import LEAN_PROFILE
from tests.helpers.pair_modbus import GENERIC

CYCLE_S = 0.004
_runs = itertools.count()


def axis(letter: str, address: int, profile: str, preset: str = "table", **kw: object) -> SimAxis:
    fields: dict[str, object] = {
        "counts_per_rev": 1 << 17,
        "velocity_limit_rad_s": 100.0,
        "quick_stop_decel_rad_s2": 900.0,
    }
    fields.update(kw)
    return SimAxis(letter, address, str(profile), preset, **fields)  # type: ignore[arg-type]


def run_id() -> str:
    return f"t{os.getpid()}-{next(_runs)}"


# -- params_for ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("preset", "expected"),
    [
        ("hob_spindle", DriveModelParams.hob_spindle()),
        ("table", DriveModelParams.table()),
        ("linear", DriveModelParams.linear_axis()),
    ],
)
def test_params_for_starts_from_the_preset(preset: str, expected: DriveModelParams) -> None:
    p = params_for(axis("C", 1, LEAN_PROFILE, preset))
    assert p.inertia_kg_m2 == expected.inertia_kg_m2 and p.torque_limit_nm == expected.torque_limit_nm
    assert p.counts_per_rev == 1 << 17 and p.quick_stop_decel_rad_s2 == 900.0
    assert p.velocity_limit_rad_s == expected.velocity_limit_rad_s  # the preset's is higher


def test_params_for_raises_the_velocity_limit_and_applies_overrides_last() -> None:
    p = params_for(axis("C", 1, LEAN_PROFILE, velocity_limit_rad_s=1000.0, overrides={"coulomb_nm": 0.0}))
    assert p.velocity_limit_rad_s == 1000.0 and p.coulomb_nm == 0.0
    p = params_for(axis("C", 1, LEAN_PROFILE, overrides={"quick_stop_decel_rad_s2": 50.0}))
    assert p.quick_stop_decel_rad_s2 == 50.0


def test_params_for_refuses_an_unknown_preset() -> None:
    with pytest.raises(ValueError, match=r"axis C: unknown drive model preset 'lathe' \(known: hob_spindle"):
        params_for(axis("C", 1, LEAN_PROFILE, "lathe"))


# -- cia402 ------------------------------------------------------------------------------------
def test_the_cia402_factory_is_the_registered_one() -> None:
    make = registry.load_simulator(Cia402Plugin)
    sim = make("virtual:hobsync-emb", [axis("C", 5, LEAN_PROFILE)], "r1")
    assert isinstance(sim, Cia402Embedded) and isinstance(sim, EmbeddedSimulator)


def test_a_virtual_channel_gets_the_run_id_and_other_interfaces_keep_the_spec() -> None:
    a = [axis("C", 5, LEAN_PROFILE)]
    assert Cia402Embedded("virtual:hobsync-emb", a, "r7").spec == "virtual:hobsync-emb-r7"
    assert Cia402Embedded("udp_multicast:239.74.163.9", a, "r7").spec == "udp_multicast:239.74.163.9"


def test_cia402_nodes_are_the_present_axes_and_options_follow_lockstep() -> None:
    axes = [axis("C", 5, LEAN_PROFILE), axis("Z", 6, LEAN_PROFILE, "linear", present=False)]
    sim = Cia402Embedded("virtual:hobsync-emb", axes, run_id())
    assert set(sim.nodes) == {"C"} and list(sim.simulator.nodes) == [5]
    assert sim.nodes["C"].model.params.counts_per_rev == 1 << 17
    assert isinstance(sim.lockstep_peer, Cia402Simulator)
    assert sim.drive_options(lockstep=True) == {}
    loose = {"drive_consumer_ms": SIM_HEARTBEAT_TIMEOUT_MS, "master_consumer_ms": SIM_HEARTBEAT_TIMEOUT_MS}
    assert sim.drive_options(lockstep=False) == loose


def test_cia402_check_raises_what_the_simulator_met() -> None:
    sim = Cia402Embedded("virtual:hobsync-emb", [axis("C", 5, LEAN_PROFILE)], run_id())
    sim.check()
    sim.record_error(ValueError("boom"), "test hook")
    assert [w for w, _ in sim.errors] == ["test hook"]
    with pytest.raises(RuntimeError, match=r"^test hook: ValueError\('boom'\)$") as info:
        sim.check()
    assert isinstance(info.value.__cause__, ValueError)


@contextmanager
def running(sim: EmbeddedSimulator, plugin: type[DriverFactory]) -> Iterator[Bus]:
    """``sim`` started and a bus of ``plugin`` opened on its spec; stopped and checked after."""
    sim.start()
    try:
        bus = plugin.create_bus(sim.spec, {})
        bus.open()
        try:
            yield bus
        finally:
            bus.close()
    finally:
        sim.stop()
    sim.check()


def test_a_master_configures_and_enables_a_drive_of_the_embedded_simulator_in_lockstep() -> None:
    sim = Cia402Embedded("virtual:hobsync-emb", [axis("C", 5, LEAN_PROFILE)], run_id())
    with running(sim, Cia402Plugin) as bus:
        assert sim.lockstep_peer is not None and bus.offer_lockstep(sim.lockstep_peer)
        spec = DriveSpec("C", 5, LEAN_PROFILE, CYCLE_S, sim.drive_options(True))
        drive = Cia402Plugin.create_drive(spec, bus)
        drive.configure()
        now = [0.0]
        assert bus.enter_lockstep(lambda: now[0])
        owner = object()
        drive.claim(owner)
        drive.activate(Mode.CSP)
        for k in range(1, 40):
            now[0] += CYCLE_S
            bus.begin_cycle(k, 0.0)
            a = drive.read()
            if drive.is_enabled:
                drive.write(Setpoint(position_counts=a.position_counts), owner=owner)
            bus.end_cycle(k)
        assert drive.is_enabled
        bus.leave_lockstep()
        drive.shutdown()


# -- modbus ------------------------------------------------------------------------------------
def test_modbus_spec_is_the_loopback_port_once_started_and_the_clock_moves_per_cycle() -> None:
    make = registry.load_simulator(ModbusPlugin)
    axes = [axis("B", 5, GENERIC), axis("C", 6, GENERIC, present=False)]
    sim = make("tcp:127.0.0.1:5020", axes, run_id())
    assert isinstance(sim, ModbusEmbedded)
    assert set(sim.nodes) == {"B"} and sim.nodes["B"].device_id == 5
    assert sim.lockstep_peer is None and sim.drive_options(lockstep=False) == {}
    with running(sim, ModbusPlugin) as bus:
        host, port = sim.spec.removeprefix("tcp:").rsplit(":", 1)
        assert host == "127.0.0.1" and int(port) == sim.simulator.port > 0
        assert ModbusPlugin.bus_spec_problem(sim.spec) is None
        sim.after_cycle(0.004)
        sim.after_cycle(0.004)
        assert sim.clock_s == pytest.approx(0.008)
        drive = ModbusPlugin.create_drive(DriveSpec("B", 5, str(GENERIC), CYCLE_S), bus)
        drive.configure()
        assert drive.read().state == "SWITCH ON DISABLED"
        sim.inject("fault", device_id=5, code=0x2310)
        assert sim.nodes["B"].model.fault_code == 0x2310
        drive.shutdown()


def test_modbus_check_raises_what_the_simulator_met() -> None:
    sim = ModbusEmbedded("tcp:127.0.0.1:5020", [axis("B", 5, Path(GENERIC))], run_id())
    sim.record_error(KeyError("x"), "device 5 action hook")
    with pytest.raises(RuntimeError, match=r"^device 5 action hook: KeyError\('x'\)$"):
        sim.check()
