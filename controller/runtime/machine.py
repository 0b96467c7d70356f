"""A machine profile turned into open buses, configured drives and scaled axes.

:class:`MachineRuntime` builds, for a validated :class:`~hobsync.controller.config.model.Machine`:

* one :class:`~hobsync.drivers.base.Bus` per ``[buses.NAME]`` table, from the driver named
  there (entry-point group ``hobsync.drivers``, :mod:`hobsync.drivers.registry`);
* one :class:`~hobsync.drivers.base.Drive` per ``[axes.L]`` table on its bus;
* when the bus says ``simulate = true``, first the driver's embedded simulator
  (:attr:`~hobsync.drivers.base.DriverFactory.simulator`, one node per axis, built from
  each axis's :class:`~hobsync.drivers.base.SimAxis`); the master then connects to the
  simulator's own spec (a per-run ``virtual`` channel, a loopback port).  After every
  cycle on a simulated clock :meth:`MachineRuntime.after_cycle` moves a simulator's own
  clock (Modbus) once its bus is idle;
* **lockstep** (``lockstep=True``, the default): a simulator that offers a lockstep peer
  is offered to its bus (:meth:`~hobsync.drivers.base.Bus.offer_lockstep`); the engine
  switches it on when it runs on a simulated clock, so the engine's thread carries every
  frame and the drives' heartbeats and watchdogs run on the simulated clock with the drive
  profile's own timeouts.  Simulated buses that cannot (``udp_multicast``, or
  ``lockstep=False``) run their receive threads, and the simulator gives the drives the
  options it needs for that (:meth:`~hobsync.drivers.base.EmbeddedSimulator.drive_options`:
  looser wall-clock heartbeat timeouts).  A lockstep-capable bus run on the wall clock
  (``--realtime``) stays threaded, with the profile's timeouts, as a real drive would have
  them;
* an :class:`Axis` per letter: the transmission (:class:`AxisScale` from counts per motor
  rev, reduction, lead and direction), INT32 unwrapping, and the machine-frame offset.

**Machine-frame counts**: ``counts = unwrapped drive counts + zero_counts``; ``counts = 0``
is the machine zero of the axis, ``counts = per_unit * value`` with ``per_unit`` the
signed counts per degree (rotary) or per mm (linear), the direction flag included.
Referencing sets ``zero_counts`` so that the present position reads :attr:`Axis.home`:

* X: ``max_position`` (fully retracted; X is the centre distance, + away from the work),
  200 mm when the profile gives none;
* Z: ``max_position`` (top), 0 when none; Y, A, B, C: 0 (clamped into the soft limits).

Simulated drives (:func:`sim_axis`): the preset named by ``sim_model`` with the axis's
``counts_per_rev``, a velocity limit that allows ``max_speed`` with 10 % margin, and a
quick-stop / fault-reaction ramp equal to the axis's ``max_accel`` (the drive's 0x6085 set
to the machine's ramp).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hobsync.controller.config.model import AxisConfig, BusConfig, Machine
from hobsync.controller.errors import ControllerError, DriveError
from hobsync.controller.kinematics.egb import AxisScale, Unwrapper, wrap_int32
from hobsync.drivers import registry
from hobsync.drivers.base import (
    Actuals,
    Bus,
    Drive,
    DriveSpec,
    EmbeddedSimulator,
    Lifecycle,
    Mode,
    Setpoint,
    SimAxis,
)

_RUN_IDS = itertools.count(1)
#: controller-side position loop gain for drives streamed in velocity mode (Modbus), 1/s
VELOCITY_MODE_KP_PER_S = 25.0
#: a simulator's own clock moves on only once its bus's I/O thread is idle (wall clock), s
TIMEOUT_BUS_IDLE_S = 1.0
SIM_SPEED_MARGIN = 1.1  #: a simulated drive's velocity limit over the axis's max_speed


def sim_axis(cfg: AxisConfig, overrides: dict[str, Any] | None = None, present: bool = True) -> SimAxis:
    """The simulated drive of one axis (see the module docstring)."""
    k = cfg.motor_rad_per_unit
    return SimAxis(
        axis=cfg.letter,
        address=cfg.address,
        profile_path=cfg.drive,
        preset=cfg.sim_model,
        counts_per_rev=cfg.counts_per_rev,
        velocity_limit_rad_s=SIM_SPEED_MARGIN * cfg.max_speed_units_per_s * k,
        quick_stop_decel_rad_s2=cfg.max_accel_units_per_s2 * k,
        overrides=dict(overrides or {}),
        present=present,
        # a rotary axis homes to the next mark of its revolution, not back over every turn
        home_index_period_counts=round(cfg.counts_per_unit) if cfg.rotary else 0,
    )


@dataclass
class Axis:
    """One machine axis: drive, transmission and machine frame (see the module docstring)."""

    letter: str
    config: AxisConfig
    drive: Drive
    scale: AxisScale
    per_unit: float  #: signed counts per deg (rotary) or mm (linear)
    home: float  #: machine value assigned at referencing, deg or mm
    unwrapper: Unwrapper = field(default_factory=Unwrapper)
    zero_counts: int = 0
    act_counts: int = 0  #: machine-frame actual position
    act_vel_counts_per_s: float = 0.0
    cmd_counts: int = 0  #: the last command sent, machine frame
    cmd_vel_counts_per_s: float = 0.0
    actuals: Actuals | None = None
    mode: Mode = Mode.CSP
    error: DriveError | None = None  #: the first error this axis raised
    #: the actuals of this cycle are an estimate (the drive's data did not arrive)
    estimated: bool = False
    #: the stop deceleration last written to the drive (its own ramp), counts/s^2
    stop_decel_counts_per_s2: int | None = None
    _prev_fresh: tuple[int, int] | None = None  #: (unwrapped counts, cycle) of the last fresh actuals
    _fresh_vel: float = 0.0  #: the velocity at the last fresh actuals, counts/s

    @property
    def rotary(self) -> bool:
        return self.config.rotary

    def to_counts(self, value: float) -> int:
        """Machine value (deg / mm) to machine-frame counts, rounded."""
        return round(value * self.per_unit)

    def to_units(self, counts: float) -> float:
        return counts / self.per_unit

    @property
    def act(self) -> float:
        """Actual position, deg or mm."""
        return self.act_counts / self.per_unit

    @property
    def act_vel(self) -> float:
        return self.act_vel_counts_per_s / self.per_unit

    def update(self, actuals: Actuals, period_s: float | None = None) -> None:
        """Take this cycle's actuals.

        The actual velocity is the difference of the fresh absolute positions over the
        cycles between them (``period_s`` given), not the drive's velocity object: a drive
        profile may send 0x606C in a slower TPDO (the lean CSP mapping: every 10th SYNC),
        and the synchronized stop and actual-value coupling feed forward this velocity.
        Without a previous fresh position (the first cycle), and while the drive homes (it
        presets its own position), the drive's value is used."""
        self.actuals = actuals
        unwrapped = self.unwrapper.update(actuals.position_counts)
        self.act_counts = unwrapped + self.zero_counts
        prev = self._prev_fresh
        if self.mode is Mode.HOMING:
            # the drive presets its position when homing is attained: differences would jump
            self.act_vel_counts_per_s = float(actuals.velocity_counts_per_s)
            self._prev_fresh = None
        elif period_s is not None and actuals.age_cycles == 0:
            if prev is not None and actuals.cycle > prev[1]:
                dt = (actuals.cycle - prev[1]) * period_s
                self.act_vel_counts_per_s = (unwrapped - prev[0]) / dt
            else:
                self.act_vel_counts_per_s = float(actuals.velocity_counts_per_s)
            self._prev_fresh = (unwrapped, actuals.cycle)
        elif period_s is None:
            self.act_vel_counts_per_s = float(actuals.velocity_counts_per_s)
        elif prev is not None:
            self._dead_reckoning(prev, (actuals.cycle - prev[1]) * period_s)
        self.estimated = actuals.age_cycles > 0 and prev is not None and self.mode is not Mode.HOMING
        if not self.estimated:
            self._fresh_vel = self.act_vel_counts_per_s

    def _dead_reckoning(self, fresh: tuple[int, int], age_s: float) -> None:
        """Actuals that did not arrive (a lost TPDO, a node that stopped talking): the
        coupling and the stop must not follow a frozen position.  A drive we still command
        follows our CSP targets (one period late): it is where we sent it.  A drive that
        stops on its own (fault reaction, it left NMT OPERATIONAL) ramps down from the state
        of its last answer (it stopped answering when it began to stop) at its own stop
        deceleration (the last one written, see :mod:`hobsync.controller.runtime.command`)."""
        if self.drive.state is Lifecycle.ACTIVE:
            self.act_counts = self.cmd_counts
            self.act_vel_counts_per_s = self.cmd_vel_counts_per_s
            return
        v0 = self._fresh_vel
        own = self.config.max_accel_units_per_s2 * abs(self.per_unit)
        decel = float(self.stop_decel_counts_per_s2 or own)
        t = min(age_s, abs(v0) / decel)
        sign = 1.0 if v0 > 0 else -1.0
        self.act_counts = round(fresh[0] + self.zero_counts + v0 * t - sign * decel * t * t / 2)
        self.act_vel_counts_per_s = v0 - sign * decel * t

    def reference(self) -> None:
        """Make the present position read :attr:`home` (machine frame)."""
        self.zero_counts = self.to_counts(self.home) - self.unwrapper.absolute
        self.act_counts = self.unwrapper.absolute + self.zero_counts
        self.cmd_counts = self.act_counts

    def set_homed_frame(self) -> None:
        """Machine frame of an axis its drive has homed: the drive's zero (0 counts) reads
        :attr:`home`."""
        assert self.actuals is not None
        drive_zero_unwrapped = self.unwrapper.absolute - self.actuals.position_counts
        self.zero_counts = self.to_counts(self.home) - drive_zero_unwrapped
        self.act_counts = self.unwrapper.absolute + self.zero_counts
        self.cmd_counts = self.act_counts
        self.cmd_vel_counts_per_s = 0.0

    def setpoint(
        self,
        counts: int,
        vel_counts_per_s: float,
        period_s: float,
        stop_decel_counts_per_s2: int | None = None,
    ) -> Setpoint:
        """The drive setpoint for a machine-frame command.  CSP: the position and, as
        velocity feed-forward (0x60B1), the slope of the segment from the last command;
        velocity modes: ``vel_counts_per_s`` + a controller-side P loop on the position
        predicted one period ahead.  ``stop_decel_counts_per_s2``: the drive's own stop
        ramp from now on (0x6085; see :mod:`hobsync.controller.runtime.command`)."""
        prev = self.cmd_counts
        self.cmd_counts = counts
        self.cmd_vel_counts_per_s = vel_counts_per_s
        if self.mode is Mode.CSP:
            # the drive interpolates linearly from the last target to this one over one
            # period: the matching feed-forward is that segment's slope
            ff = round((counts - prev) / period_s) if self.drive.capabilities.velocity_feedforward else 0
            return Setpoint(
                position_counts=wrap_int32(counts - self.zero_counts),
                velocity_counts_per_s=ff,
                stop_decel_counts_per_s2=stop_decel_counts_per_s2,
            )
        predicted = self.act_counts + self.act_vel_counts_per_s * period_s
        v = vel_counts_per_s + VELOCITY_MODE_KP_PER_S * (counts - predicted)
        return Setpoint(velocity_counts_per_s=round(v), stop_decel_counts_per_s2=stop_decel_counts_per_s2)


def default_home(cfg: AxisConfig) -> float:
    if cfg.letter == "X":
        return cfg.max_position if cfg.max_position is not None else 200.0
    if cfg.letter == "Z":
        return cfg.max_position if cfg.max_position is not None else 0.0
    lo = cfg.min_position if cfg.min_position is not None else -math.inf
    hi = cfg.max_position if cfg.max_position is not None else math.inf
    return min(max(0.0, lo), hi)


def axis_scale(cfg: AxisConfig) -> AxisScale:
    if cfg.rotary:
        return AxisScale.rotary_axis(cfg.counts_per_rev, cfg.reduction[0], cfg.reduction[1], cfg.direction)
    assert cfg.lead_mm is not None
    return AxisScale.linear_axis(
        cfg.counts_per_rev, cfg.lead_mm, cfg.reduction[0], cfg.reduction[1], cfg.direction
    )


class MachineRuntime:
    """Buses, drives, axes and embedded simulators of one machine.  ``open()`` then
    ``close()`` (also on errors); see the module docstring.

    :param bus_override: replaces the ``spec`` of every bus (``--bus``); simulators are then
        not started (a real or external bench)
    :param drive_options: per-axis ``DriveSpec.options`` (e.g. looser heartbeat timeouts)
    :param sim_overrides: per-axis changes to the simulator's drive model
        (``SimAxis.overrides``: DriveModelParams fields)
    :param skip_sim_nodes: axes whose simulated drive is absent (a drive that never boots)
    :param lockstep: offer lockstep to buses whose simulator offers it (module docstring)
    """

    def __init__(
        self,
        machine: Machine,
        *,
        bus_override: str | None = None,
        drive_options: dict[str, dict[str, object]] | None = None,
        sim_overrides: dict[str, dict[str, Any]] | None = None,
        skip_sim_nodes: set[str] | None = None,
        lockstep: bool = True,
    ):
        self.machine = machine
        self.lockstep = lockstep
        self.bus_override = bus_override
        self.drive_options = drive_options or {}
        self.sim_overrides = sim_overrides or {}
        self.skip_sim_nodes = skip_sim_nodes or set()
        self.run_id = f"{os.getpid()}-{next(_RUN_IDS)}"
        self.buses: dict[str, Bus] = {}
        self.axes: dict[str, Axis] = {}
        self.simulators: dict[str, EmbeddedSimulator] = {}  #: bus name -> its embedded simulator
        self.sim_nodes: dict[str, Any] = {}  #: axis letter -> simulated node (fault injection, tests)
        self._closers: list[Callable[[], None]] = []
        self._reported: set[tuple[str, str]] = set()  #: simulator errors already raised

    @property
    def simulated(self) -> bool:
        return self.bus_override is None and all(b.simulate for b in self.machine.buses.values())

    # -- open / close ----------------------------------------------------------------
    def open(self) -> None:
        """Start simulators, open buses, create and configure every drive (blocking)."""
        try:
            for name, bcfg in self.machine.buses.items():
                self._open_bus(name, bcfg)
            for axis in self.axes.values():
                axis.drive.configure()
        except BaseException:
            self.close()
            raise

    def _open_bus(self, name: str, bcfg: BusConfig) -> None:
        factory = registry.load(bcfg.driver)
        axes = [a for a in self.machine.axes.values() if a.bus == name]
        spec = self.bus_override or bcfg.spec
        sim: EmbeddedSimulator | None = None
        if bcfg.simulate and self.bus_override is None:
            sim = self._start_simulator(name, factory, bcfg, axes)
            spec = sim.spec
        bus = factory.create_bus(spec, factory.bus_options(bcfg.bitrate_bps))
        bus.open()
        self._closers.append(bus.close)
        self.buses[name] = bus
        peer = sim.lockstep_peer if sim is not None else None
        lockstep = self.lockstep and peer is not None and bus.offer_lockstep(peer)
        for cfg in axes:
            opts: dict[str, object] = dict(sim.drive_options(lockstep)) if sim is not None else {}
            opts.update(self.drive_options.get(cfg.letter, {}))
            ds = DriveSpec(cfg.letter, cfg.address, cfg.drive, self.machine.cycle_s, opts)
            drive = factory.create_drive(ds, bus)
            self._closers.append(drive.shutdown)
            scale = axis_scale(cfg)
            per = float(scale.counts_per_unit) * cfg.direction
            per_unit = per / 360.0 if cfg.rotary else per
            self.axes[cfg.letter] = Axis(cfg.letter, cfg, drive, scale, per_unit, default_home(cfg))

    def _start_simulator(
        self, name: str, factory: Any, bcfg: BusConfig, axes: list[AxisConfig]
    ) -> EmbeddedSimulator:
        make = registry.load_simulator(factory)
        sims = [
            sim_axis(c, self.sim_overrides.get(c.letter), c.letter not in self.skip_sim_nodes) for c in axes
        ]
        sim = make(bcfg.spec, sims, self.run_id)
        sim.start()
        self._closers.append(sim.stop)
        self.simulators[name] = sim
        self.sim_nodes.update(sim.nodes)
        return sim

    def after_cycle(self, period_s: float) -> None:
        """Called by the runtime after every bus's ``end_cycle`` on a simulated clock: moves
        each simulator's own clock one period once its bus is idle, then raises any error an
        embedded simulator met in its own code (canopen and pymodbus would only log it): the
        simulated machine is broken, and the run must say so."""
        for name, sim in self.simulators.items():
            if not self.buses[name].wait_idle(TIMEOUT_BUS_IDLE_S):
                raise DriveError(f"bus {name}: I/O still busy {TIMEOUT_BUS_IDLE_S:g} s after the cycle")
            sim.after_cycle(period_s)
        self.check_simulators()

    def check_simulators(self) -> None:
        """Raise the first error an embedded simulator met in its own code, once: the run
        stops on it and goes on stopping."""
        for name, sim in self.simulators.items():
            try:
                sim.check()
            except Exception as exc:
                key = (name, repr(exc))
                if key in self._reported:
                    continue
                self._reported.add(key)
                raise ControllerError(f"embedded simulator of bus {name!r} failed in {exc}") from exc

    def close(self) -> None:
        """Shut drives down, close buses, stop simulators; every error is collected and the
        first one raised after all were tried."""
        errors: list[BaseException] = []
        while self._closers:
            fn = self._closers.pop()
            try:
                fn()
            except Exception as exc:
                errors.append(exc)
        if errors:
            raise errors[0]
