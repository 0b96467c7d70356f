"""``EmbeddedSimulator.inject`` (``hobsync run --fault``) for both protocols: every kind,
the frames it really puts on the bus, the node's reaction and what the master sees.

The CiA 402 adapter runs in lockstep with a master bus (as in a run on a simulated clock):
the third party's frames wait in the ``virtual`` queues and reach the simulator and the
master in the next ``begin_cycle``.  A listener of its own on the channel sees every frame.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import can
import pytest

from hobsync.controller.errors import DriveError
from hobsync.drivers.base import (
    FAULT_KINDS,
    DriveEvent,
    DriveSpec,
    EventKind,
    Fault,
    Lifecycle,
    Mode,
    Setpoint,
    SimAxis,
)
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402.drive import Cia402Drive
from hobsync.drivers.modbus import ModbusPlugin
from hobsync.drivers.modbus.drive import ModbusDrive
from hobsync.simulators.cia402 import Cia402Embedded
from hobsync.simulators.cia402_inject import GARBAGE_EMCY
from hobsync.simulators.modbus import ModbusEmbedded
from tests.helpers.pair_cia402 import LEAN_PROFILE
from tests.helpers.pair_modbus import GENERIC

CYCLE_S = 0.002
B, C = 1, 2
_runs = itertools.count()


def axis(letter: str, address: int, profile: str, preset: str) -> SimAxis:
    return SimAxis(letter, address, profile, preset, 1 << 20, 400.0, 3000.0)


@dataclass
class Cia402Run:
    sim: Cia402Embedded
    bus: object
    drives: dict[str, Cia402Drive]
    listener: can.BusABC
    now: list[float] = field(default_factory=lambda: [0.0])
    cycle: int = 0
    events: list[DriveEvent] = field(default_factory=list)
    raised: list[DriveError] = field(default_factory=list)
    owner: object = field(default_factory=object)

    def step(self, n: int = 1, mid: Callable[[], None] | None = None) -> None:
        """``n`` engine cycles; ``mid()`` runs in the first one between begin and end, where
        a run's ``--fault`` injection happens."""
        for i in range(n):
            self.cycle += 1
            self.now[0] += CYCLE_S
            self.bus.begin_cycle(self.cycle, 0.0)  # type: ignore[attr-defined]
            if mid is not None and i == 0:
                mid()
            for d in self.drives.values():
                try:
                    a = d.read()
                except DriveError as exc:
                    self.raised.append(exc)
                    continue
                if d.is_enabled:
                    d.write(Setpoint(position_counts=a.position_counts), owner=self.owner)
            self.bus.end_cycle(self.cycle)  # type: ignore[attr-defined]

    def frames(self) -> list[tuple[int, bytes]]:
        out = []
        while (msg := self.listener.recv(0.0)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out

    def kinds(self, kind: EventKind) -> list[DriveEvent]:
        return [e for e in self.events if e.kind is kind]


@contextmanager
def cia402_run() -> Iterator[Cia402Run]:
    axes = [axis("B", B, LEAN_PROFILE, "hob_spindle"), axis("C", C, LEAN_PROFILE, "table")]
    sim = Cia402Embedded("virtual:hobsync-inj", axes, f"i{os.getpid()}-{next(_runs)}")
    sim.start()
    listener = can.Bus(interface="virtual", channel=sim.simulator.channel)
    bus = Cia402Plugin.create_bus(sim.spec, {})
    try:
        bus.open()
        drives = {}
        for letter, n in (("B", B), ("C", C)):
            d = Cia402Plugin.create_drive(
                DriveSpec(letter, n, LEAN_PROFILE, CYCLE_S, sim.drive_options(True)), bus
            )
            assert isinstance(d, Cia402Drive)
            drives[letter] = d
        run = Cia402Run(sim, bus, drives, listener)
        for d in drives.values():
            d.add_listener(run.events.append)
            d.configure()
        assert sim.lockstep_peer is not None and bus.offer_lockstep(sim.lockstep_peer)
        assert bus.enter_lockstep(lambda: run.now[0])
        for d in drives.values():
            d.claim(run.owner)
            d.activate(Mode.CSP)
        run.step(30)
        assert all(d.is_enabled for d in drives.values())
        run.frames()
        yield run
        bus.leave_lockstep()
        for d in drives.values():
            d.shutdown()
    finally:
        bus.close()
        listener.shutdown()
        sim.stop()
    sim.check()


def test_the_cia402_adapter_offers_every_fault_kind_and_modbus_two() -> None:
    assert Cia402Embedded.fault_kinds == frozenset(FAULT_KINDS)
    assert ModbusEmbedded.fault_kinds == {"drive-fault", "drop-frames"}


def test_drive_fault_on_two_nodes_in_the_same_cycle() -> None:
    with cia402_run() as r:
        r.sim.inject(Fault("drive-fault", nodes=(B, C), params={"code": 0x3210}))
        nodes = r.sim.simulator.nodes
        assert nodes[B].emcy_sent[-1] == nodes[C].emcy_sent[-1] == 0x3210  # before any further SYNC
        assert nodes[B].sync_count == nodes[C].sync_count
        r.step(3)
        emcys = [(c, d[:2]) for c, d in r.frames() if c in (o.COB_EMCY + B, o.COB_EMCY + C)]
        assert {c for c, _ in emcys} == {o.COB_EMCY + B, o.COB_EMCY + C}
        faults = r.kinds(EventKind.FAULT)
        assert {e.axis for e in faults} == {"B", "C"} and {e.cycle for e in faults} == {r.cycle - 2}


def test_heartbeat_stop_silences_the_nodes_heartbeat() -> None:
    with cia402_run() as r:
        r.sim.inject(Fault("heartbeat-stop", nodes=(C,)))
        r.step(200)  # 400 ms > master_consumer_ms 300
        assert not any(c == o.COB_HEARTBEAT + C for c, _ in r.frames()[-100:])
        assert [e.axis for e in r.kinds(EventKind.HEARTBEAT_LOST)] == ["C"]


def test_bus_off_is_silence_for_ms_then_emcy_8140() -> None:
    with cia402_run() as r:
        r.sim.inject(Fault("bus-off", nodes=(B,), params={"ms": 20}))
        r.step(5)
        produced = {o.tpdo_cob_id(1, B), o.tpdo_cob_id(2, B), o.COB_EMCY + B, o.COB_HEARTBEAT + B}
        assert not any(c in produced for c, _ in r.frames())  # node B says nothing
        r.step(20)
        assert o.EMCY_BUS_OFF_RECOVERED in r.sim.simulator.nodes[B].emcy_sent
        assert any(e.axis == "B" for e in r.kinds(EventKind.STALE_DATA))


@pytest.mark.parametrize(
    ("command", "cmd", "state"),
    [
        ("stop", o.NMT_CMD_STOP, "STOPPED"),
        ("preop", o.NMT_CMD_ENTER_PRE_OPERATIONAL, "PRE-OPERATIONAL"),
        ("reset", o.NMT_CMD_RESET_NODE, "PRE-OPERATIONAL"),
        ("reset-comm", o.NMT_CMD_RESET_COMMUNICATION, "PRE-OPERATIONAL"),
    ],
)
@pytest.mark.parametrize("all_nodes", [False, True], ids=["node", "all"])
def test_nmt_is_a_real_nmt_frame_from_a_third_party(
    command: str, cmd: int, state: str, all_nodes: bool
) -> None:
    with cia402_run() as r:
        fault = (
            Fault("nmt", all_nodes=True, params={"command": command})
            if all_nodes
            else Fault("nmt", nodes=(C,), params={"command": command})
        )
        r.sim.inject(fault)
        assert r.sim.third_party.sent == [(o.COB_NMT, bytes([cmd, o.NMT_ALL_NODES if all_nodes else C]))]
        r.step(1)  # the master sees it in this begin_cycle
        assert any("foreign NMT command" in e.message for e in r.kinds(EventKind.PROTOCOL))
        r.step(30)
        hit = [B, C] if all_nodes else [C]
        for n in (B, C):
            assert (r.sim.simulator.nodes[n].local.nmt.state == state) is (n in hit)
        faulted = {e.axis for e in r.kinds(EventKind.FAULT)}
        assert faulted == ({"B", "C"} if all_nodes else {"C"})


def test_emcy_garbage_is_a_3_byte_frame_and_a_protocol_event() -> None:
    with cia402_run() as r:
        r.sim.inject(Fault("emcy-garbage", nodes=(B,)))
        r.step(1)
        assert (o.COB_EMCY + B, GARBAGE_EMCY) in r.frames()
        assert any(
            e.axis == "B" and "malformed EMCY from node 1" in e.message for e in r.kinds(EventKind.PROTOCOL)
        )
        assert not r.kinds(EventKind.FAULT) and r.drives["B"].state is Lifecycle.ACTIVE


@pytest.mark.parametrize("pdo", ["rpdo1", "rpdo2", "tpdo1", "tpdo2"])
def test_short_pdo_is_a_4_byte_frame_on_that_cob_id(pdo: str) -> None:
    cob = {
        "rpdo1": o.rpdo_cob_id(1, C),
        "rpdo2": o.rpdo_cob_id(2, C),
        "tpdo1": o.tpdo_cob_id(1, C),
        "tpdo2": o.tpdo_cob_id(2, C),
    }[pdo]
    with cia402_run() as r:
        r.sim.inject(Fault("short-pdo", nodes=(C,), params={"pdo": pdo}))
        r.step(2)
        assert (cob, bytes(4)) in r.frames()
        texts = [e.message for e in r.kinds(EventKind.PROTOCOL) if e.axis == "C"]
        if pdo.startswith("rpdo"):  # our COB-ID: foreign; the drive discards it (EMCY 0x8210)
            assert any(f"frame on our COB-ID 0x{cob:03X}" in t for t in texts), texts
            assert o.EMCY_PDO_LENGTH in r.sim.simulator.nodes[C].emcy_sent
            assert any("discarded a frame: EMCY 0x8210" in t for t in texts), texts
        else:  # the drive's COB-ID: a short TPDO
            assert any(f"{pdo.upper()} from node {C} has 4 bytes" in t for t in texts), texts
        assert r.drives["C"].state is Lifecycle.ACTIVE and not r.raised


def test_foreign_sync_sends_count_syncs_and_the_master_calls_them_foreign() -> None:
    with cia402_run() as r:
        syncs = r.sim.simulator.nodes[B].sync_count
        r.step(1, mid=lambda: r.sim.inject(Fault("foreign-sync", params={"count": 3})))
        frames = r.frames()
        assert sum(1 for c, _ in frames if c == o.COB_SYNC) == 3 + 1  # theirs and our one
        node = r.sim.simulator.nodes[B]
        assert node.sync_count == syncs + 4  # a drive cannot tell them apart ...
        assert node.syncs_at_once == 3  # ... but at one instant they are one step, not four
        r.step(1)  # the master reads its queue in the next begin_cycle
        assert {e.axis for e in r.kinds(EventKind.PROTOCOL) if "foreign SYNC" in e.message} == {"B", "C"}


def test_drop_frames_drops_that_many_tpdos() -> None:
    with cia402_run() as r:
        r.sim.inject(Fault("drop-frames", nodes=(B,), params={"count": 2}))
        r.step(1)
        tp1 = [c for c, _ in r.frames() if c == o.tpdo_cob_id(1, B)]
        assert tp1 == []
        assert r.sim.simulator.nodes[B].drop_tpdo_left == 1
        r.step(3)
        assert r.sim.simulator.nodes[B].drop_tpdo_left == 0


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        (Fault("meltdown", nodes=(B,)), "unknown fault kind 'meltdown'"),
        (Fault("drive-fault", nodes=(9,), params={"code": 0x2310}), "no simulated node at address(es) [9]"),
        (Fault("drive-fault", nodes=(B,)), "parameter(s) ['code'] required"),
        (
            Fault("drive-fault", nodes=(B,), params={"code": 0x2310, "volts": 3}),
            "unknown parameter(s) ['volts']",
        ),
        (Fault("drive-fault", nodes=(B,), params={"code": 0x10000}), "code must be 1..0xffff"),
        (Fault("nmt", nodes=(B,), params={"command": "explode"}), "command must be one of stop, preop"),
        (Fault("short-pdo", nodes=(B,), params={"pdo": "rpdo5"}), "pdo must be one of rpdo1"),
        (Fault("foreign-sync", nodes=(B,)), "it takes no node"),
        (Fault("drop-frames", nodes=(B,), params={"count": 0}), "count must be a positive integer"),
        (Fault("heartbeat-stop"), "needs a node"),
    ],
)
def test_bad_faults_are_value_errors_before_anything_is_sent(fault: Fault, words: str) -> None:
    sim = Cia402Embedded(
        "virtual:hobsync-inj", [axis("B", B, LEAN_PROFILE, "hob_spindle")], f"v{next(_runs)}"
    )
    with pytest.raises(ValueError) as info:
        sim.inject(fault)
    assert words in str(info.value)
    assert sim.third_party.sent == []


# -- modbus ---------------------------------------------------------------------------------------


@contextmanager
def modbus_run() -> Iterator[tuple[ModbusEmbedded, ModbusDrive, list[DriveEvent]]]:
    sim = ModbusEmbedded("tcp:127.0.0.1:5020", [axis("B", 5, str(GENERIC), "hob_spindle")], f"m{next(_runs)}")
    sim.start()
    bus = ModbusPlugin.create_bus(sim.spec, {})
    try:
        bus.open()
        drive = ModbusPlugin.create_drive(DriveSpec("B", 5, str(GENERIC), 0.004), bus)
        assert isinstance(drive, ModbusDrive)
        events: list[DriveEvent] = []
        drive.add_listener(events.append)
        drive.configure()
        yield sim, drive, events
        drive.shutdown()
    finally:
        bus.close()
        sim.stop()
    sim.check()


def modbus_cycles(sim: ModbusEmbedded, drive: ModbusDrive, n: int) -> list[DriveError]:
    raised = []
    for k in range(n):
        drive.bus.begin_cycle(k, 0.5)
        try:
            drive.read()
        except DriveError as exc:
            raised.append(exc)
        drive.bus.end_cycle(k)
        assert drive.bus.wait_idle(2.0)
        sim.after_cycle(0.004)
    return raised


def test_modbus_drive_fault_sets_the_alarm_register() -> None:
    with modbus_run() as (sim, drive, events):
        sim.inject(Fault("drive-fault", nodes=(5,), params={"code": 0x7121}))
        assert sim.nodes["B"].model.fault_code == 0x7121
        modbus_cycles(sim, drive, 3)
        assert drive.state is Lifecycle.FAULT
        assert any(e.kind is EventKind.FAULT and e.code == 0x7121 for e in events)


def test_modbus_drop_frames_leaves_that_many_requests_unanswered() -> None:
    with modbus_run() as (sim, drive, events):
        sim.inject(Fault("drop-frames", nodes=(5,), params={"count": 1}))
        modbus_cycles(sim, drive, 3)
        assert any(e.kind is EventKind.RETRY for e in events)  # one read answered on the retry
        assert drive.state is Lifecycle.INACTIVE


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        (Fault("nmt", nodes=(5,), params={"command": "stop"}), "cannot inject 'nmt'"),
        (Fault("drive-fault", nodes=(6,), params={"code": 1}), "no simulated device at [6]"),
        (Fault("drop-frames", nodes=(5,), params={"count": -1}), "takes one parameter count"),
    ],
)
def test_modbus_refuses_other_kinds_and_bad_faults(fault: Fault, words: str) -> None:
    sim = ModbusEmbedded("tcp:127.0.0.1:5020", [axis("B", 5, str(GENERIC), "hob_spindle")], f"m{next(_runs)}")
    with pytest.raises(ValueError) as info:
        sim.inject(fault)
    assert words in str(info.value)
