"""The Modbus register map for operator panels (``hobsync serve --modbus``): pure data and
the encoding of its values into 16-bit words.  No pymodbus here: the server
(:mod:`.modbus_panel`) and the CSV export (``hobsync panel-map``) share this module.

* **Input registers** (3x, function code 4): the status, read-only, from the controller's
  status snapshot (:meth:`~hobsync.controller.control.controller.MachineController.status`).
* **Holding registers** (4x, function codes 3, 6, 16, 22, 23): the command register, the job
  index, the overrides; the acknowledgement of the last command (read-only); and a read-only
  mirror of the input registers at :data:`MIRROR_BASE` for panels that read only 4x.
* **32-bit values** (``f32``, ``u32``) take two registers; the word order is ``ABCD`` (high
  word first) by default, or ``CDAB``.  Text is ASCII, two characters per register, the
  first in the high byte, NUL-padded and truncated; the word order does not apply to it.

docs/panels.md documents the map; :data:`INPUT` and :data:`HOLDING` are the map itself.
"""

from __future__ import annotations

import csv
import io
import math
import struct
from dataclasses import dataclass
from typing import Any

from hobsync.controller.control.state import State

WORD_ORDERS = ("ABCD", "CDAB")
MIRROR_BASE = 100  #: holding MIRROR_BASE + n mirrors input register n (read-only)

#: state code (input 0) per controller state; 0 is never sent (a panel reading zeros sees no server)
STATE_CODES: dict[State, int] = {s: i for i, s in enumerate(State, start=1)}

#: alarm code (input 1) of the newest alarm's kind (:class:`~hobsync.controller.runtime.monitors.Alarm`)
ALARM_CODES: dict[str, int] = {
    kind: i
    for i, kind in enumerate(
        (
            "sync_retract", "sync_coarse", "following_error", "drive_fault", "drive_event", "data_age",
            "overrun", "stall", "limit", "operator", "timeout", "homing", "phase_sensor", "dry_run",
            "internal", "fault",
        ),
        start=1,
    )
}  # fmt: skip
ALARM_OTHER = 99  #: an alarm whose kind is not in :data:`ALARM_CODES`

#: command code (holding 0) -> the controller command it runs
COMMANDS: dict[int, str] = {
    1: "start",
    2: "hold",
    3: "resume",
    4: "stop",
    5: "reset",
    6: "confirm",
    7: "load",
    8: "home",
    9: "estop",
}
#: what holding "ack_command" shows for a write of the overrides (not a command code)
ACK_OVERRIDE = 10

#: acknowledgement result codes (holding "ack_result")
ACK_NONE = 0  #: nothing handled since the server started
ACK_ACCEPTED = 1  #: the controller took the command (it runs at the next cycle)
ACK_REFUSED = 2  #: illegal in the present state (the controller's CommandRefused; nothing moved)
ACK_BAD_VALUE = 3  #: a value that cannot be right now: no such job, a job that does not validate
ACK_FAILED = 4  #: the controller raised another error (its text in "ack_reason")
ACK_CODES = {
    ACK_NONE: "none",
    ACK_ACCEPTED: "accepted",
    ACK_REFUSED: "refused",
    ACK_BAD_VALUE: "bad value",
    ACK_FAILED: "failed",
}

FLAG_REFERENCED = 1  #: input "flags" bit 0
FLAG_COUPLED = 2  #: input "flags" bit 1

WORDS = {"u16": 1, "i16": 1, "u32": 2, "f32": 2, "ascii32": 16, "ascii64": 32}


@dataclass(frozen=True)
class Register:
    """One value of the map (it may span several registers)."""

    table: str  #: "input" (3x) or "holding" (4x)
    address: int  #: 0-based protocol address of its first word
    name: str
    type: str  #: u16, i16, u32, f32, ascii32 (32 bytes), ascii64 (64 bytes)
    access: str  #: "r" or "rw"
    unit: str
    description: str

    @property
    def words(self) -> int:
        return WORDS[self.type]

    @property
    def end(self) -> int:
        return self.address + self.words


def _in(address: int, name: str, type_: str, unit: str, description: str) -> Register:
    return Register("input", address, name, type_, "r", unit, description)


INPUT: tuple[Register, ...] = (
    _in(0, "state", "u16", "", "state code: 1 idle, 2 homing, 3 ready, 4 running, 5 hold, 6 awaiting, "
        "7 stopping, 8 fault, 9 estop"),
    _in(1, "alarm", "u16", "", "kind of the newest alarm of the snapshot (0: none; docs/panels.md)"),
    _in(2, "progress", "f32", "1", "pass fraction 0..1: the share of the face width the present pass has "
        "cut (status pass_fraction), not the whole job"),
    _in(4, "sync_error_um", "f32", "um", "sync error at the pitch circle (status sync_error_um)"),
    _in(6, "heartbeat", "u32", "count", "+1 per refresh (every 50 ms) that finds a newer snapshot; "
        "stands when the cycle or the server stands"),
    _in(8, "part", "u16", "", "part being cut, 1-based (0: no job)"),
    _in(9, "parts", "u16", "", "parts of the job (0: no job)"),
    _in(10, "cut", "i16", "", "cut index, 0-based (-1: none), as status cut"),
    _in(11, "prompt", "u16", "", "id of the awaiting prompt: p3 -> 3 (0: none)"),
    _in(12, "job", "ascii32", "", "job name (status job), ASCII, NUL-padded, truncated to 32 bytes"),
    _in(28, "feed_override", "f32", "1", "feed override in force"),
    _in(30, "hob_override", "f32", "1", "hob override in force"),
    _in(32, "job_count", "u16", "", "jobs in the list that holding job_index counts (GET /api/jobs)"),
    _in(33, "flags", "u16", "", "bit 0 referenced, bit 1 coupled"),
    _in(34, "time_left_s", "f32", "s", "estimated time left of the job (status time_left_s)"),
)  # fmt: skip
INPUT_WORDS = INPUT[-1].end  #: the input block: 0 .. INPUT_WORDS - 1

HOLDING: tuple[Register, ...] = (
    Register("holding", 0, "command", "u16", "rw", "", "write a command code (1 start, 2 hold, 3 resume, "
             "4 stop, 5 reset, 6 confirm, 7 load job_index, 8 home, 9 estop); reads back 0 once handled"),
    Register("holding", 1, "job_index", "u16", "rw", "", "1-based index into GET /api/jobs (0: none); "
             "command 7 loads it"),
    Register("holding", 2, "feed_override", "f32", "rw", "1", "write: set the feed override; "
             "read: the one in force"),
    Register("holding", 4, "hob_override", "f32", "rw", "1", "write: set the hob override; "
             "read: the one in force"),
    Register("holding", 6, "ack_result", "u16", "r", "", "result of the last handled write: 0 none, "
             "1 accepted, 2 refused, 3 bad value, 4 failed"),
    Register("holding", 7, "ack_seq", "u16", "r", "", "+1 (mod 65536) per handled command or override write"),
    Register("holding", 8, "ack_command", "u16", "r", "", "the command code acknowledged (10: an override)"),
    Register("holding", 9, "ack_reason", "ascii64", "r", "", "why it was refused (the controller's "
             "reason), ASCII, NUL-padded, truncated to 64 bytes; empty when accepted"),
    *(
        Register("holding", MIRROR_BASE + r.address, f"mirror_{r.name}", r.type, "r", r.unit,
                 f"mirror of input {r.address}")
        for r in INPUT
    ),
)  # fmt: skip
#: the holding registers a panel may write
WRITABLE = tuple(r for r in HOLDING if r.access == "rw")
ACK_FIRST, ACK_END = 6, HOLDING[7].end  #: the acknowledgement block (read-only)


def by_name(table: tuple[Register, ...], name: str) -> Register:
    return next(r for r in table if r.name == name)


# -- encoding ---------------------------------------------------------------------------
def _order(words: list[int], order: str) -> list[int]:
    if order not in WORD_ORDERS:
        raise ValueError(f"word order must be one of {', '.join(WORD_ORDERS)}, got {order!r}")
    return words if order == "ABCD" else words[::-1]


def encode(reg: Register, value: Any, order: str = "ABCD") -> list[int]:
    """The words of ``value`` in ``reg`` (u16 and i16 clipped to their range; a non-finite
    f32 becomes NaN; text to ASCII with ``?`` for other characters)."""
    t = reg.type
    if t.startswith("ascii"):
        raw = str(value or "").encode("ascii", errors="replace")[: 2 * reg.words]
        raw = raw.ljust(2 * reg.words, b"\0")
        return list(struct.unpack(f">{reg.words}H", raw))
    if t == "f32":
        x = float(value) if value is not None else math.nan
        hi, lo = struct.unpack(">HH", struct.pack(">f", x if math.isfinite(x) else math.nan))
        return _order([hi, lo], order)
    if t == "u32":
        n = int(value) % (1 << 32)
        return _order([n >> 16, n & 0xFFFF], order)
    n = int(value)
    if t == "i16":
        return [max(-0x8000, min(0x7FFF, n)) & 0xFFFF]
    return [max(0, min(0xFFFF, n))]


def decode(reg: Register, words: list[int], order: str = "ABCD") -> Any:
    """The value of ``reg`` from its words (the inverse of :func:`encode`)."""
    t = reg.type
    if t.startswith("ascii"):
        return struct.pack(f">{len(words)}H", *words).rstrip(b"\0").decode("ascii", errors="replace")
    if t in ("f32", "u32"):
        hi, lo = _order(list(words), order)
        if t == "u32":
            return (hi << 16) | lo
        return struct.unpack(">f", struct.pack(">HH", hi, lo))[0]
    if t == "i16":
        return words[0] - 0x10000 if words[0] & 0x8000 else words[0]
    return words[0]


def prompt_number(prompt: dict[str, Any] | None) -> int:
    """The numeric id of a prompt (``"p3"`` -> 3; 0: none or not numeric)."""
    pid = str((prompt or {}).get("id") or "")
    digits = pid[1:] if pid[:1].isalpha() else pid
    return int(digits) if digits.isdigit() else 0


def status_values(status: dict[str, Any], *, heartbeat: int, job_count: int, alarm: int) -> dict[str, Any]:
    """The value of every input register from a status snapshot (``alarm``: its code)."""
    overrides = status.get("overrides") or {}
    return {
        "state": STATE_CODES.get(State(status["state"]), 0) if status.get("state") else 0,
        "alarm": alarm,
        "progress": status.get("pass_fraction", 0.0),
        "sync_error_um": status.get("sync_error_um", 0.0),
        "heartbeat": heartbeat,
        "part": status.get("part", 0),
        "parts": status.get("parts", 0),
        "cut": status.get("cut", -1),
        "prompt": prompt_number(status.get("prompt")),
        "job": status.get("job") or "",
        "feed_override": overrides.get("feed", 1.0),
        "hob_override": overrides.get("hob", 1.0),
        "job_count": job_count,
        "flags": (FLAG_REFERENCED if status.get("referenced") else 0)
        | (FLAG_COUPLED if status.get("coupled") else 0),
        "time_left_s": status.get("time_left_s", 0.0),
    }


def input_words(values: dict[str, Any], order: str) -> list[int]:
    """The input block (0 .. :data:`INPUT_WORDS` - 1) from :func:`status_values`."""
    out = [0] * INPUT_WORDS
    for r in INPUT:
        out[r.address : r.end] = encode(r, values[r.name], order)
    return out


def alarm_code(kind: str | None) -> int:
    if kind is None:
        return 0
    return ALARM_CODES.get(kind, ALARM_OTHER)


# -- export ------------------------------------------------------------------------------
CSV_COLUMNS = (
    "table", "address", "modicon5", "modicon6", "name", "type", "words", "access", "unit",
    "word_order", "description",
)  # fmt: skip


def rows(order: str = "ABCD") -> list[dict[str, Any]]:
    """One row per value of the map (``address`` 0-based; ``modicon5`` / ``modicon6``: the
    1-based 5-digit 3xxxx / 4xxxx and 6-digit 3xxxxx / 4xxxxx numbers panels use)."""
    _order([0, 0], order)  # ValueError: an unknown word order
    out = []
    for r in (*INPUT, *HOLDING):
        prefix = 3 if r.table == "input" else 4
        out.append(
            {
                "table": r.table,
                "address": r.address,
                "modicon5": prefix * 10000 + r.address + 1,
                "modicon6": prefix * 100000 + r.address + 1,
                "name": r.name,
                "type": r.type,
                "words": r.words,
                "access": r.access,
                "unit": r.unit,
                "word_order": order if r.words == 2 else "",
                "description": r.description,
            }
        )
    return out


def to_csv(order: str = "ABCD") -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows(order))
    return buf.getvalue()
