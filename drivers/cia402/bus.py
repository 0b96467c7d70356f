"""One CAN channel of CiA 402 drives: the canopen ``Network`` and the SYNC cycle.

**Bus** (:class:`Cia402Bus`): a spec string ``INTERFACE:CHANNEL`` for python-can, e.g.
``virtual:axes``, ``socketcan:can0``, ``pcan:PCAN_USBBUS1``, ``udp_multicast:239.74.163.2``
(the channel may itself contain colons, e.g. an IPv6 group).  Options: ``bitrate`` (bit/s),
``master_node_id`` (1..127, default 127: the node id of the master's own heartbeat,
COB-ID 0x700 + id).  The bus owns the canopen ``Network`` and the cycle::

    begin_cycle(k, timeout_s)   wait (bounded) until every drive's synchronous TPDOs
                                answering the last SYNC have arrived (a TPDO with
                                transmission type N > 1 only in the cycles it is due),
                                then, per drive: EMCY queue, heartbeat and TPDO-age
                                monitors, state machine
    read() / write()            per drive, never blocking
    end_cycle(k)                every drive's RPDOs (``send = "on_change"`` ones only when
                                due), then ONE SYNC (latches all axes), then the master
                                heartbeat when it is due

canopen's threaded ``sync.start`` and periodic RPDO tasks are not used: the engine's cycle
is the only clock.

**Lockstep** (in-process simulation only): a bus on the ``virtual`` interface accepts a
:class:`~hobsync.drivers.base.LockstepPeer` (:meth:`Cia402Bus.offer_lockstep`, e.g. a
:class:`~hobsync.simulators.cia402.Cia402Simulator` on the same channel) and can then be
switched by the engine into lockstep (:meth:`Cia402Bus.enter_lockstep`, simulated clock
only).  Then no receive thread runs: ``end_cycle`` sends RPDOs + SYNC and lets the peer
process what it received (it steps its drives and sends their TPDOs); ``begin_cycle`` lets
the peer catch up on time-driven work, then drains this bus's own python-can queue and
dispatches every frame through the same listener and canopen ``Network.notify`` the
receive thread would use, and never waits.  Every frame still crosses the python-can
``virtual`` bus and the canopen PDO/SDO/NMT/EMCY code; only the thread that calls ``recv``
changes.  Heartbeat production and supervision then run on the engine's clock
(``now_s``), not on the wall clock.  Blocking SDO (so
:meth:`~hobsync.drivers.cia402.drive.Cia402Drive.configure`) needs the receive thread:
:meth:`Cia402Bus.leave_lockstep` first.

**Screen** (:mod:`hobsync.drivers.cia402.screen`): every received frame is screened before
canopen sees it.  On a COB-ID the bus produces itself it is either our own echo
(``udp_multicast`` echoes; matched against the payloads sent in the last 50 ms) and
dropped, or a foreign frame (a second master's SYNC, someone's NMT command, a frame on an
RPDO / SDO-request / heartbeat COB-ID of ours): dropped, and one PROTOCOL event per kind
and cycle on every drive of the bus.  A malformed frame of a drive (EMCY, heartbeat, SDO
answer, TPDO of the wrong length) is dropped and a PROTOCOL event of that drive.  Nothing
here raises in the receive thread.

Bus errors: python-can error frames (bus-off -> BusError for every drive; error passive ->
BUS event), receive errors and send errors -> BusError.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import can
import canopen

from hobsync.controller.errors import BusError, DriveConfigError, DriveError
from hobsync.drivers.base import Bus, Drive, LockstepPeer

from . import objects as o
from .busspec import parse_bus_spec
from .profile import Cia402Profile
from .screen import ECHOING_INTERFACES, EchoLog, FrameScreen
from .transport import (
    NOTIFIER_POLL_S,
    CobIdFilterListener,
    decode_error_frame,
    drain,
    pause_notifier,
    resume_notifier,
)

TIMEOUT_BEGIN_CYCLE_DEFAULT_S = 0.05  #: used when begin_cycle gets timeout_s <= 0
MASTER_NODE_ID_DEFAULT = 127
BUS_EVENTS_MAX = 100  #: receive errors kept per cycle: a failing receive loop must not grow memory


class BusDrive(Protocol):
    """What :class:`Cia402Bus` needs of the drives registered on it
    (:class:`~hobsync.drivers.cia402.drive.Cia402Drive`)."""

    axis: str
    node_id: int
    node: canopen.RemoteNode
    profile: Cia402Profile
    configured: bool

    def store_error(self, err: DriveError) -> None: ...
    def enter_fault(self, err: DriveError, cycle: int | None = None) -> None: ...
    def fresh_locked(self) -> bool: ...
    def on_bus_event(self, text: str, fatal: bool, cause: BaseException | None, cycle: int) -> None: ...
    def on_protocol(self, text: str, cycle: int) -> None: ...
    def note_protocol_locked(self, key: str, text: str) -> None: ...
    def note_nmt_locked(self, text: str) -> None: ...
    def cycle_update(self, cycle: int) -> None: ...
    def transmit_rpdos(self) -> None: ...
    def restart_heartbeat_clock(self, now: float) -> None: ...


class _MasterNetwork(canopen.Network):
    """canopen ``Network`` that notes every frame it sends in the bus's :class:`EchoLog`
    (RPDOs, SYNC, NMT, SDO requests and the heartbeat all go through ``send_message``)."""

    def __init__(self, echo: EchoLog):
        super().__init__()
        self.echo = echo

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self.echo.sent(can_id, bytes(data))
        super().send_message(can_id, data, remote)


class Cia402Bus(Bus):
    """One CAN channel, its canopen ``Network`` and the SYNC cycle.  See the module docstring."""

    def __init__(self, spec: str, options: dict[str, object] | None = None):
        super().__init__(spec)
        self.interface, self.channel = parse_bus_spec(spec)
        opts = dict(options or {})
        self.bitrate = opts.pop("bitrate", None)
        master = opts.pop("master_node_id", MASTER_NODE_ID_DEFAULT)
        if opts:
            raise DriveConfigError(
                f"bus {spec!r}: unknown options {sorted(opts)} (known: bitrate, master_node_id)"
            )
        if not isinstance(master, int) or not 1 <= master <= o.NODE_ID_MASK:
            raise DriveConfigError(f"bus {spec!r}: master_node_id must be 1..127, is {master!r}")
        if self.bitrate is not None and (not isinstance(self.bitrate, int) or self.bitrate <= 0):
            raise DriveConfigError(
                f"bus {spec!r}: bitrate must be a positive integer (bit/s), is {self.bitrate!r}"
            )
        self.master_node_id: int = master
        self.cond = threading.Condition()  #: guards receive-thread state of all drives
        echo = EchoLog(echoes=self.interface in ECHOING_INTERFACES)
        self.screen = FrameScreen(self.cond, echo, master)
        self.network = _MasterNetwork(echo)
        self.network.NOTIFIER_CYCLE = NOTIFIER_POLL_S  # receive-thread poll: bounds the time close() takes
        self.listener = CobIdFilterListener(
            self.network, self.screen, self._on_exception, self._on_error_frame
        )
        self.network.listeners = [self.listener]
        self.is_open = False
        self.sync_seq = 0  #: SYNCs sent so far
        self._bus_events: list[tuple[str, bool, BaseException | None]] = []
        self._last_heartbeat_s = -math.inf
        self._cia_drives: list[BusDrive] = []
        self._peer: LockstepPeer | None = None
        self.lockstep = False  #: True while the engine's thread pumps this bus (no receive thread)
        #: time of the heartbeat producer and consumer, s: monotonic, or the engine's clock in lockstep
        self.now_s: Callable[[], float] = time.monotonic

    # -- open / close ------------------------------------------------------------------
    def open(self) -> None:
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        try:
            bus = can.Bus(**kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise BusError(f"cannot open CAN bus {self.spec!r}: {exc}") from exc
        self.network.bus = bus
        self.network.connect()
        self.is_open = True

    def close(self) -> None:
        if not self.is_open:
            return
        self.is_open = False
        if self.lockstep:
            self.lockstep = False
            self.now_s = time.monotonic
            if self._peer is not None:
                self._peer.leave_lockstep()
        try:
            self.network.disconnect()
        except Exception as exc:  # the receive thread's stored error, re-raised by canopen
            raise BusError(f"closing CAN bus {self.spec!r}: {exc}") from exc

    # -- lockstep ----------------------------------------------------------------------
    def offer_lockstep(self, peer: LockstepPeer) -> bool:
        """Offer lockstep with ``peer`` (an in-process simulator on this ``virtual`` channel);
        the engine decides whether to use it (:meth:`enter_lockstep`).  False (and nothing
        offered) on any other interface: only ``virtual`` is in-process."""
        if self.lockstep:
            raise DriveError(f"bus {self.spec!r}: cannot change the lockstep peer while in lockstep")
        if self.interface != "virtual":
            return False
        self._peer = peer
        return True

    @property
    def lockstep_capable(self) -> bool:
        return self._peer is not None

    def enter_lockstep(self, now_s: Callable[[], float]) -> bool:
        """Switch to lockstep on the clock ``now_s`` (s) when a peer was offered; returns
        whether lockstep is on.  Heartbeat ages measured so far restart at ``now_s()``
        (the time base changes: at most one timeout of grace, once)."""
        if self._peer is None or not self.is_open:
            return False
        if self.lockstep:
            return True
        pause_notifier(self.network)
        self._peer.enter_lockstep(now_s)
        self._switch_time_base(now_s)
        self.lockstep = True
        return True

    def leave_lockstep(self) -> None:
        """Back to the receive thread and the wall clock (a no-op when not in lockstep)."""
        if not self.lockstep:
            return
        self.lockstep = False
        assert self._peer is not None
        self._peer.leave_lockstep()
        self._switch_time_base(time.monotonic)
        resume_notifier(self.network)

    def _switch_time_base(self, now_s: Callable[[], float]) -> None:
        now = now_s()
        with self.cond:
            self.now_s = now_s
            self._last_heartbeat_s = -math.inf  # the next end_cycle sends the master heartbeat
            for d in self._cia_drives:
                d.restart_heartbeat_clock(now)

    def pump(self) -> None:
        """Lockstep: the peer first (frames sent to it, its timers), then every frame
        waiting for this bus, dispatched on this thread."""
        assert self._peer is not None
        self._peer.pump()
        drain(self.network, self.listener)

    # -- receive-thread side -----------------------------------------------------------
    def _drive_for(self, cob_id: int | None) -> BusDrive | None:
        if cob_id is None:
            return None
        for d in self._cia_drives:
            if d.node_id == cob_id & o.NODE_ID_MASK:
                return d
        return None

    def _on_exception(self, exc: BaseException, cob_id: int | None) -> None:
        where = f"COB-ID 0x{cob_id:03X}" if cob_id is not None else "the CAN receive thread"
        drive = self._drive_for(cob_id)
        if isinstance(exc, can.CanError) or cob_id is None:
            with self.cond:
                if len(self._bus_events) < BUS_EVENTS_MAX:
                    self._bus_events.append((f"receive error on {self.spec!r}: {exc!r}", True, exc))
                self.cond.notify_all()
            return
        err = DriveError(f"receive callback for {where} failed: {exc!r}", axis=drive.axis if drive else None)
        err.__cause__ = exc
        for d in [drive] if drive else self._cia_drives:
            d.store_error(err)

    def _on_error_frame(self, msg: can.Message) -> None:
        text, fatal = decode_error_frame(msg)
        with self.cond:
            self._bus_events.append((text, fatal, None))
            self.cond.notify_all()

    # -- cycle -------------------------------------------------------------------------
    def begin_cycle(self, cycle: int, timeout_s: float) -> None:
        """Wait at most ``timeout_s`` for the TPDOs answering the last SYNC, then update
        every drive (monitors, state machine, actuals).  Never raises for missing data."""
        if self.lockstep:  # everything answering the last SYNC is in the queue: no waiting
            self.pump()
            with self.cond:
                events, self._bus_events = self._bus_events, []
                protocol = self.screen.take_pending()
        else:
            timeout = timeout_s if timeout_s > 0 else TIMEOUT_BEGIN_CYCLE_DEFAULT_S
            deadline = time.monotonic() + timeout
            with self.cond:
                while not all(d.fresh_locked() for d in self._cia_drives):
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        break
                    self.cond.wait(remaining)
                events, self._bus_events = self._bus_events, []
                protocol = self.screen.take_pending()
        for text, fatal, cause in events:
            for d in self._cia_drives:
                d.on_bus_event(text, fatal, cause, cycle)
        for text in protocol:
            for d in self._cia_drives:
                d.on_protocol(text, cycle)
        for d in self._cia_drives:
            d.cycle_update(cycle)

    def end_cycle(self, cycle: int) -> None:
        """Send every drive's RPDOs, then one SYNC, then the master heartbeat when due.

        :raises BusError: a frame could not be sent (every drive on the bus faults too).
        """
        if not self.is_open:
            raise BusError(f"bus {self.spec!r} is not open")
        try:
            for d in self._cia_drives:
                d.transmit_rpdos()
            with self.cond:
                self.sync_seq += 1
            self.network.sync.transmit()
            self._heartbeat_if_due()
            if self.lockstep:
                assert self._peer is not None
                self._peer.pump()  # the drives latch, step and answer with their TPDOs
        except (can.CanError, OSError) as exc:
            err = BusError(f"send on {self.spec!r} failed: {exc}")
            err.__cause__ = exc
            for d in self._cia_drives:
                d.enter_fault(err, cycle)
            raise err from exc

    def _heartbeat_if_due(self) -> None:
        periods = [d.profile.master_producer_ms for d in self._cia_drives if d.configured]
        if not periods:
            return
        now = self.now_s()
        if now - self._last_heartbeat_s >= min(periods) / 1000.0:
            self._last_heartbeat_s = now
            self.send_heartbeat()

    def send_heartbeat(self) -> None:
        """Send the master's heartbeat (COB-ID 0x700 + master_node_id, state OPERATIONAL)."""
        self.network.send_message(o.COB_HEARTBEAT + self.master_node_id, bytes([o.NMT_OPERATIONAL]))

    # -- registration ------------------------------------------------------------------
    def register(self, drive: BusDrive) -> None:
        """Put ``drive`` on this bus (its constructor does): unique axis and node id, its
        own COB-IDs, its canopen node on the network."""
        if drive.axis in self.drives:
            raise DriveConfigError(f"axis {drive.axis} is already on bus {self.spec!r}", axis=drive.axis)
        for d in self._cia_drives:
            if d.node_id == drive.node_id:
                raise DriveConfigError(
                    f"node id {drive.node_id} is already used by axis {d.axis} on bus {self.spec!r}",
                    axis=drive.axis,
                )
        if drive.node_id == self.master_node_id:
            raise DriveConfigError(f"node id {drive.node_id} is the master's own node id", axis=drive.axis)
        assert isinstance(drive, Drive)
        self.drives[drive.axis] = drive
        self._cia_drives.append(drive)
        self.screen.register(drive)
        self.network.add_node(drive.node)
