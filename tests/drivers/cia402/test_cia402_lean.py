"""The lean CSP mapping (profiles/drives/hobsync-cia402-csp.toml) of the built-in 5-axis
machine, driver against simulator on python-can ``virtual``.

RPDO1 target position + velocity offset every cycle; RPDO2 controlword + mode only when it
changes (and every ``refresh_cycles`` = 50 cycles); TPDO1 statusword + position every SYNC;
TPDO2 velocity + error code + mode display every 10th SYNC.  Frames are counted on the bus
itself with a python-can listener on the same virtual channel, and attributed to cycles by
the SYNCs between them (the master sends a cycle's RPDOs, then its SYNC; the drive answers
a SYNC before the master sends the next one).
"""

from __future__ import annotations

import itertools
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import pytest

from hobsync.controller.errors import DriveError, DriveFault, DriveTimeout, ProfileError
from hobsync.drivers.base import EventKind, Lifecycle, Mode, Setpoint
from hobsync.drivers.cia402.objects import CW_ENABLE_OPERATION, CW_SHUTDOWN, CW_SWITCH_ON
from hobsync.drivers.cia402.profile import load_drive_profile
from hobsync.drivers.cia402.sm import State
from tests.helpers.pair_cia402 import CYCLE_S, LEAN_PROFILE, NODE_ID, Rig, rig

SYNC = 0x080
RPDO1, RPDO2 = 0x200 + NODE_ID, 0x300 + NODE_ID
TPDO1, TPDO2 = 0x180 + NODE_ID, 0x280 + NODE_ID
REFRESH = 50  #: refresh_cycles of RPDO2 in the lean profile
SLOW = 10  #: transmission type of TPDO2 in the lean profile
TIMEOUT_LOG_S = 2.0  #: bounded wait for the listener to see frames already sent


class FrameLog(can.Listener):
    """Every frame on the channel, in bus order (python-can ``virtual`` keeps send order)."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self.lock:
            self.frames.append((msg.arbitration_id, bytes(msg.data)))

    def syncs(self) -> int:
        with self.lock:
            return sum(1 for cob, _ in self.frames if cob == SYNC)

    def wait_syncs(self, n: int) -> None:
        deadline = time.monotonic() + TIMEOUT_LOG_S
        while self.syncs() < n:
            assert time.monotonic() < deadline, f"listener saw {self.syncs()} SYNCs, expected {n}"
            time.sleep(0.001)

    def segments(self) -> list[list[tuple[int, bytes]]]:
        """Frames between SYNCs: segment j follows the j-th SYNC (segment 0 precedes the first).
        The RPDOs sent with SYNC j are in segment j - 1; the TPDOs answering it in segment j."""
        out: list[list[tuple[int, bytes]]] = [[]]
        with self.lock:
            for cob, data in self.frames:
                if cob == SYNC:
                    out.append([])
                else:
                    out[-1].append((cob, data))
        return out


@contextmanager
def frame_log(r: Rig) -> Iterator[FrameLog]:
    """A listener on the rig's channel from now on; the first SYNC it sees is r.bus.sync_seq + 1."""
    log = FrameLog()
    bus = can.Bus(interface="virtual", channel=r.simulator.channel)
    notifier = can.Notifier(bus, [log], timeout=0.05)
    try:
        yield log
    finally:
        notifier.stop()
        bus.shutdown()


def rpdo2(data: bytes) -> tuple[int, int]:
    """(controlword, mode) of an RPDO2 payload (its third object is 0x6085)."""
    cw, mode, _decel = struct.unpack("<HbI", data)
    return cw, mode


def tpdo2_velocity(data: bytes) -> int:
    velocity, _error, _mode = struct.unpack("<iHb", data)
    return velocity


def hold(a: object) -> Setpoint:
    return Setpoint(position_counts=a.position_counts)  # type: ignore[attr-defined]


@pytest.fixture
def lean() -> Iterator[Rig]:
    with rig("lean", profile=LEAN_PROFILE) as r:
        yield r


# -- profile, capabilities ------------------------------------------------------------------


def test_lean_profile_offers_csp_and_homing_and_refuses_csv_naming_the_object() -> None:
    with rig("leancaps", profile=LEAN_PROFILE, options={}) as r:
        caps = r.drive.capabilities
        assert caps.modes == {Mode.CSP, Mode.HOMING}
        assert caps.velocity_feedforward  # 0x60B1 is mapped
        assert caps.stop_ramp  # 0x6085 is mapped (RPDO2)
        for mode in (Mode.CSV, Mode.PROFILE_VELOCITY):
            with pytest.raises(DriveError, match=r"not supported.*target_velocity \(0x60FF\)") as info:
                r.drive.activate(mode)
            assert "offered: CSP, HOMING" in str(info.value)
            assert r.drive.state is Lifecycle.INACTIVE
        # the heartbeat and the mapping of the profile reached the drive
        od = r.sim.local
        assert od.sdo[0x1017].raw == 100
        assert od.sdo[0x1016][1].raw == (127 << 16) | 300
        assert [m.trans_type for m in (od.tpdo.map[1], od.tpdo.map[2])] == [1, SLOW]
        assert [v.index for v in od.rpdo.map[2].map] == [0x6040, 0x6060, 0x6085]


HEAD = f"""protocol = "cia402"
eds = "{Path(LEAN_PROFILE).with_name("hobsync-cia402.eds")}"
[drive]
modes = ["csp"]
"""


def problems(tmp_path: Path, text: str) -> dict[str, list[str]]:
    """key -> rules of the ProfileError the profile ``HEAD + text`` raises."""
    path = tmp_path / "p.toml"
    path.write_text(HEAD + text)
    with pytest.raises(ProfileError) as info:
        load_drive_profile(path)
    out: dict[str, list[str]] = {}
    for p in info.value.problems:
        assert p.file == str(path)
        out.setdefault(p.key, []).append(p.rule)
    return out


def test_send_and_refresh_keys_are_validated_together(tmp_path: Path) -> None:
    got = problems(
        tmp_path,
        """
[[rpdo]]
number = 1
refresh_cycles = 20
objects = ["target_position"]
[[rpdo]]
number = 2
send = "sometimes"
objects = ["controlword"]
[[tpdo]]
number = 1
send = "on_change"
objects = ["error_code"]
[[tpdo]]
number = 2
transmission = 10
objects = ["statusword", "position_actual"]
""",
    )
    assert got["rpdo[0].refresh_cycles"][0].startswith('only with send = "on_change"')
    assert "'sometimes'" in got["rpdo[1].send"][0]
    assert "only for [[rpdo]]" in got["tpdo[0].send"][0]
    assert any("statusword is mapped in TPDO2" in rule for rule in got["tpdo"])
    assert any("position_actual is mapped in TPDO2" in rule for rule in got["tpdo"])


def test_cyclic_setpoints_need_a_cycle_rpdo(tmp_path: Path) -> None:
    got = problems(
        tmp_path,
        """
[[rpdo]]
number = 1
send = "on_change"
refresh_cycles = 1
objects = ["controlword", "target_position"]
[[tpdo]]
number = 1
objects = ["statusword", "position_actual"]
""",
    )
    assert "target_position: a cyclic setpoint must be sent every cycle" in got["rpdo[0].send"][0]
    assert got["rpdo[0].refresh_cycles"] == ["must be in [2, 10000], got 1"]
    assert got["rpdo"] == ['at least one RPDO must be send = "cycle": the drive expects a frame every SYNC']


# -- on_change RPDO ---------------------------------------------------------------------------


def test_on_change_rpdo_goes_out_when_it_changes_and_on_refresh_only(lean: Rig) -> None:
    r = lean
    with frame_log(r) as log:
        s0 = r.bus.sync_seq
        r.enable(Mode.CSP)
        enabled_in = r.bus.sync_seq - s0
        r.run(4 * REFRESH, hold)  # steady: nothing changes
        r.drive.deactivate()
        r.run(5)
        total = r.bus.sync_seq - s0
        log.wait_syncs(total)
        seg = log.segments()
    # segment j holds the RPDOs sent with the (j + 1)-th SYNC the listener saw
    assert [sum(1 for cob, _ in seg[j] if cob == RPDO1) for j in range(total)] == [1] * total
    sent = [(j, *rpdo2(d)) for j in range(total) for cob, d in seg[j] if cob == RPDO2]
    assert {mode for _j, _cw, mode in sent} == {Mode.CSP.value}
    # enabling: each new controlword in the cycle it is chosen, one step per SYNC
    j0 = sent[0][0]
    assert sent[:3] == [(j0, CW_SHUTDOWN, 8), (j0 + 1, CW_SWITCH_ON, 8), (j0 + 2, CW_ENABLE_OPERATION, 8)]
    assert j0 + 2 < enabled_in
    # steady: the unchanged content again every REFRESH cycles and never in between
    j_change = total - 5  # the cycle after deactivate()
    steady = [(j, cw) for j, cw, _m in sent[3:] if j < j_change]
    refreshes = (j_change - 1 - (j0 + 2)) // REFRESH
    assert refreshes >= 3
    assert steady == [(j0 + 2 + REFRESH * i, CW_ENABLE_OPERATION) for i in range(1, refreshes + 1)]
    # the change (shutdown) goes out at once, not at the next refresh; then nothing
    assert [(j, cw) for j, cw, _m in sent if j >= j_change] == [(j_change, CW_SHUTDOWN)]


def test_lost_on_change_frame_heals_at_the_refresh(lean: Rig) -> None:
    r = lean
    r.enable(Mode.CSP)
    r.run(10, hold)
    r.sim.inject("drop_rpdo", count=1, number=2)  # only RPDO2: RPDO1 still arrives every cycle
    r.drive.deactivate()
    r.run(REFRESH)  # the shutdown frame was lost; nothing is re-sent before the refresh
    assert r.sim.state is State.OPERATION_ENABLED
    assert r.sim.drop_rpdo_left == 0  # the one frame really was dropped
    r.run(2)  # the refresh goes out REFRESH cycles after the lost frame and is latched
    assert r.sim.state is State.READY_TO_SWITCH_ON
    r.until(lambda: r.drive.cia402_state is State.READY_TO_SWITCH_ON, 3)
    assert not any(e.kind is EventKind.FAULT for e in r.events)


# -- TPDO every 10th SYNC ----------------------------------------------------------------------


class Ramp:
    """CSP setpoints of an axis accelerating by ``accel`` counts/s per cycle, with feed-forward."""

    def __init__(self, start_counts: int, accel: int, max_counts_per_s: int):
        self.position = float(start_counts)
        self.velocity = 0
        self.accel = accel
        self.max = max_counts_per_s

    def __call__(self, a: object) -> Setpoint:
        self.velocity = min(self.max, self.velocity + self.accel)
        self.position += self.velocity * CYCLE_S
        return Setpoint(position_counts=round(self.position), velocity_counts_per_s=self.velocity)


def test_tpdo2_every_10th_sync_with_velocity_from_it_and_a_correct_age_monitor(lean: Rig) -> None:
    r = lean
    r.enable(Mode.CSP)
    r.run(2 * SLOW, hold)  # the driver has locked onto TPDO2's phase
    ramp = Ramp(r.drive.read().position_counts, 700, 150_000)
    reads = []
    with frame_log(r) as log:
        s0 = r.bus.sync_seq
        for _ in range(200):
            a = r.step(ramp)
            reads.append((r.bus.sync_seq - 1 - s0, a))  # a answers the SYNC before this cycle's
        n = r.bus.sync_seq - s0
        log.wait_syncs(n)
        seg = log.segments()
    # segment j (1..n-1): what answered the j-th SYNC the listener saw
    assert [j for j in range(1, n) for cob, _ in seg[j] if cob == TPDO1] == list(range(1, n))
    tpdo2 = {j: tpdo2_velocity(d) for j in range(1, n) for cob, d in seg[j] if cob == TPDO2}
    slots = sorted(tpdo2)
    assert len(slots) in (n // SLOW - 1, n // SLOW)
    assert [b - a for a, b in itertools.pairwise(slots)] == [SLOW] * (len(slots) - 1)
    assert len(set(tpdo2.values())) == len(slots)  # accelerating: every frame a new velocity
    # every read: fresh every-SYNC data and the velocity of the latest TPDO2
    checked = 0
    for j, a in reads:
        assert a.age_cycles == 0
        before = [s for s in slots if s <= j]
        if before:
            assert a.velocity_counts_per_s == tpdo2[before[-1]]
            checked += 1
    assert checked >= 200 - SLOW - 1
    assert not any(e.kind is EventKind.STALE_DATA for e in r.events)

    # one lost TPDO2: its age passes one period but stays under 3: no STALE_DATA
    r.sim.inject("drop_tpdo", count=1, number=2)
    for _ in range(4 * SLOW):
        assert r.step(ramp, timeout_s=0.02).age_cycles == 0
    assert r.sim.drop_tpdo_left == 0  # it really was dropped
    assert not any(e.kind is EventKind.STALE_DATA for e in r.events)
    assert r.drive.state is Lifecycle.ACTIVE

    # TPDO2 gone for good (TPDO1 still fine): stale once older than 3 periods of 10 cycles
    r.sim.inject("drop_tpdo", count=-1, number=2)
    ages = []
    with pytest.raises(DriveTimeout, match=r"no TPDO2 from node 5 for 31 cycles \(limit 30 = 3 periods"):
        for _ in range(5 * SLOW):
            ages.append(r.step(ramp, timeout_s=0.02).age_cycles)
    assert set(ages) == {0}  # the every-SYNC data stayed fresh throughout
    assert 2 * SLOW < len(ages) <= 3 * SLOW + 1
    stale = [e for e in r.events if e.kind is EventKind.STALE_DATA]
    assert len(stale) == 1 and "TPDO2" in stale[0].message
    assert r.drive.state is Lifecycle.FAULT


def test_lost_every_sync_tpdo_is_still_caught_after_3_cycles(lean: Rig) -> None:
    r = lean
    r.enable(Mode.CSP)
    r.run(2 * SLOW, hold)
    r.sim.inject("drop_tpdo", count=-1, number=1)
    ages = []
    with pytest.raises(DriveTimeout, match="no TPDO from node 5 for 4 cycles"):
        for _ in range(10):
            ages.append(r.step(timeout_s=0.01).age_cycles)
    assert ages == [1, 2, 3]


# -- modes through the lean mapping ----------------------------------------------------------


def test_csp_motion_with_velocity_feedforward_through_the_lean_mapping(lean: Rig) -> None:
    r = lean
    speed = 200_000  # counts/s
    per_cycle = round(speed * CYCLE_S)
    cycles = r.enable(Mode.CSP)
    # SOD -> RTSO -> SO -> OE one per SYNC, then (at most one period) the mode display in TPDO2
    assert cycles <= 3 + SLOW + 1 and r.sim.transitions[-3:] == [2, 3, 4]
    ramp = Ramp(r.drive.read().position_counts, speed, speed)  # constant speed from the first cycle
    r.run(300, ramp)
    a = r.drive.read()
    assert r.sim._targets[0x60B1] == speed  # the feed-forward reached the drive in RPDO1
    assert abs(round(ramp.position) - a.position_counts) < 4 * per_cycle
    assert abs(r.sim.model.following_error_counts) < 2 * per_cycle
    assert a.velocity_counts_per_s == pytest.approx(speed, rel=0.05)  # from TPDO2
    assert a.age_cycles == 0 and a.state == "OPERATION ENABLED"


def test_homing_then_csp_through_the_lean_mapping(lean: Rig) -> None:
    r = lean
    r.enable(Mode.HOMING, max_cycles=50)  # mode display comes in TPDO2: up to 10 cycles later
    r.until(lambda: r.drive.homing_attained, 3000)
    assert r.sim.model.homing_attained
    assert abs(r.drive.read().position_counts) < 1 << 16  # home switch at 2**18, offset 0
    r.drive.deactivate()
    r.until(lambda: r.drive.cia402_state is State.READY_TO_SWITCH_ON, 20)
    r.drive.activate(Mode.CSP)  # the mode goes out in the on_change RPDO2, no SDO
    r.until(lambda: r.drive.is_enabled, 50, setpoint=hold)
    assert r.sim.mode_code == Mode.CSP.value


def test_fault_reset_and_deactivate_through_the_lean_mapping(lean: Rig) -> None:
    r = lean
    r.enable(Mode.CSP)
    r.run(5, hold)
    r.sim.inject("drop_tpdo", count=-1, number=2)  # 0x603F cannot arrive in TPDO2 now
    r.sim.inject("fault", code=0x2310)
    with pytest.raises(DriveFault, match="0x2310 overcurrent"):
        r.run(10, hold)
    assert r.drive.state is Lifecycle.FAULT
    r.until(lambda: r.drive.cia402_state is State.FAULT, 2 * SLOW)
    assert r.drive.read().error_code == 0x2310  # from the EMCY, TPDO2 has not brought 0x603F
    r.sim.inject("clear")
    r.drive.reset_fault()
    r.until(lambda: r.drive.cia402_state is State.READY_TO_SWITCH_ON, 20)
    assert 15 in r.sim.transitions
    r.until(lambda: r.drive.read().error_code == 0, 2 * SLOW)
    r.enable(Mode.CSP)
    assert r.sim.model.power_stage_on
    r.drive.deactivate()
    r.until(lambda: not r.sim.model.power_stage_on, 10)
    assert not r.drive.is_enabled
