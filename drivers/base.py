"""The one drive interface of hobsync.

Every protocol (CiA 402 over CANopen, Modbus RTU/TCP) sits behind these two small
classes, and so do the simulators' drives, because they are reached through the same
drivers over the real protocol stacks.

* :class:`Bus` owns one communication channel and its cycle: for CANopen the python-can
  bus, the canopen ``Network`` and the one SYNC per cycle; for Modbus the client
  connection.  The cyclic engine calls, every period::

      bus.begin_cycle(cycle)      # collect what arrived for this cycle (TPDOs / reads)
      actuals = drive.read()      # for every drive on the bus, never blocking
      drive.write(setpoint, owner=token)
      bus.end_cycle(cycle)        # send setpoints, then SYNC (latches every axis at once)

* :class:`Drive` is one axis.  Lifecycle, modelled on ros2_control::

      UNCONFIGURED --configure()--> INACTIVE --activate(mode)--> ACTIVE
            ^                          ^  <--deactivate()--        |
            |                          +---- reset_fault() ---- FAULT <-- any drive/bus error
            +-------------------- shutdown() (from any state)

  INACTIVE: communication is up, actuals are readable, commands are refused.
  ACTIVE: power stage enabled (CiA 402 OPERATION ENABLED), setpoints accepted.
  FAULT: the drive or the bus reported an error; the error is kept in ``fault`` and was
  delivered to every event listener, and the next ``read()`` raises it once.

Units on this interface are drive units: positions in encoder counts (``_counts``),
velocities in counts per second.  Machine units (mm, deg) and the direction flag live in
the controller's transmission layer, not here.

Errors are never swallowed: a driver raises a :class:`~hobsync.controller.errors.DriveError`
subclass or, from a receive thread, stores it and raises it from the next ``read()``
*and* emits a :class:`DriveEvent`.  A listener callback that raises is itself an error:
the driver re-raises it from the next ``read()`` (python-can/canopen hide such errors;
we do not).
"""

from __future__ import annotations

import enum
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any, Protocol

from hobsync.controller.config.collector import Layout
from hobsync.controller.errors import CommandOwnershipError, DriveError


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"
    FINALIZED = "finalized"


class Mode(enum.Enum):
    """Operating modes, with their CiA 402 0x6060 codes as values."""

    PROFILE_VELOCITY = 3
    HOMING = 6
    CSP = 8  #: cyclic synchronous position (the main mode); 0x60B1 velocity offset as feed-forward
    CSV = 9  #: cyclic synchronous velocity


@dataclass(frozen=True)
class Capabilities:
    modes: frozenset[Mode]
    min_cycle_s: float  #: shortest cycle the drive (and its transport) supports
    velocity_feedforward: bool  #: CSP accepts a velocity feed-forward (0x60B1 mapped)
    position_bits: int = 32  #: width of the drive's position register (wraps modulo 2**bits)
    #: the drive takes :attr:`Setpoint.stop_decel_counts_per_s2` every cycle (CiA 402: 0x6085
    #: mapped in an RPDO), so its own quick stop and fault reaction ramp down at it
    stop_ramp: bool = False
    #: the drive's slowest report repeats every this many cycles (CiA 402: the largest TPDO
    #: transmission type): a job started at the same phase of it sees the same data
    report_cycles: int = 1


@dataclass(frozen=True)
class Actuals:
    """What the drive reported for one cycle."""

    position_counts: int  #: raw drive position, signed, as the drive wraps it (INT32)
    velocity_counts_per_s: int
    state: str  #: CiA 402 state name (``"OPERATION ENABLED"``...) or the Modbus equivalent
    error_code: int  #: 0x603F or the Modbus alarm register; 0 when healthy
    cycle: int  #: the engine cycle these values were latched for
    age_cycles: int = 0  #: cycles since this data was last refreshed (0 = fresh this cycle)
    following_error_counts: int | None = None
    status_bits: int = 0  #: raw statusword (CiA 402) or status register
    #: the drive's digital inputs (CiA 402 0x60FD, UNSIGNED32) when its profile maps them in
    #: a TPDO, latched at the same SYNC as the position; None when not mapped
    digital_inputs: int | None = None


@dataclass(frozen=True)
class Setpoint:
    """One cycle's command.  CSP: position (+ optional velocity feed-forward);
    CSV / profile velocity: velocity only."""

    position_counts: int | None = None
    velocity_counts_per_s: int = 0
    quick_stop: bool = False  #: request the drive's own quick stop (0x605A reaction)
    #: the deceleration of the drive's own quick stop and fault reaction from now on
    #: (CiA 402 0x6085), counts/s^2; None: unchanged.  The controller sets it every cycle so
    #: that the coupled axes, stopping on their own (a fault of the drive, a lost master),
    #: all reach standstill in the same time from their present speeds and so keep the ratio.
    #: Honoured only by drives whose ``Capabilities.stop_ramp`` is True.
    stop_decel_counts_per_s2: int | None = None


class EventKind(enum.Enum):
    STATE = "state"  #: lifecycle or CiA 402 state changed
    EMCY = "emcy"  #: emergency message / alarm register changed
    FAULT = "fault"  #: the drive entered FAULT
    HEARTBEAT_LOST = "heartbeat_lost"
    STALE_DATA = "stale_data"  #: TPDO / read-back age exceeded its limit
    BUS = "bus"  #: bus state (error passive, bus-off, disconnect)
    RETRY = "retry"  #: a transport retry happened (Modbus)
    #: a frame or answer that breaks the protocol but leaves the drive usable: a malformed
    #: EMCY, a frame on one of our own COB-IDs that we did not send (a foreign SYNC, a
    #: second master), a write echo naming another register.  ``error`` is set; the
    #: controller stops the machine, synchronized (the drive can still be commanded).
    PROTOCOL = "protocol"


@dataclass(frozen=True)
class DriveEvent:
    kind: EventKind
    axis: str
    message: str
    code: int | None = None
    cycle: int | None = None
    error: DriveError | None = None


Listener = Callable[[DriveEvent], None]


@dataclass
class _Owner:
    token: object | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)


class Drive(ABC):
    """One axis behind one protocol.  Subclasses implement the ``_on_*`` hooks and
    ``read``/``_write``; this base keeps the lifecycle, the single writer and the events."""

    #: short driver name as registered in the ``hobsync.drivers`` entry-point group
    driver_name: str = "base"

    def __init__(self, axis: str):
        self.axis = axis
        self._state = Lifecycle.UNCONFIGURED
        self._listeners: list[Listener] = []
        self._owner = _Owner()
        self.fault: DriveError | None = None
        self._pending: list[DriveError] = []
        self._pending_lock = threading.Lock()

    # -- lifecycle -------------------------------------------------------------------
    @property
    def state(self) -> Lifecycle:
        return self._state

    @property
    @abstractmethod
    def capabilities(self) -> Capabilities: ...

    def configure(self) -> None:
        """Bring communication up and write/verify the drive configuration.
        May block (setup only).  UNCONFIGURED -> INACTIVE."""
        self._require(Lifecycle.UNCONFIGURED)
        self._on_configure()
        self._set_state(Lifecycle.INACTIVE)

    def activate(self, mode: Mode) -> None:
        """Request ``mode`` and the power stage.  Non-blocking: the state machine is
        advanced from the statusword on every ``read()``; ``is_enabled`` tells when done.
        INACTIVE -> ACTIVE."""
        self._require(Lifecycle.INACTIVE)
        if mode not in self.capabilities.modes:
            raise DriveError(f"mode {mode.name} not supported by {self.driver_name}", axis=self.axis)
        self._on_activate(mode)
        self._set_state(Lifecycle.ACTIVE)

    def deactivate(self) -> None:
        """Disable the power stage (CiA 402: to SWITCHED ON / READY).  ACTIVE -> INACTIVE."""
        if self._state is Lifecycle.ACTIVE:
            self._on_deactivate()
            self._set_state(Lifecycle.INACTIVE)

    def reset_fault(self) -> None:
        """Acknowledge a fault (CiA 402 controlword bit 7).  FAULT -> INACTIVE."""
        self._require(Lifecycle.FAULT)
        self._on_reset_fault()
        self.fault = None
        self._set_state(Lifecycle.INACTIVE)

    def shutdown(self) -> None:
        if self._state is not Lifecycle.FINALIZED:
            try:
                self._on_shutdown()
            finally:
                self._set_state(Lifecycle.FINALIZED)

    @property
    @abstractmethod
    def is_enabled(self) -> bool:
        """True once the drive reports its power stage enabled in the requested mode."""

    # -- cyclic I/O ------------------------------------------------------------------
    @abstractmethod
    def read(self) -> Actuals:
        """The actuals latched for the current cycle.  Never blocks.  Raises a stored
        error (from a receive thread or a failed listener) first."""

    def write(self, setpoint: Setpoint, *, owner: object) -> None:
        """Queue one cycle's setpoint; sent at the bus's ``end_cycle``.  Only in ACTIVE,
        and only by the owner that claimed the axis."""
        if self._owner.token is not owner:
            raise CommandOwnershipError("write from an owner that did not claim this axis", axis=self.axis)
        if self._state is not Lifecycle.ACTIVE:
            raise DriveError(f"setpoint refused in state {self._state.value}", axis=self.axis)
        self._write(setpoint)

    @abstractmethod
    def _write(self, setpoint: Setpoint) -> None: ...

    def claim(self, owner: object) -> None:
        """Claim the command interface.  Each axis command has exactly one writer."""
        with self._owner.lock:
            if self._owner.token is not None and self._owner.token is not owner:
                raise CommandOwnershipError("axis command already claimed", axis=self.axis)
            self._owner.token = owner

    def release(self, owner: object) -> None:
        with self._owner.lock:
            if self._owner.token is owner:
                self._owner.token = None

    # -- events and errors -----------------------------------------------------------
    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def remove_listener(self, listener: Listener) -> None:
        """Stop delivering events to ``listener`` (absent: nothing happens)."""
        if listener in self._listeners:
            self._listeners.remove(listener)

    def emit(self, event: DriveEvent) -> None:
        """Deliver ``event`` to every listener.  A listener that raises is not hidden:
        its exception is stored and re-raised from the next ``read()``."""
        for listener in list(self._listeners):
            try:
                listener(event)
            except Exception as exc:  # surfaced, not swallowed
                err = DriveError(f"event listener {listener!r} failed: {exc!r}", axis=self.axis)
                err.__cause__ = exc
                self.store_error(err)

    def store_error(self, error: DriveError) -> None:
        """Record an error seen outside the caller's thread; ``raise_pending`` raises it."""
        with self._pending_lock:
            self._pending.append(error)

    def enter_fault(self, error: DriveError, cycle: int | None = None) -> None:
        """Move to FAULT, keep the error, tell the listeners, and queue it for ``read``."""
        first = self._state is not Lifecycle.FAULT
        self.fault = error
        self._set_state(Lifecycle.FAULT)
        self.store_error(error)
        if first:
            self.emit(DriveEvent(EventKind.FAULT, self.axis, str(error), error.code, cycle, error))

    def raise_pending(self) -> None:
        with self._pending_lock:
            if not self._pending:
                return
            err = self._pending.pop(0)
        raise err

    # -- hooks -----------------------------------------------------------------------
    @abstractmethod
    def _on_configure(self) -> None: ...

    @abstractmethod
    def _on_activate(self, mode: Mode) -> None: ...

    @abstractmethod
    def _on_deactivate(self) -> None: ...

    @abstractmethod
    def _on_reset_fault(self) -> None: ...

    def _on_shutdown(self) -> None:
        return None

    # -- helpers ---------------------------------------------------------------------
    def _require(self, *states: Lifecycle) -> None:
        if self._state not in states:
            want = " or ".join(s.value for s in states)
            raise DriveError(f"needs state {want}, is {self._state.value}", axis=self.axis)

    def _set_state(self, state: Lifecycle) -> None:
        if state is not self._state:
            self._state = state
            self.emit(DriveEvent(EventKind.STATE, self.axis, f"lifecycle {state.value}"))


class Bus(ABC):
    """One channel shared by some drives, and the owner of its cycle.

    Optional capabilities are declared here with safe defaults, so the controller never
    probes for them: lockstep (an in-process simulator pumped by the engine's thread,
    :meth:`offer_lockstep` / :meth:`enter_lockstep` / :meth:`leave_lockstep`) and
    :meth:`wait_idle` (a bus whose I/O runs in a thread of its own)."""

    def __init__(self, spec: str):
        self.spec = spec
        self.drives: dict[str, Drive] = {}

    @abstractmethod
    def open(self) -> None:
        """Open the channel (python-can bus + canopen Network; Modbus client)."""

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def begin_cycle(self, cycle: int, timeout_s: float) -> None:
        """Make this cycle's actuals readable: wait (at most ``timeout_s``) for the
        TPDOs / read responses answering the previous ``end_cycle``.  Missing data is
        not an exception here; it shows as ``Actuals.age_cycles > 0`` and, past the
        drive's limit, as a STALE_DATA event and a :class:`DriveTimeout`."""

    @abstractmethod
    def end_cycle(self, cycle: int) -> None:
        """Send every queued setpoint, then (CANopen) one SYNC that latches all axes."""

    # -- optional capabilities ---------------------------------------------------------
    def offer_lockstep(self, peer: LockstepPeer) -> bool:
        """Offer lockstep with ``peer`` (an in-process simulator on this channel); True when
        the bus can use it.  The engine then decides (:meth:`enter_lockstep`)."""
        return False

    def enter_lockstep(self, now_s: Callable[[], float]) -> bool:
        """Switch to lockstep on the clock ``now_s`` (s); False when the bus cannot."""
        return False

    def leave_lockstep(self) -> None:
        """Back to receive threads and the wall clock (a no-op when not in lockstep)."""
        return None

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s``, wall clock) until the bus's own I/O thread has
        handled everything queued; True when idle.  Buses without one are always idle."""
        return True


class LockstepPeer(Protocol):
    """The other end of a lockstep bus: an in-process simulator on the same channel."""

    def enter_lockstep(self, now_s: Callable[[], float]) -> None:
        """Stop receive threads and wall-clock timers; from now on time is ``now_s()``, s."""
        ...

    def leave_lockstep(self) -> None:
        """Back to receive threads and the wall clock."""
        ...

    def pump(self) -> None:
        """Process every frame received so far and everything due at ``now_s()``."""
        ...


@dataclass(frozen=True)
class DriveSpec:
    """What a machine profile says about one axis's drive, already validated."""

    axis: str  #: machine axis letter: B, C, X, Y, Z or A
    address: int  #: CANopen node id, or Modbus device (unit) id
    profile_path: str  #: path of the drive profile TOML (profiles/drives/NAME.toml)
    cycle_s: float  #: the engine period; CiA 402: SYNC period 0x1006 and 0x60C2
    options: dict[str, object] = field(default_factory=dict)  #: driver-specific keys


@dataclass(frozen=True)
class SimAxis:
    """One simulated drive of an embedded simulator, in the neutral terms of a machine
    profile (the simulator builds its drive model from these; nothing here is protocol
    specific)."""

    axis: str  #: machine axis letter
    address: int  #: node id / device id on the simulated bus
    profile_path: str  #: the axis's drive profile (EDS, register map)
    preset: str  #: drive-model preset: ``hob_spindle``, ``table`` or ``linear``
    counts_per_rev: int  #: encoder counts per motor revolution
    velocity_limit_rad_s: float  #: motor speed limit
    quick_stop_decel_rad_s2: float  #: the drive's own quick-stop / fault-reaction ramp (0x6085)
    overrides: dict[str, Any] = field(default_factory=dict)  #: drive-model field changes (tests)
    present: bool = True  #: False: no node answers at this address (a drive that never boots)
    #: a rotary axis's reference mark: once per axis revolution, in encoder counts (0: linear,
    #: one home switch)
    home_index_period_counts: int = 0


class EmbeddedSimulator(ABC):
    """Drive simulators started in this process for a bus with ``simulate = true``.
    Made by the driver's :attr:`DriverFactory.simulator` factory."""

    #: the bus spec the master connects to (a per-run ``virtual`` channel, a loopback port)
    spec: str
    #: axis letter -> the simulated node (fault injection, load torque), for tests and benches
    nodes: dict[str, Any]

    @abstractmethod
    def start(self) -> None: ...

    @abstractmethod
    def stop(self) -> None: ...

    def check(self) -> None:
        """Raise an error the simulator met in its own code (a protocol library would only
        log it): the simulated machine is broken and the run must say so."""
        return None

    def after_cycle(self, period_s: float) -> None:
        """Called after every cycle on a simulated clock: move the simulator's own clock
        (one that is not stepped by SYNC) by one period."""
        return None

    @property
    def lockstep_peer(self) -> LockstepPeer | None:
        """The peer a bus on the same channel can pump in lockstep, or None."""
        return None

    def drive_options(self, lockstep: bool) -> dict[str, object]:
        """``DriveSpec.options`` the master's drives need against this simulator (e.g. looser
        wall-clock heartbeat timeouts when not in lockstep)."""
        return {}

    #: the :attr:`Fault.kind` values :meth:`inject` understands
    fault_kinds: frozenset[str] = frozenset()

    def inject(self, fault: Fault) -> None:
        """Inject ``fault`` now (a bench operator rehearsing faults, a test).  Raises
        ValueError for a kind not in :attr:`fault_kinds` or an address with no node."""
        raise ValueError(f"this simulator injects no faults (asked for {fault.kind!r})")


#: every kind of :class:`Fault` (``hobsync run --fault``); a simulator offers a subset
FAULT_KINDS: tuple[str, ...] = (
    "drive-fault",  #: params: code (int); the drive faults with this error code (EMCY)
    "heartbeat-stop",  #: the node stops its heartbeat
    "bus-off",  #: the node goes bus-off (silent), then recovers after params["ms"] (default 300)
    "nmt",  #: params: command = stop | preop | reset | reset-comm: a foreign NMT command
    "emcy-garbage",  #: a malformed (3-byte) EMCY from the node
    "short-pdo",  #: params: pdo = rpdo1 | rpdo2 | tpdo1 | tpdo2: a 4-byte frame on its COB-ID
    "foreign-sync",  #: SYNC frames from a second master (params: count, default 3)
    "drop-frames",  #: params: count: the node drops that many of its frames (PDOs / answers)
)


@dataclass(frozen=True)
class Fault:
    """One fault to inject into an embedded simulator.  ``nodes``: the node / device
    addresses it applies to (several at once for a double fault); empty with
    ``all_nodes`` for every node, empty otherwise for faults of the bus itself
    (``foreign-sync``)."""

    kind: str
    nodes: tuple[int, ...] = ()
    all_nodes: bool = False
    params: dict[str, Any] = field(default_factory=dict)


SimulatorFactory = Callable[[str, list[SimAxis], str], EmbeddedSimulator]
"""``factory(profile_spec, axes, run_id) -> EmbeddedSimulator``: ``profile_spec`` is the
bus spec of the machine profile, ``run_id`` a string unique to this run in this process
(for ``virtual`` channel names)."""


class DriverFactory(ABC):
    """What a ``hobsync.drivers`` entry point provides: the whole protocol behind one name,
    so a third-party protocol needs no edit in the controller (python-can's backends).

    Everything is a class method; nothing is imported from a protocol library until
    :meth:`create_bus` or :meth:`create_drive` is called (the registry imports the module
    that holds the class only when a profile names the driver)."""

    #: driver name, as registered in the entry-point group
    name: str = ""
    #: ``"module:callable"`` of the embedded-simulator factory (:data:`SimulatorFactory`),
    #: or "" when the protocol has none; imported only when a bus asks for simulation
    simulator: str = ""

    @classmethod
    @abstractmethod
    def create_bus(cls, spec: str, options: dict[str, object]) -> Bus:
        """A (not yet opened) bus for ``spec``, e.g. ``virtual:NAME`` or ``tcp:127.0.0.1:5020``."""

    @classmethod
    @abstractmethod
    def create_drive(cls, drive: DriveSpec, bus: Bus) -> Drive:
        """An UNCONFIGURED drive on ``bus`` (registered in ``bus.drives``)."""

    @classmethod
    def bus_options(cls, bitrate_bps: int) -> dict[str, object]:
        """The :meth:`create_bus` options of a machine profile's bus table (a CAN bus takes
        its bitrate; others ignore it)."""
        return {}

    @classmethod
    @abstractmethod
    def load_profile(cls, path: str) -> DriveProfile:
        """Read and fully validate a drive profile of this protocol.

        :raises ProfileError: every problem (file, ``table.key``, rule)."""

    @classmethod
    def profile_layout(cls) -> Layout | None:
        """The declared keys and tables of this protocol's drive profile, which its
        :meth:`load_profile` validates and the JSON Schema of ``hobsync schema`` is
        generated from (:mod:`hobsync.controller.config.schema`); None when not declared.
        Pure data: importing it imports no protocol library."""
        return None

    @classmethod
    @abstractmethod
    def bus_spec_problem(cls, spec: str) -> str | None:
        """Why ``spec`` is not a bus spec of this protocol (checked before any traffic),
        or None."""

    @classmethod
    @abstractmethod
    def address_problem(cls, address: int) -> str | None:
        """Why ``address`` is not a node / device address of this protocol, or None."""


class DriveProfile(Protocol):
    """What every protocol's validated drive profile tells the controller."""

    @property
    def path(self) -> str: ...

    @property
    def protocol(self) -> str:
        """The driver name (``cia402``, ``modbus``) of the ``protocol`` key."""
        ...

    @property
    def modes(self) -> Collection[Mode]: ...

    @property
    def min_cycle_s(self) -> float:
        """Shortest cycle the drive (and its transport) supports, s."""
        ...
