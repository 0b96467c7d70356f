"""What the CAN receive thread records for one CiA 402 drive, and when its data is fresh.

A :class:`Receiver` belongs to one :class:`~hobsync.drivers.cia402.drive.Cia402Drive`;
its state is guarded by the bus's condition ``bus.cond`` (the receive thread writes it,
the engine's thread takes a :class:`Snapshot` of it once per cycle).  TPDO arrivals are
stamped with the bus's SYNC count, so "fresh" means "answers the last SYNC":

* a TPDO with transmission type 1 is awaited after every SYNC;
* a TPDO with transmission type N > 1 only in the cycles it is due, by the phase of its
  last arrival (before its first arrival the phase is unknown and nothing is awaited);
  it is aged in units of its own period.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

from canopen.pdo.base import PdoMap

from hobsync.controller.errors import DriveTimeout

from . import objects as o
from .profile import Cia402Profile
from .transport import PdoCodec


class RxBus(Protocol):
    """The parts of :class:`~hobsync.drivers.cia402.bus.Cia402Bus` a receiver reads."""

    cond: threading.Condition
    sync_seq: int

    def now_s(self) -> float: ...


@dataclass(frozen=True)
class Snapshot:
    """What arrived for one cycle (taken in the engine's thread)."""

    values: dict[int, int]  #: object index -> last received value
    age: int  #: cycles since the every-SYNC TPDOs last all answered their SYNC
    slow_ages: dict[int, int]  #: TPDO number (transmission N > 1) -> cycles since it arrived
    emcys: list[tuple[int, int, bytes]]  #: (code, error register, data) since the last cycle
    hb_last_s: float | None  #: time of the drive's last heartbeat (bus clock)
    hb_state: int | None  #: NMT state of the drive's last heartbeat
    booted: bool = False  #: a boot-up message arrived since configure (sticky)
    protocol: tuple[str, ...] = ()  #: malformed frames of this drive since the last cycle
    nmt_note: str | None = None  #: the last foreign NMT command addressed to this node


class Receiver:
    """Receive-thread state of one drive (guarded by ``bus.cond``).  See the module docstring."""

    def __init__(self, bus: RxBus, node_id: int):
        self.bus = bus
        self.node_id = node_id
        self.values: dict[int, int] = {}
        self.seq: dict[int, int] = {}  #: TPDO number -> bus.sync_seq when it last arrived
        self.expected: tuple[int, ...] = ()  #: TPDOs sent every SYNC (transmission 1)
        self.slow: dict[int, int] = {}  #: TPDO number -> transmission type N > 1
        self.slow_base_seq = 0  #: slow TPDOs are aged from here at most (configure, fault reset)
        self.expect_since_seq: int | None = None
        self.last_fresh_seq = 0
        self.hb_last_s: float | None = None
        self.hb_state: int | None = None
        self.hb_event = threading.Event()  #: set on every heartbeat (configure waits on it)
        self.emcy: list[tuple[int, int, bytes]] = []
        self.codecs: dict[int, PdoCodec] = {}  #: id(TPDO map) -> codec
        self.booted = False  #: a boot-up message arrived since expect_heartbeat() (sticky)
        self.protocol: dict[str, str] = {}  #: kind -> text of this cycle's malformed frames
        self.nmt_note: str | None = None

    # -- set-up (engine thread) ------------------------------------------------------------
    def set_tpdos(self, profile: Cia402Profile, maps: list[PdoMap]) -> None:
        """The mapped TPDOs (after the mapping was read back)."""
        self.codecs = {id(m): PdoCodec(m) for m in maps}
        with self.bus.cond:
            self.expected = tuple(p.number for p in profile.tpdos if p.transmission == 1)
            self.slow = {p.number: p.transmission for p in profile.tpdos if p.transmission > 1}

    def expect_heartbeat(self) -> None:
        """Forget heartbeats seen so far (before the producer time is written)."""
        self.hb_event.clear()
        with self.bus.cond:
            self.hb_last_s = None
            self.hb_state = None
            self.booted = False
            self.nmt_note = None

    def start(self) -> None:
        """Await TPDOs from the next SYNC on (the node just went OPERATIONAL)."""
        with self.bus.cond:
            seq = self.bus.sync_seq
            self.expect_since_seq = seq
            self.last_fresh_seq = seq
            self.slow_base_seq = seq

    def reset_fault(self) -> None:
        """A fault reset: EMCYs so far are acknowledged, ages restart now."""
        with self.bus.cond:
            self.emcy.clear()
            self.last_fresh_seq = self.bus.sync_seq
            self.slow_base_seq = self.bus.sync_seq

    def await_operational(self, timeout_s: float, producer_ms: int, axis: str) -> None:
        """Block (configure only) until the node's heartbeat says OPERATIONAL, at most
        ``timeout_s``; a node that never sends one is reported as such."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self.hb_event.wait(remaining):
                with self.bus.cond:
                    seen, state = self.hb_last_s is not None, self.hb_state
                if not seen:
                    raise DriveTimeout(
                        f"node {self.node_id} never sent a heartbeat within {timeout_s} s "
                        f"after 0x1017 was set to {producer_ms} ms",
                        axis=axis,
                    )
                raise DriveTimeout(
                    f"node {self.node_id} did not report OPERATIONAL within {timeout_s} s "
                    f"(heartbeat state {o.NMT_NAMES.get(state or 0, state)})",
                    axis=axis,
                )
            self.hb_event.clear()
            with self.bus.cond:
                if self.hb_state == o.NMT_OPERATIONAL:
                    return

    def restart_heartbeat_clock(self, now: float) -> None:
        """(bus.cond held) The bus's clock changed: a heartbeat seen counts as seen at ``now``."""
        if self.hb_last_s is not None:
            self.hb_last_s = now

    # -- receive thread -----------------------------------------------------------------------
    def on_tpdo(self, m: PdoMap) -> None:
        codec = self.codecs.get(id(m))
        values = codec.decode() if codec is not None else {v.index: int(v.raw) for v in m.map}
        assert m.cob_id is not None  # a mapped, enabled TPDO
        number = o.tpdo_number(m.cob_id, self.node_id)
        with self.bus.cond:
            self.values.update(values)
            self.seq[number] = self.bus.sync_seq
            self.bus.cond.notify_all()

    def on_emcy(self, entry: Any) -> None:
        with self.bus.cond:
            self.emcy.append((int(entry.code), int(entry.register), bytes(entry.data)))

    def on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        state = data[0] & o.NMT_STATE_MASK  # one byte: the bus's screen dropped other lengths
        with self.bus.cond:
            self.hb_last_s = self.bus.now_s()
            self.hb_state = state
            if state == o.NMT_BOOT_UP:
                self.booted = True
        self.hb_event.set()

    def note_protocol_locked(self, key: str, text: str) -> None:
        """(bus.cond held) A malformed frame of this drive (the bus's screen dropped it)."""
        self.protocol.setdefault(key, text)

    def note_nmt_locked(self, text: str) -> None:
        """(bus.cond held) A foreign NMT command addressed to this node."""
        self.nmt_note = text

    # -- freshness ------------------------------------------------------------------------------
    def fresh_locked(self, gone: bool) -> bool:
        """(bus.cond held) True when nothing is awaited for the last SYNC; ``gone``: the
        drive is known to be lost (do not wait for it every cycle)."""
        seq = self.bus.sync_seq
        if self.expect_since_seq is None or seq <= self.expect_since_seq:
            return True
        if gone:
            return True
        if not all(self.seq.get(n, -1) == seq for n in self.expected):
            return False
        return not any(self._slow_due_locked(n, every, seq) for n, every in self.slow.items())

    def _slow_due_locked(self, number: int, every: int, seq: int) -> bool:
        """(bus.cond held) True when TPDO ``number`` (every ``every``-th SYNC) answers SYNC
        ``seq`` by the phase of its last arrival and has not arrived yet.  Before its first
        arrival the phase is unknown and nothing is awaited."""
        last = self.seq.get(number)
        return last is not None and last != seq and (seq - last) % every == 0

    def snapshot(self) -> Snapshot:
        """What arrived for this cycle; the EMCY queue is emptied."""
        with self.bus.cond:
            seq = self.bus.sync_seq
            fresh = self.expected and all(self.seq.get(n, -1) == seq for n in self.expected)
            if fresh or self.expect_since_seq == seq:
                self.last_fresh_seq = seq
            slow_ages = {n: seq - max(self.seq.get(n, -1), self.slow_base_seq) for n in self.slow}
            emcys, self.emcy = self.emcy, []
            protocol, self.protocol = tuple(self.protocol.values()), {}
            return Snapshot(
                dict(self.values),
                seq - self.last_fresh_seq,
                slow_ages,
                emcys,
                self.hb_last_s,
                self.hb_state,
                self.booted,
                protocol,
                self.nmt_note,
            )
