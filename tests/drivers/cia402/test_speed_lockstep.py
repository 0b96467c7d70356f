"""Lockstep: the master's thread pumps an in-process CiA 402 simulator on a simulated clock.

The frames still cross python-can's ``virtual`` bus and canopen's PDO/SDO/NMT/EMCY code;
only the thread that reads them changes.  Everything here is asserted per SYNC on the
simulated clock: no receive thread runs, nothing is waited for.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from hobsync.controller.errors import DriveError, DriveFault, DriveTimeout
from hobsync.controller.runtime.engine import CyclicEngine, SimClock, WallClock
from hobsync.drivers.base import DriveSpec, EventKind, Lifecycle, Mode, Setpoint
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.cia402.bus import Cia402Bus
from tests.helpers.pair_cia402 import CYCLE_S, LEAN_PROFILE, Rig, rig

NODE = 5
HB_COB = 0x700 + NODE


@contextmanager
def lockstep_rig(tag: str, options: dict[str, object] | None = None) -> Iterator[tuple[Rig, SimClock]]:
    """A configured rig (threaded, blocking SDO), then switched into lockstep on a SimClock."""
    opts = {} if options is None else options
    with rig(tag, profile=LEAN_PROFILE, options=opts) as r:
        clock = SimClock()
        assert r.bus.offer_lockstep(r.simulator)
        assert r.bus.enter_lockstep(clock.now_s)
        try:
            yield r, clock
        finally:
            r.bus.leave_lockstep()


def step(r: Rig, clock: SimClock, setpoint=None) -> object:  # type: ignore[no-untyped-def]
    """One cycle at the next period of the simulated clock; never waits (timeout 0)."""
    clock.advance(CYCLE_S)
    return r.step(setpoint, timeout_s=0.0)


def hold(a):  # type: ignore[no-untyped-def]
    return Setpoint(position_counts=a.position_counts)


def ramp(a):  # type: ignore[no-untyped-def]
    return Setpoint(position_counts=a.position_counts + 2000, velocity_counts_per_s=1_000_000)


def enable(r: Rig, clock: SimClock) -> int:
    r.drive.claim(r.owner)
    r.drive.activate(Mode.CSP)
    for i in range(50):
        if r.drive.is_enabled:
            return i
        step(r, clock, hold)
    raise AssertionError("not enabled within 50 cycles")


def sim_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("cia402-sim")]


def test_lockstep_runs_without_threads_and_every_tpdo_answers_its_sync() -> None:
    with lockstep_rig("ls-basic") as (r, clock):
        assert r.bus.network.notifier is None and r.simulator.network.notifier is None
        assert r.simulator._watchdog is None and not any("ls-basic" in t.name for t in sim_threads())
        enable(r, clock)
        sent0, sync0 = r.sim.tpdos_sent, r.sim.sync_count
        ages = []
        for _ in range(100):
            ages.append(step(r, clock, ramp).age_cycles)  # type: ignore[attr-defined]
        assert set(ages) == {0}  # every SYNC answered within the cycle, without waiting
        assert r.sim.sync_count - sync0 == 100
        # TPDO1 every SYNC + TPDO2 every 10th: the frames really crossed the bus
        assert r.sim.tpdos_sent - sent0 == 100 + 10
        assert r.drive.state is Lifecycle.ACTIVE
        assert r.sim.model.velocity_counts_per_s > 0


def test_leave_lockstep_restores_the_receive_threads() -> None:
    with rig("ls-leave", profile=LEAN_PROFILE, options={}) as r:
        clock = SimClock()
        assert r.bus.offer_lockstep(r.simulator)
        assert r.bus.enter_lockstep(clock.now_s)
        enable(r, clock)
        r.bus.leave_lockstep()
        assert not r.bus.lockstep and not r.simulator.lockstep
        assert r.bus.network.notifier is not None and r.simulator.network.notifier is not None
        assert r.simulator._watchdog is not None and r.simulator._watchdog.is_alive()
        for _ in range(20):
            assert r.step(hold).age_cycles == 0  # threaded: waits (bounded) for the TPDOs
        assert r.drive.state is Lifecycle.ACTIVE


def test_two_lockstep_runs_are_identical() -> None:
    def run(tag: str) -> list[tuple[int, int, int]]:
        with lockstep_rig(tag) as (r, clock):
            enable(r, clock)
            out = []
            for _ in range(60):
                a = step(r, clock, ramp)
                out.append((a.position_counts, a.velocity_counts_per_s, a.status_bits))  # type: ignore[attr-defined]
            return out

    first, second = run("ls-det-a"), run("ls-det-b")
    assert first == second
    assert len({p for p, _, _ in first}) > 50  # it moved


def test_drive_heartbeat_runs_on_the_simulated_clock() -> None:
    """The drive's 100 ms heartbeat: one frame every 50 cycles of 2 ms (the producer moves
    onto the simulated clock at the switch and announces itself at once)."""
    with lockstep_rig("ls-hb") as (r, clock):
        seen: list[int] = []
        r.bus.network.subscribe(HB_COB, lambda cob, data, ts: seen.append(r.cycle_no))
        for _ in range(301):
            step(r, clock)
        steady = [c for c in seen if c > 1]
        assert len(steady) == 6
        assert {b - a for a, b in itertools.pairwise(steady)} == {50}


def test_lost_drive_heartbeat_is_detected_after_the_profile_timeout_in_simulated_time() -> None:
    """Profile: master_consumer_ms = 300.  Silence is measured on the simulated clock."""
    with lockstep_rig("ls-hblost") as (r, clock):
        enable(r, clock)
        last: list[float] = []
        r.bus.network.subscribe(HB_COB, lambda cob, data, ts: last.append(clock.now_s()))
        for _ in range(60):
            step(r, clock, hold)
        r.sim.inject("stop_heartbeat")
        t_last = last[-1]
        with pytest.raises(DriveTimeout, match="heartbeat of node 5 lost"):
            for _ in range(400):
                step(r, clock, hold)
        t_lost = clock.now_s()
        # fires in the first cycle with more than 300 ms of silence
        assert 0.300 < t_lost - t_last <= 0.300 + CYCLE_S + 1e-9
        assert any(e.kind is EventKind.HEARTBEAT_LOST for e in r.events)


def test_master_stall_on_the_simulated_clock_trips_the_drive_consumer() -> None:
    """A 400 ms stall of the master (simulated): the drive's consumer (0x1016, 300 ms)
    applies 0x6007 = 1 (fault, EMCY 0x8130) at the first pump after it."""
    with lockstep_rig("ls-stall") as (r, clock):
        enable(r, clock)
        for _ in range(20):
            step(r, clock, hold)
        assert not r.sim.master_lost
        clock.advance(0.150)  # with <= 100 ms since the last master heartbeat: under 300 ms
        step(r, clock, hold)
        assert not r.sim.master_lost
        for _ in range(60):
            step(r, clock, hold)
        clock.advance(0.400)
        with pytest.raises(DriveFault, match="0x8130"):
            for _ in range(5):
                step(r, clock, hold)
        assert r.sim.master_lost and 0x8130 in r.sim.emcy_sent


def test_delayed_tpdo_is_late_by_simulated_time() -> None:
    """delay_tpdo(10 ms) in lockstep: a TPDO arrives 10 ms of simulated time (5 cycles)
    after its SYNC instead of within the next cycle."""
    with lockstep_rig("ls-delay", options={"tpdo_stale_cycles": 20}) as (r, clock):
        enable(r, clock)
        model_pos: list[int] = []
        read_pos: list[int] = []
        for _ in range(20):
            read_pos.append(step(r, clock, ramp).position_counts)  # type: ignore[attr-defined]
            model_pos.append(r.sim.model.position_counts)  # what the TPDO of this SYNC carries
        assert read_pos[1:] == model_pos[:-1]  # no delay: the answer to the last SYNC
        r.sim.inject("delay_tpdo", delay_s=0.010)
        model_pos, read_pos = [], []
        for _ in range(30):
            read_pos.append(step(r, clock, ramp).position_counts)  # type: ignore[attr-defined]
            model_pos.append(r.sim.model.position_counts)
        assert read_pos[10:] == model_pos[5:-5]  # read 5 cycles after its SYNC
        assert len(set(read_pos[10:])) == 20
        assert r.drive.state is Lifecycle.ACTIVE  # 5 cycles old is within tpdo_stale_cycles = 20


def test_delayed_tpdo_beyond_the_stale_limit_faults_after_exactly_the_limit() -> None:
    """The profile's tpdo_stale_cycles = 3: a 10 ms delay leaves 4 cycles without a TPDO."""
    with lockstep_rig("ls-stale") as (r, clock):
        enable(r, clock)
        r.sim.inject("delay_tpdo", delay_s=0.010)
        ages = []
        with pytest.raises(DriveTimeout, match="no TPDO from node 5 for 4 cycles"):
            for _ in range(10):
                ages.append(step(r, clock, hold).age_cycles)  # type: ignore[attr-defined]
        assert ages == [0, 1, 2, 3]


def test_configure_in_lockstep_is_refused() -> None:
    with lockstep_rig("ls-cfg") as (r, _clock):
        r.drive.shutdown()
        d2 = Cia402Plugin.create_drive(DriveSpec("X", 6, LEAN_PROFILE, CYCLE_S, {}), r.bus)
        with pytest.raises(DriveError, match="lockstep"):
            d2.configure()


def test_lockstep_needs_a_peer_and_the_virtual_interface() -> None:
    bus = Cia402Plugin.create_bus("udp_multicast:239.74.163.9", {})
    assert isinstance(bus, Cia402Bus)
    # only the in-process python-can ``virtual`` interface can run in lockstep
    assert bus.offer_lockstep(object()) is False  # type: ignore[arg-type]
    assert not bus.lockstep_capable
    lone = Cia402Bus("virtual:hobsync-ls-lone", {})
    lone.open()
    try:
        assert not lone.lockstep_capable
        assert lone.enter_lockstep(SimClock().now_s) is False and not lone.lockstep
    finally:
        lone.close()


def test_engine_switches_lockstep_only_on_a_simulated_clock() -> None:
    with rig("ls-engine", profile=LEAN_PROFILE, options={}) as r:
        assert r.bus.offer_lockstep(r.simulator)
        eng = CyclicEngine([r.bus], CYCLE_S, SimClock())
        seen = []

        def step_fn(c) -> bool:  # type: ignore[no-untyped-def]
            seen.append((r.bus.lockstep, r.bus.network.notifier is None, r.drive.read().age_cycles))
            return c.n < 30

        eng.run(step_fn)
        assert eng.lockstep_buses == 1
        assert all(ls and no_thread for ls, no_thread, _ in seen)
        assert [age for _, _, age in seen[1:]] == [0] * 29
        assert not r.bus.lockstep and r.bus.network.notifier is not None  # left after the run
        wall = CyclicEngine([r.bus], CYCLE_S, WallClock())
        wall.run(lambda c: (seen.append((r.bus.lockstep, False, 0)) and False) or c.n < 3)
        assert wall.lockstep_buses == 0 and seen[-1][0] is False
