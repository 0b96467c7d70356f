"""Rogue frames on the bus of a running CiA 402 axis: malformed, foreign, NMT from someone else.

Every frame here is a real frame from a second python-can bus object on the same
``virtual`` channel (a third party): it crosses the bus, the simulator and the master's
receive path.  Nothing may raise in a receive thread; a protocol problem is a PROTOCOL
event (an alarm, the drive stays commandable), a lost node a DriveFault naming it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import pytest

from hobsync.controller.errors import DriveError, DriveFault
from hobsync.drivers.base import EventKind, Lifecycle, Mode, Setpoint
from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402.emcy import classify
from hobsync.drivers.cia402.screen import EchoLog
from hobsync.simulators.drive_model import DriveModelParams
from tests.helpers.pair_cia402 import LEAN_PROFILE, NODE_ID, Rig, rig
from tests.helpers.pair_cia402 import PROFILE as FULL_PROFILE

N = NODE_ID


@contextmanager
def third_party(r: Rig) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=r.simulator.channel)
    try:
        yield bus
    finally:
        bus.shutdown()


def send(bus: can.BusABC, cob_id: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))


def hold(a: object) -> Setpoint:
    return Setpoint(position_counts=a.position_counts)  # type: ignore[attr-defined]


def protocol(r: Rig) -> list[str]:
    return [e.message for e in r.events if e.kind is EventKind.PROTOCOL]


@pytest.fixture
def lean() -> Iterator[Rig]:
    with rig("proto", profile=LEAN_PROFILE) as r:
        r.enable(Mode.CSP)
        r.run(5, hold)
        yield r


# -- malformed frames of the drive ----------------------------------------------------------------


def test_a_3_byte_emcy_is_a_protocol_event_not_a_fault_nor_an_exception(lean: Rig) -> None:
    r = lean
    with third_party(r) as tp:
        send(tp, o.COB_EMCY + N, bytes([0x10, 0x23, 0x01]))
        r.run(5, hold)  # read() raises nothing
    assert any(f"malformed EMCY from node {N}: 10 23 01" in m for m in protocol(r)), protocol(r)
    ev = next(e for e in r.events if e.kind is EventKind.PROTOCOL)
    assert isinstance(ev.error, DriveError) and ev.axis == "C"
    assert r.drive.state is Lifecycle.ACTIVE and r.drive.is_enabled
    assert not any(e.kind is EventKind.FAULT for e in r.events)


def test_a_short_tpdo_is_a_protocol_event_and_ignored(lean: Rig) -> None:
    r = lean
    before = r.step(hold).position_counts
    with third_party(r) as tp:
        send(tp, o.tpdo_cob_id(1, N), bytes(4))  # TPDO1 maps 6 bytes
        r.run(3, hold)
    texts = protocol(r)
    assert any(f"TPDO1 from node {N} has 4 bytes, its mapping 6" in m for m in texts), texts
    assert abs(r.step(hold).position_counts - before) < 1000  # the zeros were not taken as a position
    assert r.drive.state is Lifecycle.ACTIVE


def test_malformed_heartbeat_and_sdo_answer_are_protocol_events(lean: Rig) -> None:
    r = lean
    with third_party(r) as tp:
        send(tp, o.COB_HEARTBEAT + N, b"")
        send(tp, o.COB_SDO_TX + N, bytes(3))
        r.run(3, hold)
    texts = protocol(r)
    assert any(f"malformed heartbeat from node {N}" in m for m in texts), texts
    assert any(f"malformed SDO answer from node {N}" in m for m in texts), texts
    assert r.drive.state is Lifecycle.ACTIVE


@pytest.mark.parametrize(("register", "faults"), [(0, False), (o.ERR_REG_GENERIC, True)])
def test_an_unknown_emcy_code_faults_only_when_its_error_register_says_so(
    lean: Rig, register: int, faults: bool
) -> None:
    r = lean
    code = 0x2399  # not in the table: described by its class
    assert classify(code, register).severity == ("fault" if faults else "warning")
    with third_party(r) as tp:
        send(tp, o.COB_EMCY + N, code.to_bytes(2, "little") + bytes([register]) + bytes(5))
        if faults:
            with pytest.raises(DriveFault, match="current error"):
                r.run(5, hold)
        else:
            r.run(5, hold)
    assert any(e.kind is EventKind.EMCY and e.code == code for e in r.events)
    assert (r.drive.state is Lifecycle.FAULT) is faults


# -- foreign frames on our own COB-IDs ----------------------------------------------------------------


def test_foreign_syncs_mid_cycle_are_protocol_events_on_every_drive() -> None:
    with rig("fsync", profile=LEAN_PROFILE) as r:
        r.enable(Mode.CSP)
        r.run(5, hold)
        assert protocol(r) == []  # our own SYNCs are never foreign
        with third_party(r) as tp:
            for _ in range(3):
                send(tp, o.COB_SYNC, b"")
            r.run(3, hold)
        texts = protocol(r)
        assert any("foreign SYNC: a second master on the bus" in m and "(3 frames)" in m for m in texts), (
            texts
        )
        assert r.bus.screen.foreign_frames == 3
        assert r.drive.state is Lifecycle.ACTIVE  # an alarm: the drive can still be commanded


def test_a_frame_on_our_rpdo_cob_id_is_foreign_and_never_reaches_canopen(lean: Rig) -> None:
    r = lean
    with third_party(r) as tp:
        send(tp, o.rpdo_cob_id(1, N), bytes(4))
        r.run(3, hold)
    assert any(
        f"frame on our COB-ID 0x{o.rpdo_cob_id(1, N):03X} (RPDO1 of node {N}) that we did not send" in m
        for m in protocol(r)
    ), protocol(r)
    # the drive discarded it too (CiA 301: shorter than the mapping) and said so
    assert o.EMCY_PDO_LENGTH in r.sim.emcy_sent
    assert any(e.kind is EventKind.EMCY and e.code == o.EMCY_PDO_LENGTH for e in r.events)
    assert r.drive.state is Lifecycle.ACTIVE and r.drive.is_enabled
    r.run(5, hold)  # our own RPDO1 still encodes and goes out: canopen's map never saw 4 bytes


def test_echo_log_tells_echoes_from_foreign_copies() -> None:
    log = EchoLog(echoes=True)
    log.sent(o.COB_SYNC, b"")
    ours = can.Message(arbitration_id=o.COB_SYNC, data=b"", timestamp=0.0)
    assert log.is_echo(ours)  # the echo of our SYNC (timestamp 0: "now")
    assert not log.is_echo(ours)  # a second copy is not: the entry was used up
    assert not EchoLog(echoes=False).is_echo(ours)  # a bus that does not echo: everything is foreign
    own = can.Message(arbitration_id=o.COB_SYNC, data=b"", is_rx=False)
    assert EchoLog(echoes=False).is_echo(own)  # python-can marks our own frames


# -- NMT from someone else ----------------------------------------------------------------------------

NMT_CASES = [
    ("stop", o.NMT_CMD_STOP, "left OPERATIONAL: STOPPED"),
    ("preop", o.NMT_CMD_ENTER_PRE_OPERATIONAL, "left OPERATIONAL: PRE-OPERATIONAL"),
    ("reset", o.NMT_CMD_RESET_NODE, "rebooted (boot-up message"),
    ("reset-comm", o.NMT_CMD_RESET_COMMUNICATION, "rebooted (boot-up message"),
]


@pytest.mark.parametrize("to_all", [False, True], ids=["to-node", "to-all"])
@pytest.mark.parametrize(("name", "cmd", "what"), NMT_CASES, ids=[c[0] for c in NMT_CASES])
def test_a_foreign_nmt_command_faults_the_axis_naming_the_node_and_what_happened(
    name: str, cmd: int, what: str, to_all: bool
) -> None:
    with rig(f"nmt-{name}", profile=LEAN_PROFILE, params=DriveModelParams.hob_spindle()) as r:
        r.enable(Mode.CSP)
        r.run(5, hold)
        with third_party(r) as tp:
            send(tp, o.COB_NMT, bytes([cmd, o.NMT_ALL_NODES if to_all else N]))
            with pytest.raises(DriveFault, match=f"node {N}"):
                r.run(20, hold)
        r.run(30)  # in FAULT nothing raises again and nothing waits for the lost node
        assert r.drive.state is Lifecycle.FAULT
        command = o.NMT_COMMAND_NAMES[cmd]
        # the fault (or, when the drive's EMCY came first, the state event after it) names the
        # node, what happened and the command seen
        texts = [e.message for e in r.events if e.kind in (EventKind.FAULT, EventKind.STATE)]
        told = [t for t in texts if f"node {N} {what}" in t]
        assert told and f"foreign NMT command '{command}'" in told[0], texts
        assert any(f"foreign NMT command '{command}'" in m for m in protocol(r))


def test_a_reset_node_is_never_re_enabled_and_reset_fault_refuses_until_configure() -> None:
    with rig("nmt-reboot", profile=LEAN_PROFILE) as r:
        r.enable(Mode.CSP)
        r.run(5, hold)
        with third_party(r) as tp:
            send(tp, o.COB_NMT, bytes([o.NMT_CMD_RESET_NODE, N]))
            with pytest.raises(DriveFault, match="rebooted"):
                r.run(10, hold)
            sent = r.drive._tx.frames_sent
            send(tp, o.COB_NMT, bytes([o.NMT_CMD_START, N]))  # someone starts it again
            r.run(40)
        assert r.drive._tx.frames_sent == sent  # no RPDO went to the rebooted node
        assert r.sim.state is not r.sim.state.OPERATION_ENABLED
        with pytest.raises(DriveError, match=f"node {N} rebooted .* configure\\(\\) it again"):
            r.drive.reset_fault()
        assert r.drive.state is Lifecycle.FAULT
        r.drive.configure()  # allowed in FAULT for a rebooted node; it stays in FAULT
        assert r.drive.state is Lifecycle.FAULT
        r.drive.reset_fault()
        r.until(lambda: r.drive.state is Lifecycle.INACTIVE and r.drive._reset_cycles is None, 40)
        r.enable(Mode.CSP)  # only now, explicitly
        r.run(5, hold)
        assert r.drive.is_enabled


# -- the drive-side stop ramp 0x6085 ------------------------------------------------------------------


def test_stop_decel_goes_out_in_rpdo2_clamped_and_none_keeps_the_last(lean: Rig) -> None:
    r = lean
    assert r.drive.capabilities.stop_ramp
    assert r.sim._stop_decel == r.drive._stop_decel  # until a setpoint says: the drive's own
    r.run(2, lambda a: Setpoint(position_counts=a.position_counts, stop_decel_counts_per_s2=123_456))
    assert r.sim._stop_decel == 123_456
    r.run(2, hold)  # None: unchanged
    assert r.sim._stop_decel == 123_456
    r.run(2, lambda a: Setpoint(position_counts=a.position_counts, stop_decel_counts_per_s2=1 << 40))
    assert r.sim._stop_decel == o.UINT32_MAX
    assert r.sim.local.sdo[o.QUICK_STOP_DECELERATION].raw == o.UINT32_MAX  # SDO reads what was latched


def test_without_0x6085_mapped_the_option_is_written_by_sdo_at_configure() -> None:
    with rig(
        "qsd-full", profile=FULL_PROFILE, options={"quick_stop_deceleration_counts_per_s2": 777_000}
    ) as r:
        assert not r.drive.capabilities.stop_ramp
        assert r.sim._stop_decel == 777_000
        assert r.sim.local.sdo[o.QUICK_STOP_DECELERATION].raw == 777_000


def test_the_eds_offers_0x6085_mappable_with_the_drive_models_default() -> None:
    from hobsync.simulators.cia402_eds import QUICK_STOP_DECELERATION_DEFAULT
    from hobsync.simulators.drive_params import decel_counts_per_s2

    text = Path(LEAN_PROFILE).with_name("hobsync-cia402.eds").read_text()
    section = text.split(f"[{o.QUICK_STOP_DECELERATION:04X}]")[1].split("\n\n")[0]
    assert "AccessType=rw" in section and "PDOMapping=1" in section
    assert f"DefaultValue={QUICK_STOP_DECELERATION_DEFAULT}" in section
    assert decel_counts_per_s2(DriveModelParams()) == QUICK_STOP_DECELERATION_DEFAULT
