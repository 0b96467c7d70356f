"""One contract, every (driver, simulator) pair: the behaviour drivers/base.py promises.

Like python-can's back2back tests, the same test class runs against each pair.  The pairs
come from the pair modules of the test helpers, one per driver family:

* ``tests/helpers/pair_cia402.py`` and ``tests/helpers/pair_modbus.py`` each define
  ``make_pairs() -> list[tuple[str, Callable[[], ContextManager[Pair]]]]``.
* Entering a factory's context manager yields an object with ``bus`` (an opened
  :class:`~hobsync.drivers.base.Bus`), ``drive`` (an UNCONFIGURED
  :class:`~hobsync.drivers.base.Drive` on that bus), ``sim`` (the simulator handle: ``.model``
  is its :class:`~hobsync.simulators.drive_model.DriveModel`, ``.inject(name)`` supports at
  least ``"fault"``) and ``cycle_s`` (the engine period).  An optional ``advance(dt_s)``
  moves a simulated clock on (the Modbus simulator's injected clock); it is called once per
  cycle, after ``end_cycle``.

A missing pair module skips its pairs with the reason; a pair module that exists but fails
to import or to list its pairs is a test failure (with its error), not a skip.

Every cycle is driven as the engine drives it::

    bus.begin_cycle(k, timeout_s); drive.read(); drive.write(...); bus.end_cycle(k)

All checks count cycles (simulated time), never wall-clock time.
"""

from __future__ import annotations

import importlib
import math
import traceback
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import pytest

from hobsync.controller.errors import CommandOwnershipError, DriveError, DriveFault
from hobsync.drivers.base import Actuals, DriveEvent, EventKind, Lifecycle, Mode, Setpoint
from hobsync.simulators.drive_model import shortest_int32_diff

HELPERS = Path(__file__).resolve().parents[1] / "helpers"
PAIR_MODULES = ("pair_cia402", "pair_modbus")

TIMEOUT_CYCLE_S = 1.0  #: bound on one begin_cycle wait (only reached when data is missing)
ENABLE_CYCLES = 100  #: a drive must report enabled within this many cycles of activate()
FAULT_CYCLES = 50  #: an injected fault must surface within this many cycles
SETTLE_S = 0.4  #: simulated time allowed for a velocity step to settle


# -- pair discovery --------------------------------------------------------------------
def _load_pair_module(name: str) -> Any:
    return importlib.import_module(f"tests.helpers.{name}")


def _broken(message: str) -> Callable[[], AbstractContextManager[Any]]:
    def factory() -> AbstractContextManager[Any]:
        pytest.fail(message, pytrace=False)

    return factory


def _collect_pairs() -> list[Any]:
    params = []
    for name in PAIR_MODULES:
        if not (HELPERS / f"{name}.py").exists():
            reason = f"tests/helpers/{name}.py does not exist yet (no pairs from that driver family)"
            params.append(pytest.param(None, id=f"{name}-missing", marks=pytest.mark.skip(reason=reason)))
            continue
        try:
            pairs = _load_pair_module(name).make_pairs()
        except Exception:
            message = (
                f"tests/helpers/{name}.py failed to import or make_pairs() failed:\n{traceback.format_exc()}"
            )
            params.append(pytest.param(_broken(message), id=f"{name}-broken"))
            continue
        if not pairs:
            message = f"tests/helpers/{name}.py: make_pairs() returned no pairs"
            params.append(pytest.param(_broken(message), id=f"{name}-empty"))
        for pair_id, factory in pairs:
            params.append(pytest.param(factory, id=str(pair_id)))
    return params


PAIRS = _collect_pairs()


# -- the cycle driver ------------------------------------------------------------------
class Engine:
    """Drives one pair cycle by cycle, as the cyclic engine does, and records events."""

    def __init__(self, pair: Any):
        self.pair = pair
        self.bus = pair.bus
        self.drive = pair.drive
        self.model = pair.sim.model
        self.cycle_s: float = float(pair.cycle_s)
        self.k = 0
        self.owner = object()
        self.events: list[DriveEvent] = []
        self.drive.add_listener(self.events.append)
        self._advance: Callable[[float], None] | None = getattr(pair, "advance", None)

    def cycle(self, setpoint: Setpoint | None = None) -> Actuals:
        """One full cycle; a read() error propagates after the cycle is closed."""
        self.k += 1
        self.bus.begin_cycle(self.k, TIMEOUT_CYCLE_S)
        try:
            actuals = self.drive.read()
            if setpoint is not None and self.drive.state is Lifecycle.ACTIVE:
                self.drive.write(setpoint, owner=self.owner)
        finally:
            self.bus.end_cycle(self.k)
            if self._advance is not None:
                self._advance(self.cycle_s)
        return actuals

    def cycles(self, n: int, setpoint: Setpoint | None = None) -> Actuals:
        actuals = self.cycle(setpoint)
        for _ in range(n - 1):
            actuals = self.cycle(setpoint)
        return actuals

    def n_cycles(self, seconds: float) -> int:
        return max(1, math.ceil(seconds / self.cycle_s))

    def configure(self) -> None:
        self.drive.configure()
        assert self.drive.state is Lifecycle.INACTIVE
        self.drive.claim(self.owner)
        self.cycles(3)

    def activate(self, mode: Mode, setpoint: Setpoint) -> int:
        """activate(mode) and cycle until the drive reports enabled; returns the cycles used."""
        self.drive.activate(mode)
        assert self.drive.state is Lifecycle.ACTIVE
        for n in range(1, ENABLE_CYCLES + 1):
            self.cycle(setpoint)
            if self.drive.is_enabled:
                return n
        raise AssertionError(f"drive not enabled {ENABLE_CYCLES} cycles after activate({mode.name})")

    def velocity_mode(self) -> Mode:
        modes = self.drive.capabilities.modes
        for mode in (Mode.CSV, Mode.PROFILE_VELOCITY):
            if mode in modes:
                return mode
        names = ", ".join(sorted(m.name for m in modes))
        pytest.skip(f"{self.drive.driver_name} offers neither CSV nor profile velocity (only {names})")

    def standstill_mode(self) -> tuple[Mode, Setpoint]:
        """A mode the drive offers and a setpoint that holds the axis still in it: a velocity
        mode with 0, or CSP at the present position (read from the drive)."""
        modes = self.drive.capabilities.modes
        for mode in (Mode.CSV, Mode.PROFILE_VELOCITY):
            if mode in modes:
                return mode, Setpoint(velocity_counts_per_s=0)
        if Mode.CSP in modes:
            return Mode.CSP, Setpoint(position_counts=self.cycle().position_counts)
        names = ", ".join(sorted(m.name for m in modes))
        pytest.skip(f"{self.drive.driver_name} offers no cyclic mode (only {names})")

    def probe_velocity_counts_per_s(self) -> int:
        """Half a motor revolution per second: small for every preset."""
        return self.model.params.counts_per_rev // 2


@pytest.fixture(params=PAIRS)
def engine(request: pytest.FixtureRequest) -> Iterator[Engine]:
    factory = request.param
    with factory() as pair:
        eng = Engine(pair)
        try:
            yield eng
        finally:
            eng.drive.shutdown()


# -- the contract ----------------------------------------------------------------------
class TestDriveContract:
    def test_capabilities_fit_the_cycle(self, engine: Engine) -> None:
        caps = engine.drive.capabilities
        assert caps.modes, "a drive supports at least one mode"
        assert 0 < caps.min_cycle_s <= engine.cycle_s
        assert engine.drive.state is Lifecycle.UNCONFIGURED

    def test_configure_gives_readable_inactive_drive_that_refuses_writes(self, engine: Engine) -> None:
        engine.model.set_position_counts(123_456)  # a value the driver can only know by reading
        engine.configure()
        actuals = engine.cycles(3)
        assert actuals.position_counts == engine.model.position_counts
        assert actuals.age_cycles == 0
        assert actuals.error_code == 0
        assert not engine.drive.is_enabled
        assert not engine.model.power_stage_on
        with pytest.raises(DriveError, match="refused"):
            engine.drive.write(Setpoint(velocity_counts_per_s=1000), owner=engine.owner)
        assert engine.drive.state is Lifecycle.INACTIVE
        unsupported = sorted(set(Mode) - engine.drive.capabilities.modes, key=lambda m: m.value)
        if unsupported:
            with pytest.raises(DriveError, match="not supported"):
                engine.drive.activate(unsupported[0])
            assert engine.drive.state is Lifecycle.INACTIVE

    def test_velocity_follows_setpoint(self, engine: Engine) -> None:
        engine.configure()
        mode = engine.velocity_mode()
        engine.activate(mode, Setpoint(velocity_counts_per_s=0))
        assert engine.model.power_stage_on
        v = engine.probe_velocity_counts_per_s()
        sp = Setpoint(velocity_counts_per_s=v)
        engine.cycles(engine.n_cycles(SETTLE_S), sp)
        start = engine.cycle(sp)
        n = engine.n_cycles(0.2)
        end = engine.cycles(n, sp)
        assert end.velocity_counts_per_s == pytest.approx(v, rel=0.02)
        assert engine.model.velocity_counts_per_s == pytest.approx(v, rel=0.02)
        travelled = shortest_int32_diff(end.position_counts, start.position_counts)
        assert travelled == pytest.approx(v * n * engine.cycle_s, rel=0.05)
        # and back to standstill
        engine.cycles(engine.n_cycles(SETTLE_S), Setpoint(velocity_counts_per_s=0))
        assert engine.model.at_standstill

    def test_csp_position_follows(self, engine: Engine) -> None:
        caps = engine.drive.capabilities
        if Mode.CSP not in caps.modes:
            pytest.skip(f"{engine.drive.driver_name} does not offer CSP")
        engine.configure()
        here = engine.cycle().position_counts
        engine.activate(Mode.CSP, Setpoint(position_counts=here))
        here = engine.cycle(Setpoint(position_counts=here)).position_counts
        v = engine.probe_velocity_counts_per_s()
        ff = v if caps.velocity_feedforward else 0
        step_counts = round(v * engine.cycle_s)
        target = here
        worst = 0
        n = engine.n_cycles(0.6)
        for i in range(n):
            target += step_counts
            actuals = engine.cycle(Setpoint(position_counts=target, velocity_counts_per_s=ff))
            if i > n // 2:  # after the start transient: the axis tracks the moving target
                worst = max(worst, abs(shortest_int32_diff(target, actuals.position_counts)))
        assert engine.model.fault_code == 0
        # latency: the target is latched one cycle later, interpolated over one more, read one later
        assert worst <= 4 * step_counts + v / engine.model.params.position_kp_per_s
        moved = shortest_int32_diff(actuals.position_counts, here)
        assert moved == pytest.approx(n * step_counts, abs=4 * step_counts + v / 50)

    def test_deactivate_disables_power_stage(self, engine: Engine) -> None:
        engine.configure()
        engine.activate(*engine.standstill_mode())
        engine.drive.deactivate()
        assert engine.drive.state is Lifecycle.INACTIVE
        for _ in range(ENABLE_CYCLES):
            engine.cycle()
            if not engine.model.power_stage_on and not engine.drive.is_enabled:
                break
        assert not engine.model.power_stage_on
        assert not engine.drive.is_enabled
        with pytest.raises(DriveError, match="refused"):
            engine.drive.write(Setpoint(), owner=engine.owner)

    def test_second_owner_is_refused(self, engine: Engine) -> None:
        engine.configure()
        mode, hold = engine.standstill_mode()
        engine.activate(mode, hold)
        engine.cycles(engine.n_cycles(SETTLE_S), hold)
        intruder = object()
        with pytest.raises(CommandOwnershipError):
            engine.drive.claim(intruder)
        here = hold.position_counts or 0
        with pytest.raises(CommandOwnershipError):
            engine.drive.write(
                Setpoint(position_counts=here + 10_000, velocity_counts_per_s=10_000), owner=intruder
            )
        engine.cycles(5, hold)
        assert engine.model.at_standstill  # the intruder's setpoint never reached the drive

    def test_injected_fault_surfaces_and_reset_recovers(self, engine: Engine) -> None:
        engine.configure()
        mode, hold = engine.standstill_mode()
        engine.activate(mode, hold)
        if mode is Mode.CSP:
            sp = hold
        else:
            sp = Setpoint(velocity_counts_per_s=engine.probe_velocity_counts_per_s())
        engine.cycles(engine.n_cycles(0.1), sp)
        engine.pair.sim.inject("fault")
        raised: DriveFault | None = None
        for _ in range(FAULT_CYCLES):
            try:
                engine.cycle(sp)
            except DriveFault as exc:
                raised = exc
                break
            except DriveError:
                # the receive thread moved the drive to FAULT between read() and write():
                # write() refused; the fault itself must come from the next read()
                if engine.drive.state is not Lifecycle.FAULT:
                    raise
        assert raised is not None, f"no DriveFault from read() within {FAULT_CYCLES} cycles of the fault"
        assert engine.model.fault_code != 0
        assert engine.drive.state is Lifecycle.FAULT
        assert engine.drive.fault is not None
        faults = [e for e in engine.events if e.kind is EventKind.FAULT]
        assert len(faults) == 1 and isinstance(faults[0].error, DriveFault)
        actuals = None
        for _ in range(4):  # raised once (other errors queued with it may follow), then readable
            try:
                actuals = engine.cycle()
                break
            except DriveFault as exc:
                assert exc is not raised, "the same fault was raised twice"
        assert actuals is not None, "read() keeps raising after the fault was delivered"
        assert actuals.error_code != 0
        with pytest.raises(DriveError):
            engine.drive.write(sp, owner=engine.owner)

        engine.drive.reset_fault()
        assert engine.drive.state is Lifecycle.INACTIVE
        for _ in range(FAULT_CYCLES):
            actuals = engine.cycle()
            if engine.model.fault_code == 0 and actuals.error_code == 0:
                break
        assert engine.model.fault_code == 0
        assert actuals.error_code == 0
        engine.activate(mode, hold)  # usable again
        assert engine.model.power_stage_on
