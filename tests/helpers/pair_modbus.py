"""Modbus (driver, simulator) pairs for the shared contract test, and helpers for the
Modbus tests.

``make_pairs()`` returns ``[(id, factory)]``: ``modbus-tcp`` always, ``modbus-rtu`` when
``socat`` is installed.  ``factory()`` is a context manager yielding a :class:`ModbusPair`:

* ``bus``: an opened :class:`~hobsync.drivers.modbus.bus.ModbusBus`;
* ``drive``: an UNCONFIGURED :class:`~hobsync.drivers.modbus.drive.ModbusDrive` (axis "B",
  device id 1, map ``profiles/drives/generic-modbus.toml``);
* ``sim``: the :class:`~hobsync.simulators.modbus.ModbusDriveSimulator`; ``sim.model`` is the
  drive's :class:`~hobsync.simulators.drive_model.DriveModel`; ``sim.inject(name)`` supports
  "fault" (alarm 0x2310), "drop", "delay", "exception", "disconnect", "restore", "clear";
* ``cycle_s``: 4 ms over TCP, 20 ms over RTU at 115200 baud (the generic map needs 11.4 ms
  per cycle there, see ``drive.capabilities.min_cycle_s``);
* ``advance(dt_s)``: the simulator runs on a simulated clock that only this hook moves.
  It first waits (bounded) until the bus's I/O thread has finished the batch handed over
  by ``end_cycle``, so every request of a cycle sees the same simulated instant: call it
  once per cycle, after ``end_cycle``.

For the Modbus tests: :func:`modbus_pair` (TCP or RTU, several device ids, other maps,
drives for ids the simulator does not have) and :class:`Cycler` (engine-style cycles that
record events).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from hobsync.controller.errors import DriveError
from hobsync.drivers.base import Actuals, DriveEvent, DriveSpec, EventKind, Lifecycle, Mode, Setpoint
from hobsync.drivers.modbus import ModbusPlugin
from hobsync.drivers.modbus.bus import ModbusBus
from hobsync.drivers.modbus.drive import ModbusDrive
from hobsync.drivers.modbus.regmap import load_register_map
from hobsync.simulators.drive_model import DriveModel, DriveModelParams
from hobsync.simulators.modbus import ModbusDriveSimulator, PtyPair, SimulatedDrive

ROOT = Path(__file__).resolve().parents[2]
GENERIC = ROOT / "profiles" / "drives" / "generic-modbus.toml"
DELTA = ROOT / "profiles" / "drives" / "delta-asda-b2.toml"
TCP_CYCLE_S = 0.004
RTU_CYCLE_S = 0.02
RTU_BAUD = 115200
TIMEOUT_IDLE_S = 5.0  #: bound on waiting for the bus's I/O thread (only reached on a bug)
HAVE_SOCAT = shutil.which("socat") is not None


class SimClock:
    """A clock that moves only when told to (seconds)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@dataclass
class ModbusPair:
    bus: ModbusBus
    drive: ModbusDrive
    sim: ModbusDriveSimulator
    cycle_s: float
    clock: SimClock
    drives: dict[int, ModbusDrive] = field(default_factory=dict)  #: every drive by device id
    pty: PtyPair | None = None

    def advance(self, dt_s: float) -> None:
        if not self.bus.wait_idle(TIMEOUT_IDLE_S):
            raise AssertionError(f"bus I/O thread still busy after {TIMEOUT_IDLE_S} s")
        self.clock.t += dt_s


@contextmanager
def modbus_pair(
    transport: str = "tcp",
    *,
    map_path: Path = GENERIC,
    device_ids: tuple[int, ...] = (1,),
    params: DriveModelParams | None = None,
    cycle_s: float | None = None,
    bus_options: dict[str, object] | None = None,
    extra_drive_ids: tuple[int, ...] = (),
) -> Iterator[ModbusPair]:
    """A started simulator with ``device_ids`` and an opened bus with one drive per id
    (axes B, C, X, ...), plus drives for ``extra_drive_ids`` the simulator does not have."""
    clock = SimClock()
    rmap = load_register_map(map_path)
    sims = [SimulatedDrive(i, rmap, DriveModel(params)) for i in device_ids]
    with ExitStack() as stack:
        pty: PtyPair | None = None
        if transport == "tcp":
            sim = ModbusDriveSimulator(sims, tcp=("127.0.0.1", 0), clock=clock)
            sim.start()
            stack.callback(sim.stop)
            spec = f"tcp:127.0.0.1:{sim.port}"
            cycle = cycle_s or TCP_CYCLE_S
        else:
            pty = stack.enter_context(PtyPair())
            sim = ModbusDriveSimulator(sims, rtu=pty.a, baudrate=RTU_BAUD, clock=clock)
            sim.start()
            stack.callback(sim.stop)
            spec = f"rtu:{pty.b}:{RTU_BAUD}"
            cycle = cycle_s or RTU_CYCLE_S
        bus = ModbusPlugin.create_bus(spec, dict(bus_options or {}))
        assert isinstance(bus, ModbusBus)
        bus.open()
        stack.callback(bus.close)
        drives: dict[int, ModbusDrive] = {}
        for axis, dev in zip("BCXYZA", device_ids + extra_drive_ids, strict=False):
            drive = ModbusPlugin.create_drive(DriveSpec(axis, dev, str(map_path), cycle), bus)
            assert isinstance(drive, ModbusDrive)
            drives[dev] = drive
        first = drives[device_ids[0]]
        yield ModbusPair(bus, first, sim, cycle, clock, drives, pty)


def make_pairs() -> list[tuple[str, Callable[[], AbstractContextManager[ModbusPair]]]]:
    pairs: list[tuple[str, Callable[[], AbstractContextManager[ModbusPair]]]] = [
        ("modbus-tcp", lambda: modbus_pair("tcp"))
    ]
    if HAVE_SOCAT:
        pairs.append(("modbus-rtu", lambda: modbus_pair("rtu")))
    return pairs


class Cycler:
    """Drives a pair cycle by cycle as the engine does (begin_cycle, read, write,
    end_cycle, advance) and records every drive's events."""

    def __init__(self, pair: ModbusPair, *, timeout_s: float = TIMEOUT_IDLE_S):
        self.pair = pair
        self.timeout_s = timeout_s
        self.k = 0
        self.owner = object()
        self.events: list[DriveEvent] = []
        for d in pair.drives.values():
            d.add_listener(self.events.append)

    def kinds(self, kind: EventKind) -> list[DriveEvent]:
        return [e for e in self.events if e.kind is kind]

    def configure(self, *drives: ModbusDrive) -> None:
        for d in drives or (self.pair.drive,):
            d.configure()
            d.claim(self.owner)

    def enable(self, mode: Mode = Mode.CSV, *drives: ModbusDrive, max_cycles: int = 20) -> None:
        targets = drives or (self.pair.drive,)
        for d in targets:
            d.activate(mode)
        for _ in range(max_cycles):
            self.cycle_all({d: Setpoint() for d in targets})
            if all(d.is_enabled for d in targets):
                return
        raise AssertionError(f"not enabled within {max_cycles} cycles")

    def cycle_all(
        self,
        setpoints: dict[ModbusDrive, Setpoint] | None = None,
        *,
        timeout_s: float | None = None,
        advance: bool = True,
    ) -> dict[ModbusDrive, Actuals | DriveError]:
        """One cycle for every drive; read errors are returned, not raised."""
        self.k += 1
        p = self.pair
        p.bus.begin_cycle(self.k, self.timeout_s if timeout_s is None else timeout_s)
        out: dict[ModbusDrive, Actuals | DriveError] = {}
        for d in p.drives.values():
            try:
                out[d] = d.read()
            except DriveError as exc:
                out[d] = exc
            sp = (setpoints or {}).get(d)
            if sp is not None and d.state is Lifecycle.ACTIVE:
                d.write(sp, owner=self.owner)
        p.bus.end_cycle(self.k)
        if advance:
            p.advance(p.cycle_s)
        return out

    def cycle(
        self, setpoint: Setpoint | None = None, *, timeout_s: float | None = None, advance: bool = True
    ) -> Actuals:
        """One cycle; the first drive's read() error is raised (after the cycle closed)."""
        d = self.pair.drive
        result = self.cycle_all({d: setpoint} if setpoint else None, timeout_s=timeout_s, advance=advance)[d]
        if isinstance(result, DriveError):
            raise result
        return result

    def until_error(self, setpoint: Setpoint | None = None, max_cycles: int = 10) -> DriveError:
        for _ in range(max_cycles):
            try:
                self.cycle(setpoint)
            except DriveError as exc:
                return exc
        raise AssertionError(f"no error within {max_cycles} cycles")
