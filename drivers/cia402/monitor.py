"""The master-side monitors of one CiA 402 drive, run once per cycle on what arrived.

* EMCY -> an EMCY event each; a code of severity ``fault``
  (:func:`hobsync.drivers.cia402.emcy.describe`) faults the axis (DriveFault);
* heartbeat consumer (canopen has none): silence longer than ``master_consumer_ms`` ->
  HEARTBEAT_LOST + DriveTimeout; a boot-up or an NMT state other than OPERATIONAL ->
  DriveFault;
* TPDO age: beyond ``tpdo_stale_cycles`` -> STALE_DATA + DriveTimeout; a TPDO with
  transmission type N is aged in units of its own period (stale when older than
  ``tpdo_stale_cycles`` x N cycles), and is silent while the every-SYNC TPDOs are stale
  themselves (already reported).

Each monitor fires once, until its condition clears (or a fault reset, :meth:`Monitors.reset`).
"""

from __future__ import annotations

from typing import Protocol

from hobsync.controller.errors import DriveError, DriveFault, DriveTimeout
from hobsync.drivers.base import DriveEvent, EventKind, Lifecycle

from . import objects as o
from .emcy import describe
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

    def reset(self) -> None:
        """A fault reset: every monitor may fire again."""
        self.hb_lost = False
        self.stale = False
        self.stale_slow.clear()
        self.emcy_fault_code = 0

    def run(self, snap: Snapshot, slow: dict[int, int], cycle: int) -> None:
        """All monitors for one cycle; ``slow``: TPDO number -> transmission type N > 1."""
        self._emcys(snap, cycle)
        self._heartbeat(snap, cycle)
        self._tpdo_age(snap, slow, cycle)

    def _emcys(self, snap: Snapshot, cycle: int) -> None:
        d = self.drive
        for code, _register, _data in snap.emcys:
            info = describe(code)
            d.emit(DriveEvent(EventKind.EMCY, d.axis, f"EMCY {info}", code, cycle))
            if code == o.EMCY_NO_ERROR:
                self.emcy_fault_code = 0
            elif info.severity == "fault":
                self.emcy_fault_code = code
                d.enter_fault(DriveFault(f"EMCY {info}", axis=d.axis, code=code), cycle)

    def _heartbeat(self, snap: Snapshot, cycle: int) -> None:
        d = self.drive
        limit_ms = d.profile.master_consumer_ms
        hb_last, hb_state = snap.hb_last_s, snap.hb_state
        now = d.now_s()
        if hb_last is not None and (now - hb_last) * 1000.0 > limit_ms and not self.hb_lost:
            self.hb_lost = True
            self._timeout_fault(
                EventKind.HEARTBEAT_LOST,
                f"heartbeat of node {d.node_id} lost: silent for {(now - hb_last) * 1000.0:.0f} ms "
                f"(limit {limit_ms} ms)",
                cycle,
            )
        elif hb_state is not None and hb_state != o.NMT_OPERATIONAL and d.state is not Lifecycle.FAULT:
            what = (
                "rebooted (boot-up message)"
                if hb_state == o.NMT_BOOT_UP
                else f"left OPERATIONAL: {o.NMT_NAMES.get(hb_state)}"
            )
            d.enter_fault(DriveFault(f"node {d.node_id} {what}", axis=d.axis), cycle)

    def _tpdo_age(self, snap: Snapshot, slow: dict[int, int], cycle: int) -> None:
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
