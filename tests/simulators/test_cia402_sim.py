"""The CiA 402 simulator driven by clients hobsync did not write: canopen's stock
``BaseNode402`` and plain SDO/PDO, over python-can ``virtual``; and its EDS generator."""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from hobsync.simulators.cia402 import DEFAULT_EDS, Cia402Simulator
from hobsync.simulators.cia402_eds import render_eds
from hobsync.simulators.drive_model import DriveModelParams
from tests.helpers.pair_cia402 import ROS2_EDS

NODE = 7
_n = itertools.count()


def wait_for(cond: Callable[[], bool], timeout_s: float = 3.0) -> None:
    """Bounded wait for something the simulator's SYNC thread produces."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.002)


@pytest.fixture
def channel() -> str:
    return f"hobsync-sim-{os.getpid()}-{next(_n)}"


def client(channel: str, eds: str) -> tuple[canopen.Network, BaseNode402]:
    net = canopen.Network()
    net.NOTIFIER_CYCLE = 0.05
    net.connect(interface="virtual", channel=channel)
    node = BaseNode402(NODE, eds)
    net.add_node(node)
    return net, node


@pytest.fixture
def stock(channel: str) -> Iterator[tuple[Cia402Simulator, canopen.Network, BaseNode402]]:
    sim = Cia402Simulator(f"virtual:{channel}", [NODE], params=DriveModelParams.hob_spindle())
    sim.start()
    net, node = client(channel, DEFAULT_EDS)
    try:
        yield sim, net, node
    finally:
        net.sync.stop()
        net.disconnect()
        sim.stop()
    sim.check()


def test_shipped_eds_equals_the_generated_one() -> None:
    assert Path(DEFAULT_EDS).read_text() == render_eds()


def test_stock_basenode402_enable_csv_quick_stop_and_fault_reset(stock: tuple) -> None:
    sim, net, node = stock
    simnode = sim.nodes[NODE]
    node.nmt.state = "PRE-OPERATIONAL"  # BaseNode402's setup asserts on the NMT state
    node.setup_402_state_machine()  # reads our PDO mapping by SDO
    assert 0x6041 in node.tpdo_values and 0x6040 in node.rpdo_pointers
    node.nmt.state = "OPERATIONAL"
    # pitfall 4: SYNC-type RPDOs are not sent by the controlword setter: send them periodically
    node.rpdo[1].start(0.002)
    node.rpdo[2].start(0.002)
    net.sync.start(0.002)

    node.op_mode = "CYCLIC SYNCHRONOUS VELOCITY"
    assert node.op_mode == "CYCLIC SYNCHRONOUS VELOCITY"  # pitfall 5: check it ourselves
    node.state = "OPERATION ENABLED"  # 1. enable
    assert node.state == "OPERATION ENABLED"
    assert simnode.transitions[-3:] == [2, 3, 4]

    target = 2_000_000  # counts/s  2. CSV: velocity actual follows the target
    node.rpdo_pointers[0x60FF].raw = target
    wait_for(lambda: abs(node.tpdo_values[0x606C] - target) < 0.02 * target)
    node.rpdo_pointers[0x60FF].raw = -target // 2
    wait_for(lambda: abs(node.tpdo_values[0x606C] + target // 2) < 0.02 * target)

    node.state = "QUICK STOP ACTIVE"  # 3. quick stop (0x605A default 2: then SWITCH ON DISABLED)
    wait_for(lambda: node.state == "SWITCH ON DISABLED")
    assert simnode.model.at_standstill and 11 in simnode.transitions and 12 in simnode.transitions

    node.state = "OPERATION ENABLED"
    simnode.inject("fault", code=0x3210)  # 4. fault, EMCY, fault reset
    emcy = node.emcy.wait(0x3210, timeout=2.0)
    assert emcy is not None and emcy.code == 0x3210
    wait_for(lambda: node.state == "FAULT")
    assert node.sdo[0x603F].raw == 0x3210
    node.reset_from_fault()
    assert node.state == "OPERATION ENABLED"
    assert 15 in simnode.transitions and simnode.model.fault_code == 0


def test_unsupported_mode_is_refused_by_sdo_abort(stock: tuple) -> None:
    _sim, _net, node = stock
    with pytest.raises(canopen.SdoAbortedError):
        node.sdo[0x6060].raw = 1  # profile position: not in 0x6502
    node.sdo[0x6060].raw = 9
    assert node.sdo[0x6061].raw == 9


def test_remapped_tpdo_is_picked_up(stock: tuple) -> None:
    sim, net, node = stock
    node.nmt.state = "PRE-OPERATIONAL"
    node.tpdo.read()
    tp = node.tpdo[3]
    tp.clear()
    tp.add_variable(0x6064)
    tp.add_variable(0x606C)
    tp.trans_type = 1
    tp.enabled = True
    tp.save()  # pitfall 2: LocalNode keeps old maps unless the simulator re-reads them
    node.nmt.state = "OPERATIONAL"
    sim.nodes[NODE].model.set_position_counts(123_456)
    net.sync.transmit()
    assert tp.wait_for_reception(timeout=2.0) is not None
    assert tp["Position actual value"].raw == 123_456


def test_simulator_heartbeat_consumer_applies_abort_connection(stock: tuple) -> None:
    sim, net, node = stock
    simnode = sim.nodes[NODE]
    node.nmt.state = "PRE-OPERATIONAL"
    node.setup_402_state_machine()
    node.sdo[0x6007].raw = 3  # quick stop when the master goes silent
    node.sdo[0x605A].raw = 6  # ... and stay in QUICK STOP ACTIVE
    node.sdo[0x1016][1].raw = (0x7F << 16) | 100
    node.nmt.state = "OPERATIONAL"
    node.rpdo[1].start(0.002)
    net.sync.start(0.002)
    node.op_mode = "CYCLIC SYNCHRONOUS VELOCITY"
    node.state = "OPERATION ENABLED"
    hb = net.send_periodic(0x77F, [5], 0.02)  # the master's heartbeat
    time.sleep(0.1)  # a few heartbeats arm the consumer (no assertion on this timing)
    assert not simnode.master_lost
    hb.stop()  # the master goes silent: no heartbeat, no RPDOs, no SYNC
    node.rpdo[1].stop()
    net.sync.stop()
    wait_for(lambda: simnode.master_lost)
    assert simnode.state.value == "QUICK STOP ACTIVE"
    assert simnode.transitions[-1] == 11
    assert simnode.emcy_sent[-1] == 0x8130


def test_simulator_runs_from_the_external_ros2_eds(channel: str) -> None:
    sim = Cia402Simulator(f"virtual:{channel}", [NODE], eds=str(ROS2_EDS))
    sim.start()
    net, node = client(channel, str(ROS2_EDS))
    simnode = sim.nodes[NODE]
    try:
        assert node.sdo[0x1000].raw & 0xFFFF == 402
        node.nmt.state = "PRE-OPERATIONAL"
        node.sdo[0x60C2][1].raw = 2  # 2 ms instead of the EDS's 10 ms (no 0x1006 in this EDS)
        node.sdo[0x60C2][2].raw = -3
        # TPDO4 (velocity actual) is disabled in this EDS: enable it by SDO (remapping)
        node.tpdo.read()
        node.tpdo[4].enabled = True
        node.tpdo[4].trans_type = 1
        node.tpdo[4].save()
        node.setup_402_state_machine()
        node.nmt.state = "OPERATIONAL"
        net.sync.start(0.002)  # TPDOs are synchronous; RPDOs (type 255) apply at once
        node.op_mode = "PROFILED VELOCITY"  # CSV is not in this EDS's 0x6502
        assert node.op_mode == "PROFILED VELOCITY"
        node.state = "OPERATION ENABLED"
        assert simnode.period_s == pytest.approx(0.002)
        node.sdo[0x60FF].raw = 500_000
        wait_for(lambda: abs(node.tpdo_values.get(0x606C, 0) - 500_000) < 15_000)
        node.state = "SWITCH ON DISABLED"
        assert simnode.state.value == "SWITCH ON DISABLED"
    finally:
        net.sync.stop()
        net.disconnect()
        sim.stop()
    sim.check()


def test_injections_are_validated(stock: tuple) -> None:
    sim, _net, _node = stock
    with pytest.raises(ValueError, match="unknown injection"):
        sim.nodes[NODE].inject("meteor")
    with pytest.raises(ValueError, match="fault code"):
        sim.nodes[NODE].inject("fault", code=0)
