"""The master-side monitors of one CiA 402 drive, run once per cycle on what arrived.

* EMCY -> an EMCY event each; a code of severity ``fault``
  (:func:`hobsync.drivers.cia402.emcy.classify`: a known fault code, or an unknown code
  whose error register shows an error) faults the axis (DriveFault); a protocol-error
  warning (0x82xx: the drive discarded a frame) is also a PROTOCOL event;
* malformed frames of the drive (dropped by the bus's screen) -> PROTOCOL events;
* heartbeat consumer (canopen has none): silence longer than ``master_consumer_ms`` ->
  HEARTBEAT_LOST + DriveTimeout; a boot-up (latched: it is never missed behind the next
  heartbeat) or an NMT state other than OPERATIONAL -> DriveFault naming the node, what
  happened and the foreign NMT command seen for it, if any.  A node that rebooted has
  lost its configuration: :attr:`Monitors.rebooted` stays set until the next
  ``configure()``;
* TPDO age: beyond ``tpdo_stale_cycles`` -> STALE_DATA + DriveTimeout; a TPDO with
  transmission type N is aged in units of its own period (stale when older than
  ``tpdo_stale_cycles`` x N cycles), and is silent while the every-SYNC TPDOs are stale
  themselves or the node is out of NMT OPERATIONAL (already reported).

Each monitor fires once, until its condition clears (or a fault reset, :meth:`Monitors.reset`).
"""

from __future__ import annotations

from typing import Protocol

from hobsync.controller.errors import DriveError, DriveFault, DriveTimeout
from hobsync.drivers.base import DriveEvent, EventKind, Lifecycle

from . import objects as o
from .emcy import FAULT, classify, is_protocol_error
from .profile import Cia402Profile
from .rx import Snapshot


class MonitoredDrive(Protocol):
    """What the monitors need of their drive (:class:`~hobsync.drivers.cia402.drive.Cia402Drive`)."""

    axis: str
    node_id: int
    profile: Cia402Profile

    @property
    def state(self) -> Lifecycle: ...

    def now_s(self) -> float: ...
    def emit(self, event: DriveEvent) -> None: ...
    def enter_fault(self, err: DriveError, cycle: int | None = None) -> None: ...


class Monitors:
    """EMCY, heartbeat and TPDO-age supervision of one drive.  See the module docstring."""

    def __init__(self, drive: MonitoredDrive):
        self.drive = drive
        self.hb_lost = False  #: the heartbeat consumer fired (the drive is known to be gone)
        self.stale = False  #: the every-SYNC TPDOs are stale (reported)
        self.stale_slow: set[int] = set()  #: slower TPDOs reported stale
        self.emcy_fault_code = 0  #: last fault EMCY code (0x603F may come in a slower TPDO)
        self.rebooted = False  #: a boot-up message since configure(): the node's configuration is gone
        self.nmt_state: int | None = None  #: NMT state of the last heartbeat (None: none yet)

    def reset(self) -> None:
        """A fault reset: every monitor may fire again (a reboot stays known)."""
        self.hb_lost = False
        self.stale = False
        self.stale_slow.clear()
        self.emcy_fault_code = 0

    def configured(self) -> None:
        """A (re-)configuration: the node's NMT history starts again."""
        self.reset()
        self.rebooted = False
        self.nmt_state = None

    @property
    def comm_lost(self) -> bool:
        """The node is known to send nothing useful: heartbeat lost, rebooted, or out of
        NMT OPERATIONAL (no PDOs)."""
        left = self.nmt_state is not None and self.nmt_state != o.NMT_OPERATIONAL
        return self.hb_lost or self.rebooted or left

    def not_resettable(self) -> str | None:
        """Why a fault reset cannot help now (the node rebooted or is not OPERATIONAL), or None."""
        n = self.drive.node_id
        if self.rebooted:
            return (
                f"node {n} rebooted (boot-up message) since configure(): its PDO mapping, heartbeat "
                "and options are gone; configure() it again, then reset_fault()"
            )
        if self.nmt_state is not None and self.nmt_state != o.NMT_OPERATIONAL:
            state = o.NMT_NAMES.get(self.nmt_state, f"0x{self.nmt_state:02X}")
            return f"node {n} is in NMT {state}, not OPERATIONAL: configure() it again, then reset_fault()"
        return None

    def run(self, snap: Snapshot, slow: dict[int, int], cycle: int) -> None:
        """All monitors for one cycle; ``slow``: TPDO number -> transmission type N > 1."""
        self._protocol(snap, cycle)
        self._heartbeat(snap, cycle)  # before the EMCYs: a node that left OPERATIONAL says why
        self._emcys(snap, cycle)
        self._tpdo_age(snap, slow, cycle)

    def _protocol(self, snap: Snapshot, cycle: int) -> None:
        d = self.drive
        for text in snap.protocol:
            d.emit(DriveEvent(EventKind.PROTOCOL, d.axis, text, None, cycle, DriveError(text, axis=d.axis)))

    def _emcys(self, snap: Snapshot, cycle: int) -> None:
        d = self.drive
        for code, register, _data in snap.emcys:
            info = classify(code, register)
            d.emit(DriveEvent(EventKind.EMCY, d.axis, f"EMCY {info}", code, cycle))
            if code == o.EMCY_NO_ERROR:
                self.emcy_fault_code = 0
            elif info.severity == FAULT:
                self.emcy_fault_code = code
                if d.state is Lifecycle.FAULT:
                    continue  # already faulted: the EMCY event tells, the error is not queued again
                d.enter_fault(DriveFault(f"EMCY {info} from node {d.node_id}", axis=d.axis, code=code), cycle)
            elif is_protocol_error(code):
                text = f"node {d.node_id} discarded a frame: EMCY {info}"
                err = DriveError(text, axis=d.axis, code=code)
                d.emit(DriveEvent(EventKind.PROTOCOL, d.axis, text, code, cycle, err))

    def _heartbeat(self, snap: Snapshot, cycle: int) -> None:
        d = self.drive
        limit_ms = d.profile.master_consumer_ms
        hb_last, hb_state = snap.hb_last_s, snap.hb_state
        now = d.now_s()
        silent_ms = (now - hb_last) * 1000.0 if hb_last is not None else 0.0
        if silent_ms > limit_ms and not self.hb_lost and not self.rebooted:  # a rebooted node is known lost
            self.hb_lost = True
            self._timeout_fault(
                EventKind.HEARTBEAT_LOST,
                f"heartbeat of node {d.node_id} lost: silent for {silent_ms:.0f} ms (limit {limit_ms} ms)",
                cycle,
            )
        if hb_state is None:
            return
        previous, self.nmt_state = self.nmt_state, hb_state
        after = f" (after the {snap.nmt_note})" if snap.nmt_note else ""
        if snap.booted and not self.rebooted:
            self.rebooted = True
            text = (
                f"node {d.node_id} rebooted (boot-up message{after}): its configuration is gone, "
                "it is not commanded again until configure()"
            )
            self._nmt_fault(text, cycle)
        elif hb_state not in (o.NMT_OPERATIONAL, o.NMT_BOOT_UP, previous) and not self.rebooted:
            state = o.NMT_NAMES.get(hb_state, f"0x{hb_state:02X}")
            self._nmt_fault(f"node {d.node_id} left OPERATIONAL: {state}{after}", cycle)

    def _nmt_fault(self, text: str, cycle: int) -> None:
        d = self.drive
        if d.state is Lifecycle.FAULT:  # already faulted: tell, do not queue the error again
            d.emit(DriveEvent(EventKind.STATE, d.axis, text, None, cycle))
        else:
            d.enter_fault(DriveFault(text, axis=d.axis), cycle)

    def _tpdo_age(self, snap: Snapshot, slow: dict[int, int], cycle: int) -> None:
        if self.rebooted or (self.nmt_state is not None and self.nmt_state != o.NMT_OPERATIONAL):
            return  # no PDOs out of OPERATIONAL: already reported as the node's fault
        node_id = self.drive.node_id
        age, limit = snap.age, self.drive.profile.tpdo_stale_cycles
        if age > limit and not self.stale:
            self.stale = True
            message = f"no TPDO from node {node_id} for {age} cycles (limit {limit})"
            self._timeout_fault(EventKind.STALE_DATA, message, cycle)
        elif age == 0:
            self.stale = False
        for number, slow_age in snap.slow_ages.items():
            every = slow[number]
            slow_limit = limit * every
            if slow_age > slow_limit and number not in self.stale_slow and not self.stale:
                self.stale_slow.add(number)
                self._timeout_fault(
                    EventKind.STALE_DATA,
                    f"no TPDO{number} from node {node_id} for {slow_age} cycles (limit {slow_limit} = "
                    f"{limit} periods of its transmission type {every})",
                    cycle,
                )
            elif slow_age == 0:
                self.stale_slow.discard(number)

    def _timeout_fault(self, kind: EventKind, message: str, cycle: int) -> None:
        """A monitor fired: ``kind`` event with a DriveTimeout, then FAULT."""
        d = self.drive
        err = DriveTimeout(message, axis=d.axis)
        d.emit(DriveEvent(kind, d.axis, str(err), None, cycle, err))
        d.enter_fault(err, cycle)
