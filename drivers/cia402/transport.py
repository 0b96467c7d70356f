"""python-can / canopen plumbing of the CiA 402 driver, which the simulator shares.

Nothing here knows a drive: the receive-side listener that screens every frame before
canopen sees it (own echoes, malformed and foreign frames) and keeps the exceptions
canopen would log away (:class:`CobIdFilterListener`), draining a
bus on the caller's thread for lockstep (:func:`drain`, :func:`pause_notifier`,
:func:`resume_notifier`), the per-cycle PDO codec (:class:`PdoCodec`), the cached EDS parser
(:func:`import_od`) and SocketCAN error frames (:func:`decode_error_frame`,
:func:`error_frame`).
"""

from __future__ import annotations

import copy
import os
import struct
import threading
from collections.abc import Callable
from typing import Any

import can
import canopen
from canopen.objectdictionary import INTEGER_TYPES, ObjectDictionaryError
from canopen.pdo.base import PdoMap

from hobsync.controller.errors import BusError

NOTIFIER_POLL_S = 0.05  #: python-can Notifier receive timeout [s]; close() waits at most this long


_OD_CACHE: dict[tuple[str, int, int, int], canopen.ObjectDictionary] = {}
_OD_CACHE_LOCK = threading.Lock()


def import_od(path: str, node_id: int) -> canopen.ObjectDictionary:
    """``canopen.import_od(path, node_id)``, parsed once per file version (path, mtime,
    size) and node id; every call returns its own deep copy, so callers never share state."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_mtime_ns, st.st_size, node_id)
    with _OD_CACHE_LOCK:
        od = _OD_CACHE.get(key)
    if od is None:
        od = canopen.import_od(path, node_id)
        with _OD_CACHE_LOCK:
            _OD_CACHE[key] = od
    return copy.deepcopy(od)


def pause_notifier(network: canopen.Network) -> None:
    """Stop the python-can ``Notifier`` (receive thread) of ``network``, waiting for it to
    finish the frame it is dispatching; frames not yet read stay in the bus's queue."""
    notifier = network.notifier
    if notifier is not None:
        notifier.stop(network.NOTIFIER_SHUTDOWN_TIMEOUT)
        exc = notifier.exception
        network.notifier = None
        if exc is not None:
            raise BusError(f"the CAN receive thread had stopped: {exc!r}") from exc


def resume_notifier(network: canopen.Network) -> None:
    """Start a new receive thread for ``network`` (after :func:`pause_notifier`)."""
    if network.notifier is None and network.bus is not None:
        network.notifier = can.Notifier(network.bus, network.listeners, network.NOTIFIER_CYCLE)


def drain(network: canopen.Network, listener: CobIdFilterListener) -> int:
    """Read every frame waiting in ``network.bus`` without blocking and dispatch it through
    ``listener`` exactly as the receive thread would (lockstep).  Receive errors go to
    ``listener.on_error``.  Returns the number of frames read."""
    bus = network.bus
    if bus is None:
        return 0
    recv = bus.recv
    dispatch = listener.on_message_received
    n = 0
    while True:
        try:
            msg = recv(0.0)
        except Exception as exc:  # handed to the listener (stored and raised), not swallowed
            listener.on_error(exc)
            return n
        if msg is None:
            return n
        n += 1
        dispatch(msg)


class PdoCodec:
    """Per-cycle encoding and decoding of one canopen ``PdoMap``'s data.

    Each mapped integer variable that covers whole bytes is packed and unpacked with the
    ``struct`` that canopen's object dictionary entry uses for its data type
    (``ODVariable.STRUCT_TYPES``, the code under ``Variable.raw``), straight into and out of
    ``PdoMap.data``: no ``Variable.raw`` per-call log formatting, no slicing.  A value that
    does not fit raises ValueError, as canopen's ``encode_raw`` does.  Other variables (bit
    fields, shortened lengths, non-integer types) go through ``PdoVariable.raw``.  The
    layout is taken from the map when the codec is built: build a new one after the map
    was (re)read.
    """

    def __init__(self, m: PdoMap):
        self.map = m
        fields: list[tuple[int, Any, Any, int]] = []
        for v in m.map:
            assert v.offset is not None, f"{m.name}: 0x{v.index:04X} has no offset in the map"
            start, bit = divmod(v.offset, 8)
            od = v.od
            packer = od.STRUCT_TYPES.get(od.data_type) if od.data_type in INTEGER_TYPES else None
            whole = (
                bit == 0
                and v.length == len(od)
                and isinstance(packer, struct.Struct)
                and packer.size * 8 == v.length
            )
            fields.append((v.index, v, packer if whole else None, start))
        self._fields = tuple(fields)
        self._end = max((f[3] + f[2].size for f in fields if f[2] is not None), default=0)
        #: data bytes the mapping needs (a shorter frame cannot be decoded: CiA 301 0x8210)
        self.bytes_needed = (sum(v.length for v in m.map) + 7) // 8
        self.indices: tuple[int, ...] = tuple(f[0] for f in fields)  #: mapped object indices, in order
        self.objects: tuple[tuple[int, int], ...] = tuple((v.index, v.subindex) for v in m.map)

    def encode(self, values: dict[int, int], default: int = 0) -> None:
        """Write ``values[index]`` (``default`` when absent) of every mapped object into the
        map's data."""
        data = self.map.data
        for index, var, packer, start in self._fields:
            value = values.get(index, default)
            if packer is None:
                var.raw = value
                continue
            try:
                packer.pack_into(data, start, int(value))
            except struct.error as exc:
                raise ValueError(f"0x{index:04X}: value {value!r} does not fit its data type: {exc}") from exc
        self.map.update()

    def decode(self) -> dict[int, int]:
        """index -> integer value of every mapped object, from the map's data (as received).
        A frame too short for the mapping raises canopen's ObjectDictionaryError."""
        data = self.map.data
        if len(data) < self._end:
            raise ObjectDictionaryError(
                f"{self.map.name}: {len(data)} data bytes, the mapping needs {self._end}"
            )
        out: dict[int, int] = {}
        for index, var, packer, start in self._fields:
            out[index] = packer.unpack_from(data, start)[0] if packer is not None else int(var.raw)
        return out


#: :class:`CobIdFilterListener` screen verdicts
PASS = "pass"  #: hand the frame to canopen
ECHO = "echo"  #: our own frame coming back: drop it, count it
DROP = "drop"  #: drop it (the screen has reported why)


class CobIdFilterListener(can.Listener):
    """Feeds frames to a canopen ``Network``, replacing canopen's ``MessageListener``.

    * asks ``screen(msg)`` first: :data:`PASS` hands the frame to canopen, :data:`ECHO`
      drops it as the bus's own echo (counted in ``echoes_dropped``), :data:`DROP` drops
      it silently (a malformed or foreign frame the screen has already reported);
    * passes error frames to ``on_error_frame`` (python-can/SocketCAN error frames);
    * catches every exception the screen or a subscriber callback raises and hands it to
      ``on_exception(exc, cob_id)`` instead of logging it away as canopen would;
    * receive errors of the python-can bus go to ``on_exception(exc, None)``.
    """

    def __init__(
        self,
        network: canopen.Network,
        screen: Callable[[can.Message], str],
        on_exception: Callable[[BaseException, int | None], None],
        on_error_frame: Callable[[can.Message], None] | None = None,
    ):
        self.network = network
        self.screen = screen
        self.on_exception = on_exception
        self.on_error_frame = on_error_frame
        self.echoes_dropped = 0  #: frames dropped as our own echo

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            if self.on_error_frame is not None:
                self.on_error_frame(msg)
            return
        if msg.is_remote_frame:
            return
        try:
            verdict = self.screen(msg)
            if verdict == ECHO:
                self.echoes_dropped += 1
            elif verdict == PASS:
                self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)
        except Exception as exc:  # surfaced through on_exception, not swallowed
            self.on_exception(exc, msg.arbitration_id)

    def on_error(self, exc: Exception) -> None:
        self.on_exception(exc, None)

    def stop(self) -> None:
        return None


# SocketCAN error-frame classes (linux/can/error.h), as python-can passes them.
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20


def decode_error_frame(msg: can.Message) -> tuple[str, bool]:
    """(description, fatal) of a python-can error frame (SocketCAN layout)."""
    cls = msg.arbitration_id
    detail = msg.data[1] if len(msg.data) > 1 else 0
    if cls & CAN_ERR_BUSOFF:
        return "CAN controller is bus-off", True
    if cls & CAN_ERR_CRTL and detail & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
        return "CAN controller is error passive", False
    if cls & CAN_ERR_RESTARTED:
        return "CAN controller restarted after bus-off", False
    return f"CAN error frame (class 0x{cls:03X}, data {bytes(msg.data).hex()})", False


def error_frame(kind: str) -> can.Message:
    """A SocketCAN error frame of ``kind`` (``bus_off`` or ``error_passive``), as a
    controller would report it; :func:`decode_error_frame` reads it back."""
    if kind == "bus_off":
        cls, data = CAN_ERR_BUSOFF, bytes(8)
    elif kind == "error_passive":
        cls = CAN_ERR_CRTL
        data = bytes([0, CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0])
    else:
        raise ValueError(f"error_frame kind must be 'bus_off' or 'error_passive', is {kind!r}")
    return can.Message(is_error_frame=True, arbitration_id=cls, data=data, is_extended_id=False)
