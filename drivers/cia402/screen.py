"""What the master's receive path does with a frame before canopen sees it.

In CANopen every COB-ID has exactly one producer.  So a frame that arrives on a COB-ID the
master produces itself (NMT 0x000, SYNC 0x080, its heartbeat, the RPDOs and SDO requests
of its drives) is either its own echo or a frame of someone else:

* an **echo**: ``udp_multicast`` hands every frame back to its sender (the only python-can
  interface here that does, :data:`ECHOING_INTERFACES`; python-can marks the frames it
  hands back on purpose with ``is_rx = False``).  :class:`EchoLog` keeps, per COB-ID, the
  payloads sent in the last :data:`ECHO_WINDOW_S` (bounded); a received frame that matches
  one of them (same payload, received within the window after it was sent) is that echo
  and uses the entry up, so a second, foreign copy is not taken for it;
* anything else is **foreign**: a SYNC we did not send is a second master on the bus, an
  NMT command we did not send is someone commanding our nodes, any other frame is a
  frame on our COB-ID that we did not send.  :class:`FrameScreen` drops it (canopen never
  sees it) and reports it; :class:`~hobsync.drivers.cia402.bus.Cia402Bus` turns each kind
  into one PROTOCOL event per cycle on every drive of the bus.

Frames the drives produce are checked for their CiA 301 length (EMCY 8 bytes, heartbeat
1, SDO answers 8, each TPDO the bytes its mapping needs): a malformed one is dropped and
reported to its drive (a PROTOCOL event; a short TPDO then shows as missing data to the
age monitor), never raised in the receive thread.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Protocol

import can

from . import objects as o
from .profile import Cia402Profile
from .transport import DROP, ECHO, PASS

#: python-can interfaces that hand every frame back to its sender
ECHOING_INTERFACES = frozenset({"udp_multicast"})
ECHO_WINDOW_S = 0.05  #: an echo arrives within this time of its frame (receive timestamps)
ECHO_LOG_MAX = 256  #: frames kept per COB-ID: bounds memory when echoes stop coming
ECHO_CLOCK_SLACK_S = 0.005  #: receive timestamps may be this much coarser than time.time()
PROTOCOL_KINDS_MAX = 32  #: distinct protocol problems kept per cycle (bounded memory)


def hexdump(data: bytes) -> str:
    return data.hex(" ") if data else "(no data)"


class EchoLog:
    """The payloads a bus sent, per COB-ID, for telling its echoes from foreign frames.
    Thread-safe (the engine thread sends, the receive thread asks)."""

    def __init__(self, echoes: bool, window_s: float = ECHO_WINDOW_S, maxlen: int = ECHO_LOG_MAX):
        self.echoes = echoes  #: the interface echoes: keep what is sent
        self.window_s = window_s
        self._sent: dict[int, deque[tuple[float, bytes]]] = {}
        self._maxlen = maxlen
        self._lock = threading.Lock()

    def sent(self, cob_id: int, data: bytes) -> None:
        """Note a frame about to be sent (call it before the send: the echo may be quicker)."""
        if not self.echoes:
            return
        with self._lock:
            q = self._sent.get(cob_id)
            if q is None:
                q = self._sent[cob_id] = deque(maxlen=self._maxlen)
            q.append((time.time(), bytes(data)))

    def is_echo(self, msg: can.Message) -> bool:
        """True when ``msg`` is the echo of a frame we sent (its log entry is used up)."""
        if not msg.is_rx:
            return True  # python-can hands our own frame back to us (receive_own_messages)
        if not self.echoes:
            return False
        received = msg.timestamp or time.time()
        data = bytes(msg.data)
        with self._lock:
            q = self._sent.get(msg.arbitration_id)
            if not q:
                return False
            while q and q[0][0] < received - self.window_s:
                q.popleft()  # too old to be echoed now, or ever
            for i, (sent, payload) in enumerate(q):
                if payload == data and sent <= received + ECHO_CLOCK_SLACK_S:
                    del q[i]
                    return True
        return False


class ScreenedDrive(Protocol):
    """What the screen needs of a drive on its bus
    (:class:`~hobsync.drivers.cia402.drive.Cia402Drive`)."""

    axis: str
    node_id: int
    profile: Cia402Profile

    def note_protocol_locked(self, key: str, text: str) -> None: ...
    def note_nmt_locked(self, text: str) -> None: ...


class FrameScreen:
    """The master bus's screen (see the module docstring).  Called in the receive thread
    (or the engine's thread in lockstep) with ``cond`` free; reports under ``cond``."""

    def __init__(self, cond: threading.Condition, echo: EchoLog, master_node_id: int):
        self.cond = cond
        self.echo = echo
        #: our own COB-IDs -> what they carry (for messages)
        self.own: dict[int, str] = {
            o.COB_NMT: "NMT",
            o.COB_SYNC: "SYNC",
            o.COB_HEARTBEAT + master_node_id: "the master's heartbeat",
        }
        #: COB-IDs our drives produce -> (drive, what, the exact length, or the least for a TPDO)
        self.produced: dict[int, tuple[ScreenedDrive, str, int]] = {}
        self.drives: list[ScreenedDrive] = []
        #: bus-level problems of this cycle: kind -> (text, frames seen)
        self.pending: dict[str, tuple[str, int]] = {}
        self.foreign_frames = 0  #: foreign frames seen so far (all kinds)

    def register(self, d: ScreenedDrive) -> None:
        """The COB-IDs of drive ``d``: the ones the master produces for it, the ones it produces."""
        n = d.node_id
        self.drives.append(d)
        self.own[o.COB_SDO_RX + n] = f"SDO requests to node {n}"
        for p in d.profile.rpdos:
            self.own[o.rpdo_cob_id(p.number, n)] = f"RPDO{p.number} of node {n}"
        self.produced[o.COB_EMCY + n] = (d, "EMCY", o.EMCY_FRAME_BYTES)
        self.produced[o.COB_HEARTBEAT + n] = (d, "heartbeat", o.HEARTBEAT_FRAME_BYTES)
        self.produced[o.COB_SDO_TX + n] = (d, "SDO answer", o.SDO_FRAME_BYTES)
        for p in d.profile.tpdos:
            self.produced[o.tpdo_cob_id(p.number, n)] = (d, f"TPDO{p.number}", p.payload_bytes)

    def is_own(self, cob_id: int) -> bool:
        return cob_id in self.own

    def __call__(self, msg: can.Message) -> str:
        cob = msg.arbitration_id
        if cob in self.own:
            if self.echo.is_echo(msg):
                return ECHO
            self._foreign(cob, bytes(msg.data))
            return DROP
        hit = self.produced.get(cob)
        if hit is None:
            return PASS
        d, what, need = hit
        n = len(msg.data)
        if n == need:
            return PASS
        data = hexdump(bytes(msg.data))
        if what == "EMCY":
            text = f"malformed EMCY from node {d.node_id}: {data} ({n} bytes, CiA 301: {need})"
        elif what.startswith("TPDO"):
            text = f"{what} from node {d.node_id} has {n} bytes, its mapping {need}: {data} (frame ignored)"
        else:
            text = f"malformed {what} from node {d.node_id}: {data} ({n} bytes, CiA 301: {need})"
        with self.cond:
            d.note_protocol_locked(f"{what}-length", text)
        return DROP

    def _foreign(self, cob: int, data: bytes) -> None:
        targets: list[ScreenedDrive] = []
        if cob == o.COB_SYNC:
            kind, text = "sync", f"foreign SYNC: a second master on the bus (data {hexdump(data)})"
        elif cob == o.COB_NMT:
            kind, text, targets = "nmt", *self._nmt_text(data)
        else:
            kind = f"cob-{cob}"
            text = f"frame on our COB-ID 0x{cob:03X} ({self.own[cob]}) that we did not send: {hexdump(data)}"
        with self.cond:
            self.foreign_frames += 1
            for d in targets:
                d.note_nmt_locked(text)
            seen = self.pending.get(kind)
            if seen is not None:
                self.pending[kind] = (seen[0], seen[1] + 1)
            elif len(self.pending) < PROTOCOL_KINDS_MAX:
                self.pending[kind] = (text, 1)

    def _nmt_text(self, data: bytes) -> tuple[str, list[ScreenedDrive]]:
        if len(data) != o.NMT_FRAME_BYTES:
            return f"malformed NMT frame that we did not send: {hexdump(data)}", []
        cmd, node = data[0], data[1]
        name = o.NMT_COMMAND_NAMES.get(cmd, f"0x{cmd:02X} (not a CiA 301 command)")
        to = "all nodes" if node == o.NMT_ALL_NODES else f"node {node}"
        targets = [d for d in self.drives if node in (o.NMT_ALL_NODES, d.node_id)]
        return f"foreign NMT command '{name}' to {to}: someone else commands our nodes", targets

    def take_pending(self) -> list[str]:
        """(cond held) This cycle's bus-level problems, one text per kind."""
        out = [text if n == 1 else f"{text} ({n} frames)" for text, n in self.pending.values()]
        self.pending = {}
        return out
