"""(driver, simulator) pairs for the CiA 402 driver, and a small test rig.

``make_pairs()`` is consumed by the shared contract tests (tests/drivers/test_contract.py):
each factory is a context manager yielding an object with ``bus`` (opened), ``drive``
(UNCONFIGURED), ``sim`` (the simulated node: ``.model`` is its DriveModel, ``.inject(name)``
supports at least ``"fault"``) and ``cycle_s``.

Every pair gets its own python-can ``virtual`` channel, so tests never share a bus.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hobsync.drivers.base import Actuals, DriveEvent, DriveSpec, Setpoint
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.cia402.bus import Cia402Bus
from hobsync.drivers.cia402.drive import Cia402Drive
from hobsync.simulators.cia402 import Cia402Simulator, SimNode
from hobsync.simulators.drive_model import DriveModelParams

REPO = Path(__file__).resolve().parents[2]
PROFILE = str(REPO / "profiles" / "drives" / "hobsync-cia402.toml")
#: the lean CSP mapping of the built-in 5-axis machine (CSP + homing only)
LEAN_PROFILE = str(REPO / "profiles" / "drives" / "hobsync-cia402-csp.toml")
#: a CiA 402 drive description hobsync did not write (ros2_canopen; tests/drivers/data/README.md)
ROS2_EDS = REPO / "tests" / "drivers" / "data" / "ros2_canopen-cia402_slave.eds"
CYCLE_S = 0.002
NODE_ID = 5
#: Heartbeat limits loose enough for a loaded 2-core CI machine (the profile's 150 ms are
#: exercised by the heartbeat tests themselves).
LOOSE = {"drive_consumer_ms": 3000, "master_consumer_ms": 3000}
BEGIN_TIMEOUT_S = 0.5  #: bounded wait for TPDOs per cycle; only reached when frames are missing

_counter = itertools.count()


def unique_channel(tag: str) -> str:
    return f"virtual:hobsync-{tag}-{os.getpid()}-{next(_counter)}"


@dataclass
class Rig:
    """One simulator process-in-process and one master bus on a fresh virtual channel."""

    bus: Cia402Bus
    drive: Cia402Drive
    sim: SimNode
    simulator: Cia402Simulator
    cycle_s: float = CYCLE_S
    cycle_no: int = 0
    events: list[DriveEvent] = field(default_factory=list)
    owner: object = field(default_factory=object)

    def step(
        self, setpoint: Callable[[Actuals], Setpoint | None] | None = None, timeout_s: float = BEGIN_TIMEOUT_S
    ) -> Actuals:
        """One engine cycle: begin, read, (write), end.  Returns the actuals read."""
        self.cycle_no += 1
        self.bus.begin_cycle(self.cycle_no, timeout_s)
        actuals = self.drive.read()
        if setpoint is not None and self.drive.is_enabled:
            sp = setpoint(actuals)
            if sp is not None:
                self.drive.write(sp, owner=self.owner)
        self.bus.end_cycle(self.cycle_no)
        return actuals

    def run(self, n: int, setpoint: Callable[[Actuals], Setpoint | None] | None = None) -> Actuals:
        a = None
        for _ in range(n):
            a = self.step(setpoint)
        assert a is not None
        return a

    def until(self, cond: Callable[[], bool], max_cycles: int, setpoint: Any = None) -> int:
        """Cycle until ``cond()``; returns the cycles used; fails after ``max_cycles``."""
        for i in range(max_cycles):
            if cond():
                return i
            self.step(setpoint)
        raise AssertionError(f"condition not met within {max_cycles} cycles")

    def enable(self, mode: Any, max_cycles: int = 50) -> int:
        self.drive.claim(self.owner)
        self.drive.activate(mode)
        return self.until(lambda: self.drive.is_enabled, max_cycles, setpoint=_hold)


def _hold(a: Actuals) -> Setpoint:
    return Setpoint(position_counts=a.position_counts)


@contextmanager
def rig(
    tag: str = "rig",
    *,
    profile: str = PROFILE,
    options: dict[str, object] | None = None,
    eds: str | None = None,
    params: DriveModelParams | None = None,
    node_id: int = NODE_ID,
    configure: bool = True,
) -> Iterator[Rig]:
    spec = unique_channel(tag)
    simulator = Cia402Simulator(spec, [node_id], eds, params or DriveModelParams.table())
    simulator.start()
    bus = Cia402Plugin.create_bus(spec, {})
    assert isinstance(bus, Cia402Bus)
    try:
        bus.open()
        opts = dict(LOOSE) if options is None else options
        drive = Cia402Plugin.create_drive(DriveSpec("C", node_id, profile, CYCLE_S, opts), bus)
        assert isinstance(drive, Cia402Drive)
        r = Rig(bus, drive, simulator.nodes[node_id], simulator)
        drive.add_listener(r.events.append)
        if configure:
            drive.configure()
        yield r
        drive.shutdown()
    finally:
        bus.close()
        simulator.stop()
    simulator.check()


@contextmanager
def _pair() -> Iterator[Any]:
    with rig("contract", configure=False) as r:
        yield _PairHandle(r.bus, r.drive, r.sim, r.cycle_s)


@contextmanager
def _lean_pair() -> Iterator[Any]:
    with rig("contract-lean", profile=LEAN_PROFILE, configure=False) as r:
        yield _PairHandle(r.bus, r.drive, r.sim, r.cycle_s)


@dataclass
class _PairHandle:
    bus: Cia402Bus
    drive: Cia402Drive
    sim: SimNode  #: .model (DriveModel), .inject(name, ...)
    cycle_s: float


def make_pairs() -> list[tuple[str, Callable[[], Any]]]:
    """[(id, factory)] for the contract tests; ``factory()`` is a context manager."""
    return [("cia402-virtual", _pair), ("cia402-lean-csp-virtual", _lean_pair)]


# -- several nodes on one bus, in lockstep -------------------------------------------------------


@dataclass
class MultiRig:
    """Several drives of one simulator on one bus, in lockstep on a simulated clock.

    ``step()`` is one engine cycle: the clock moves one period, ``begin_cycle`` (no waiting),
    every drive's ``read()`` (a raised DriveError is kept in ``errors`` and the last actuals
    are used), the setpoints of the enabled drives, ``end_cycle``."""

    bus: Cia402Bus
    drives: dict[str, Cia402Drive]
    simulator: Cia402Simulator
    clock: Any  #: hobsync.controller.runtime.engine.SimClock
    cycle_s: float = CYCLE_S
    cycle_no: int = 0
    events: list[DriveEvent] = field(default_factory=list)
    errors: list[tuple[int, str, Exception]] = field(default_factory=list)
    owner: object = field(default_factory=object)

    def node(self, axis: str) -> SimNode:
        return self.simulator.nodes[self.drives[axis].node_id]

    def step(
        self, setpoints: dict[str, Callable[[Actuals], Setpoint | None]] | None = None
    ) -> dict[str, Actuals]:
        self.cycle_no += 1
        self.clock.advance(self.cycle_s)
        self.bus.begin_cycle(self.cycle_no, 0.0)
        out: dict[str, Actuals] = {}
        for axis, drive in self.drives.items():
            try:
                out[axis] = drive.read()
            except Exception as exc:  # kept for the test, which asserts on it
                self.errors.append((self.cycle_no, axis, exc))
                assert drive._actuals is not None
                out[axis] = drive._actuals
            fn = (setpoints or {}).get(axis)
            if fn is not None and drive.is_enabled:
                sp = fn(out[axis])
                if sp is not None:
                    drive.write(sp, owner=self.owner)
        self.bus.end_cycle(self.cycle_no)
        return out

    def enable(self, mode: Any, max_cycles: int = 60) -> None:
        for d in self.drives.values():
            d.claim(self.owner)
            d.activate(mode)
        hold = {axis: _hold for axis in self.drives}
        for _ in range(max_cycles):
            if all(d.is_enabled for d in self.drives.values()):
                return
            self.step(hold)
        raise AssertionError("not all drives enabled")

    def kinds(self, kind: Any, axis: str | None = None) -> list[DriveEvent]:
        return [e for e in self.events if e.kind is kind and (axis is None or e.axis == axis)]


@contextmanager
def multi_rig(
    tag: str,
    nodes: dict[str, tuple[int, DriveModelParams]],
    *,
    profile: str = LEAN_PROFILE,
    options: dict[str, object] | None = None,
) -> Iterator[MultiRig]:
    """Drives ``axis -> (node id, drive-model params)`` on one fresh ``virtual`` channel,
    configured (threaded), then switched into lockstep on a SimClock."""
    from hobsync.controller.runtime.engine import SimClock

    spec = unique_channel(tag)
    simulator = Cia402Simulator(spec, [n for n, _ in nodes.values()], None, {n: p for n, p in nodes.values()})
    simulator.start()
    bus = Cia402Plugin.create_bus(spec, {})
    assert isinstance(bus, Cia402Bus)
    try:
        bus.open()
        drives: dict[str, Cia402Drive] = {}
        for axis, (node_id, _p) in nodes.items():
            opts = dict(options or {})
            d = Cia402Plugin.create_drive(DriveSpec(axis, node_id, profile, CYCLE_S, opts), bus)
            assert isinstance(d, Cia402Drive)
            drives[axis] = d
        clock = SimClock()
        r = MultiRig(bus, drives, simulator, clock)
        for d in drives.values():
            d.add_listener(r.events.append)
            d.configure()
        assert bus.offer_lockstep(simulator) and bus.enter_lockstep(clock.now_s)
        try:
            yield r
        finally:
            bus.leave_lockstep()
        for d in drives.values():
            d.shutdown()
    finally:
        bus.close()
        simulator.stop()
    simulator.check()
