"""The simulated CiA 402 drive when frames are bad, when someone else sends NMT, and when
the master is gone: as CiA 301 / 402 say, never an exception in the simulator.

All in lockstep on a simulated clock (:func:`tests.helpers.pair_cia402.multi_rig`): the
master's thread pumps the simulator; a third party (a python-can bus of its own on the same
``virtual`` channel) sends the rogue frames and listens to what the nodes answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can
import pytest

from hobsync.drivers.base import Actuals, EventKind, Mode, Setpoint
from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402.sm import State
from hobsync.simulators.cia402_eds import RPDO_MAPS
from hobsync.simulators.drive_model import DriveModelParams
from hobsync.simulators.drive_params import decel_counts_per_s2
from tests.helpers.pair_cia402 import CYCLE_S, MultiRig, multi_rig

CPR = 1 << 20  #: counts per revolution of both presets
HOB_COUNTS_PER_S = 15 * CPR  #: 900 rpm = 5400 deg/s
RATIO = 1 / 30  #: table : hob
PITCH_RADIUS_UM = 32_000.0
STOP_TIME_S = 0.1  #: the common stop time T of the drive-side stop ramps
B, C = 1, 2


def um(counts: float) -> float:
    """Table counts as arc length at the pitch radius, µm."""
    return counts / CPR * 2 * math.pi * PITCH_RADIUS_UM


class Listener:
    """A third party on the rig's channel: sends frames, and reads what crossed the bus."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="virtual", channel=channel)

    def send(self, cob_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def frames(self) -> list[tuple[int, bytes]]:
        out = []
        while (msg := self.bus.recv(0.0)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out


@contextmanager
def coupled(tag: str, table: DriveModelParams | None = None) -> Iterator[tuple[MultiRig, Listener]]:
    """Hob B and table C (presets hob_spindle, table) enabled in CSP, with a third party."""
    nodes = {"B": (B, DriveModelParams.hob_spindle()), "C": (C, table or DriveModelParams.table())}
    with multi_rig(tag, nodes) as r:
        r.enable(Mode.CSP)
        tp = Listener(r.simulator.channel)
        try:
            yield r, tp
        finally:
            tp.bus.shutdown()


class Coupled:
    """CSP setpoints of B and C = RATIO x B, ramping B to ``speed`` counts/s; every cycle the
    stop decelerations are speed / STOP_TIME_S (what the controller sends)."""

    def __init__(self, r: MultiRig, speed: float = HOB_COUNTS_PER_S, accel_s: float = 0.3):
        a = r.step()
        self.b0, self.c0 = a["B"].position_counts, a["C"].position_counts
        self.speed, self.accel = speed, speed / accel_s
        self.v = self.p = 0.0

    def advance(self) -> None:
        self.v = min(self.speed, self.v + self.accel * CYCLE_S)
        self.p += self.v * CYCLE_S

    def setpoints(self) -> dict[str, Callable[[Actuals], Setpoint]]:
        def axis(k: float, zero: int) -> Callable[[Actuals], Setpoint]:
            return lambda _a: Setpoint(
                position_counts=zero + round(self.p * k),
                velocity_counts_per_s=round(self.v * k),
                stop_decel_counts_per_s2=round(self.v * k / STOP_TIME_S),
            )

        return {"B": axis(1.0, self.b0), "C": axis(RATIO, self.c0)}

    def run(self, r: MultiRig, cycles: int) -> dict[str, Actuals]:
        a: dict[str, Actuals] = {}
        for _ in range(cycles):
            self.advance()
            a = r.step(self.setpoints())
        return a

    def sync_error(self, a: dict[str, Actuals]) -> float:
        """Table minus ratio x hob, counts of the table."""
        return (a["C"].position_counts - self.c0) - RATIO * (a["B"].position_counts - self.b0)


# -- malformed frames -------------------------------------------------------------------------------


def test_a_short_rpdo_is_ignored_with_emcy_8210_a_long_one_used_with_8220() -> None:
    with coupled("short-rpdo") as (r, tp):
        node = r.node("B")
        r.step()
        tp.frames()
        tp.send(o.rpdo_cob_id(1, B), bytes(4))  # RPDO1 maps 8 bytes (target position, offset)
        r.step()
        assert o.EMCY_PDO_LENGTH in node.emcy_sent
        assert (o.COB_EMCY + B, o.EMCY_PDO_LENGTH.to_bytes(2, "little")) in [
            (c, d[:2]) for c, d in tp.frames()
        ]
        assert node.state is State.OPERATION_ENABLED  # the frame was discarded, the drive goes on
        tp.send(o.rpdo_cob_id(2, B), bytes([0x0F, 0, 8, 0, 0, 0, 0, 0, 0][:8]))  # 8 bytes, 7 mapped
        r.step()
        assert o.EMCY_PDO_LENGTH_EXCEEDED in node.emcy_sent
        assert r.simulator.errors == []
        assert any("of 4 bytes, mapping 8" in why for why in node.frames_ignored)


def test_malformed_sdo_nmt_sync_and_heartbeat_frames_are_ignored() -> None:
    with coupled("malformed") as (r, tp):
        node = r.node("B")
        r.step()
        tp.frames()
        tp.send(o.COB_SDO_RX + B, bytes([0x40, 0x41]))  # an SDO upload request cut to 2 bytes
        tp.send(o.COB_NMT, bytes([o.NMT_CMD_STOP]))  # 1 byte: not an NMT command
        tp.send(o.COB_HEARTBEAT + r.bus.master_node_id, b"")  # not a sign of life
        tp.send(o.COB_SYNC, bytes(2))  # CiA 301: unexpected SYNC data length
        r.step()
        seen = tp.frames()
        assert not any(c == o.COB_SDO_TX + B for c, _ in seen)  # no answer to garbage
        assert node.local.nmt.state == "OPERATIONAL"
        assert o.EMCY_SYNC_LENGTH in node.emcy_sent
        assert r.simulator.errors == []


# -- NMT commands from someone else -------------------------------------------------------------------


def heartbeats(frames: list[tuple[int, bytes]], node: int) -> list[int]:
    return [d[0] & o.NMT_STATE_MASK for c, d in frames if c == o.COB_HEARTBEAT + node and len(d) == 1]


def run_to_standstill(r: MultiRig, tp: Listener, cycles: int) -> list[tuple[int, bytes]]:
    """Cycles of the master (it still sends SYNC and RPDOs; a drive not OPERATIONAL ignores
    them); returns what crossed the bus."""
    frames: list[tuple[int, bytes]] = []
    for _ in range(cycles):
        r.step()
        frames += tp.frames()
    return frames


def test_nmt_stop_no_pdo_no_sdo_heartbeat_stopped_and_the_motor_ramps_down() -> None:
    with coupled("nmt-stop") as (r, tp):
        cp = Coupled(r)
        cp.run(r, 200)
        node = r.node("B")
        tp.frames()
        tp.send(o.COB_NMT, bytes([o.NMT_CMD_STOP, B]))
        frames = run_to_standstill(r, tp, 150)
        assert node.local.nmt.state == "STOPPED"
        assert o.NMT_STOPPED in heartbeats(frames, B)
        assert not any(c in (o.tpdo_cob_id(1, B), o.tpdo_cob_id(2, B)) for c, _ in frames[2:])
        tp.send(o.COB_SDO_RX + B, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]))  # upload 0x6041
        r.step()
        assert not any(c == o.COB_SDO_TX + B for c, _ in tp.frames())
        assert not any(c == o.COB_EMCY + B for c, _ in frames)  # no EMCY in STOPPED
        assert node.model.at_standstill and node.state is State.FAULT  # 0x6007 = 1: fault reaction
        assert node.own_steps > 0
        assert r.node("C").state is State.OPERATION_ENABLED  # C was not addressed


def test_nmt_preop_to_all_stops_both_motors_on_their_quick_stop_ramps() -> None:
    """The issue's hob kept 5400 deg/s for 15 s after pre-operational-to-all: now each drive
    applies 0x6007 (fault, then the 0x605E ramp at its latched 0x6085)."""
    with coupled("nmt-preop") as (r, tp):
        cp = Coupled(r)
        cp.run(r, 200)
        nb = r.node("B")
        v0 = nb.model.velocity_counts_per_s
        assert v0 > 0.99 * HOB_COUNTS_PER_S
        decel = nb._stop_decel
        assert decel == round(HOB_COUNTS_PER_S / STOP_TIME_S)
        tp.send(o.COB_NMT, bytes([o.NMT_CMD_ENTER_PRE_OPERATIONAL, o.NMT_ALL_NODES]))
        speeds = []
        for _ in range(150):
            r.step()
            speeds.append(nb.model.velocity_counts_per_s)
        stop_s = v0 / decel
        zero = next(i for i, v in enumerate(speeds) if v <= nb.model.params.standstill_counts_per_s)
        assert zero * CYCLE_S <= stop_s + 3 * CYCLE_S  # down the ramp in T (+ the loop's lag)
        assert nb.model.at_standstill
        half = round(stop_s / 2 / CYCLE_S)
        assert speeds[half] == pytest.approx(v0 / 2, rel=0.1)  # a ramp, not a coast or a crash
        for n in (B, C):
            node = r.simulator.nodes[n]
            assert node.local.nmt.state == "PRE-OPERATIONAL" and node.model.at_standstill
            assert o.EMCY_COMMUNICATION in node.emcy_sent
        assert heartbeats(tp.frames(), B)[-1] == o.NMT_PRE_OPERATIONAL


@pytest.mark.parametrize(
    "cmd", [o.NMT_CMD_RESET_COMMUNICATION, o.NMT_CMD_RESET_NODE], ids=["reset-comm", "reset"]
)
def test_nmt_reset_boots_again_with_the_communication_objects_reset(cmd: int) -> None:
    with coupled("nmt-reset") as (r, tp):
        cp = Coupled(r)
        cp.run(r, 200)
        node = r.node("B")
        tp.frames()
        tp.send(o.COB_NMT, bytes([cmd, B]))
        frames = run_to_standstill(r, tp, 150)
        assert (o.COB_HEARTBEAT + B, bytes([o.NMT_BOOT_UP])) in frames
        assert node.local.nmt.state == "PRE-OPERATIONAL"
        assert heartbeats(frames, B) == [o.NMT_BOOT_UP]  # 0x1017 back to 0: no heartbeat after boot-up
        sdo = node.local.sdo
        assert sdo[o.PRODUCER_HEARTBEAT].raw == 0 and sdo[o.CONSUMER_HEARTBEAT][1].raw == 0
        assert sdo[o.COMM_CYCLE_PERIOD].raw == 0
        default_rpdo2 = [entry >> 16 for entry in RPDO_MAPS[1]]
        assert [v.index for v in node.local.rpdo.map[2].map] == default_rpdo2  # the EDS mapping again
        assert node.model.at_standstill and not node.model.power_stage_on
        if cmd == o.NMT_CMD_RESET_NODE:  # the application too, once at rest: as after power-on
            assert node.state is State.SWITCH_ON_DISABLED and node.model.fault_code == 0
            assert node._stop_decel == decel_counts_per_s2(DriveModelParams.hob_spindle())
        else:  # the application keeps its state: the 0x6007 fault
            assert node.state is State.FAULT
            assert node._stop_decel == round(HOB_COUNTS_PER_S / STOP_TIME_S)


# -- quick stop and fault reaction ramp at the latched 0x6085 -------------------------------------------


@pytest.mark.parametrize("how", ["quick-stop", "fault"])
def test_quick_stop_and_fault_reaction_ramp_at_the_0x6085_of_the_rpdo(how: str) -> None:
    with coupled(f"ramp-{how}") as (r, _tp):
        cp = Coupled(r)
        cp.run(r, 200)
        nb = r.node("B")
        v0 = nb.model.velocity_counts_per_s
        want = round(HOB_COUNTS_PER_S / STOP_TIME_S)
        assert nb._stop_decel == want  # latched from RPDO2 ...
        assert nb.model.params.quick_stop_decel_rad_s2 == pytest.approx(
            want * 2 * math.pi / CPR
        )  # ... in rad/s^2
        if how == "fault":
            nb.inject("fault")
        cycles = 0
        ramp_end: int | None = None
        drops: list[float] = []
        v_prev = v0
        while not nb.model.at_standstill:
            cycles += 1
            assert cycles < 200
            cp.advance()
            sp = cp.setpoints()
            if how == "quick-stop":  # the controller asks B for its own quick stop (0x605A = 6)
                sp["B"] = lambda _a: Setpoint(quick_stop=True)
            r.step(sp)
            v = nb.model.velocity_counts_per_s
            drops.append(v_prev - v)
            v_prev = v
            if ramp_end is None and v <= 0.01 * v0:
                ramp_end = cycles
        # the ramp down takes v0 / 0x6085 (the settling after it is the drive's own loop)
        assert ramp_end is not None
        assert ramp_end * CYCLE_S == pytest.approx(v0 / want, abs=3 * CYCLE_S)
        if how == "quick-stop":
            # and nothing brakes the drive harder before its ramp: the quick stop goes out in
            # the RPDO of the cycle it is asked in, with a target where the drive goes anyway
            # (a stale target braked 19 % of the speed away in the first cycle)
            assert max(drops[:5]) <= want * CYCLE_S * 1.5
        assert nb.state is (State.QUICK_STOP_ACTIVE if how == "quick-stop" else State.FAULT)


# -- a drive keeps its own time ---------------------------------------------------------------------


def test_master_death_in_lockstep_heartbeat_timeout_then_ramp_to_standstill_without_sync() -> None:
    """No SYNC, no master heartbeat: only the simulator is pumped as the clock moves.  The
    node goes on at its last velocity, its consumer (0x1016, 300 ms) times out -> EMCY
    0x8130 -> fault reaction on the 0x6085 ramp -> standstill, all on its own clock."""
    with coupled("death") as (r, tp):
        cp = Coupled(r)
        cp.run(r, 200)
        node = r.node("B")
        v0 = node.model.velocity_counts_per_s
        t0 = r.clock.now_s()
        consumer_s = node._consumer_ms / 1000.0
        t_emcy = t_stop = None
        for _ in range(1000):
            r.clock.advance(CYCLE_S)
            r.simulator.pump()
            t = r.clock.now_s() - t0
            if t_emcy is None and o.EMCY_HEARTBEAT in node.emcy_sent:
                t_emcy = t
                assert node.model.velocity_counts_per_s == pytest.approx(v0, rel=0.01)  # went on at speed
            if node.model.at_standstill:
                t_stop = t
                break
        bound = v0 / node._stop_decel + consumer_s + 2 * CYCLE_S
        assert t_emcy is not None and t_emcy <= consumer_s + CYCLE_S
        assert t_stop is not None and t_stop <= bound, (t_stop, bound)
        assert node.state is State.FAULT and node.own_steps > 0
        assert (o.COB_EMCY + B, o.EMCY_HEARTBEAT.to_bytes(2, "little")) in [
            (c, d[:2]) for c, d in tp.frames()
        ]
        print(f"master death: EMCY 0x8130 after {t_emcy:.3f} s, standstill after {t_stop:.3f} s")
        print(f"  bound {bound:.3f} s = speed / decel + consumer timeout + 2 periods")


# -- drive-side stop ramps keep the ratio -------------------------------------------------------------


@pytest.mark.parametrize(("skew_cycles", "which"), [(0, ""), (1, "C"), (1, "B")])
def test_both_axes_faulting_stop_on_their_own_ramps_and_keep_the_ratio(skew_cycles: int, which: str) -> None:
    """Hob B at 900 rpm and table C at 30 rpm (ratio 1/30), both with stop decelerations
    proportional to their speeds (common stop time T).  Both fault: neither can be
    commanded, each stops on its own 0x6085 ramp.  The sync error over the ramp-down is
    the reaction skew times the table speed, plus what the two drives' different velocity
    loops add (hob 200 Hz, table 100 Hz): measured 104 counts = 20 µm at skew 0."""
    with coupled(f"double-{skew_cycles}{which}") as (r, _tp):
        cp = Coupled(r)
        a = cp.run(r, 300)
        e0 = cp.sync_error(a)
        first, late = ("B", "C") if which != "B" else ("C", "B")
        r.node(first).inject("fault")
        if not skew_cycles:
            r.node(late).inject("fault")
        worst = 0.0
        for k in range(200):
            a = cp.run(r, 1)  # the setpoints no longer reach a faulted drive
            if skew_cycles and k == skew_cycles - 1:
                r.node(late).inject("fault")
            worst = max(worst, abs(cp.sync_error(a) - e0))
        assert all(r.node(x).model.at_standstill and r.node(x).state is State.FAULT for x in "BC")
        assert {axis for _c, axis, _e in r.errors} == {"B", "C"}
        skew_counts = skew_cycles * HOB_COUNTS_PER_S * RATIO * CYCLE_S
        late_one = which or "both"
        print(f"drive-side stop, skew {skew_cycles} ({late_one}): {worst:.0f} counts = {um(worst):.1f} µm")
        if skew_cycles == 0:
            assert um(worst) < 30.0  # measured 20.0 µm
        else:
            assert worst == pytest.approx(skew_counts, rel=0.2)


def test_with_equal_drives_the_drive_side_stop_error_is_a_few_counts() -> None:
    """The same ramp-down with two drives of the same dynamics (both hob presets): what is
    left is the encoder quantization and the friction, a few counts."""
    with coupled("double-equal", table=DriveModelParams.hob_spindle()) as (r, _tp):
        cp = Coupled(r)
        a = cp.run(r, 300)
        e0 = cp.sync_error(a)
        with r.simulator.lock:
            r.node("B").inject("fault")
            r.node("C").inject("fault")
        worst = max(abs(cp.sync_error(cp.run(r, 1)) - e0) for _ in range(200))
        print(f"drive-side stop, equal drives: {worst:.0f} counts = {um(worst):.1f} µm")
        assert um(worst) < 6.0  # measured 4.5 µm
        assert not r.kinds(EventKind.PROTOCOL)
