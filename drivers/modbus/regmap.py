"""Modbus register maps as data: the loader, the validator, value coding and RTU timing.

Pure: imports no protocol library, opens no connection.  The Modbus driver
(:mod:`hobsync.drivers.modbus`) and the Modbus drive simulator
(:mod:`hobsync.simulators.modbus`) both read a drive profile through
:func:`load_register_map`; the file format is described in
``profiles/drives/README-modbus.md``.  Problems are collected with the wording of
:class:`~hobsync.controller.config.collector.Collector`; the keys of every table are
declared once in :mod:`hobsync.drivers.modbus.keys`, which the JSON Schema of
``hobsync schema regmap`` is generated from.

Units on this layer are drive units, as on the drive interface: positions in encoder
counts, velocities in counts per second.  A register's ``scale`` says how many drive units
one raw register unit is worth (``value = raw * scale``; ``raw = round(value / scale)``),
so a Delta speed register in 0.1 r/min on a 160 000 counts/rev encoder has
``scale = 160000 / 600`` counts/s per raw unit.  Signs are the drive's own: positive
velocity means counts increase.

All holding registers (function codes 03, 06, 16); addresses are the 0-based protocol
addresses (the ones in the frame, not the "4xxxx" reference numbers).
"""

from __future__ import annotations

import itertools
import math
import re
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hobsync.controller.config.collector import Collector, Range, read_toml
from hobsync.drivers.base import Mode

from .keys import (
    ACCESS_KEYS,
    ALARM_CODE,
    CONTROL_KEYS,
    DRIVE_KEYS,
    LAYOUT,
    MODE_KEYS,
    MODES_KEYS,
    PROTOCOL,
    REGISTER_KEYS,
    TOP_KEYS,
)
from .objects import (
    ADDRESS_MAX,
    CONTROL_OPTIONAL_ROLES,
    CONTROL_OPTIONAL_VALUES,
    CONTROL_REGISTER_ROLES,
    CONTROL_VALUES,
    CONTROL_WRITTEN_ROLES,
    DWORD_MAX,
    FC_WRITE_MULTIPLE,
    FC_WRITE_SINGLE,
    KNOWN_FUNCTION_CODES,
    TYPES,
    WORD_MAX,
)

#: Above this baud rate the RTU inter-frame gap t3.5 is fixed (Modbus over serial line V1.0).
RTU_FIXED_T35_ABOVE_BAUD = 19200
RTU_FIXED_T35_S = 1.75e-3


@dataclass(frozen=True)
class Register:
    """One holding register (16-bit) or register pair (32-bit) of a drive."""

    name: str
    address: int  #: protocol address of the first word, 0..65535
    type: str  #: u16, i16, u32, i32 or f32
    scale: float = 1.0  #: drive units (counts, counts/s) per raw unit
    word_order: str = "high_first"  #: 32-bit only: which word sits at ``address``
    read_only: bool = False
    idempotent: bool = False  #: writing the same value twice is harmless: a write may be retried

    @property
    def words(self) -> int:
        return TYPES[self.type]

    @property
    def end(self) -> int:
        """First address after this register."""
        return self.address + self.words

    def decode(self, words: list[int]) -> float | int:
        """Raw register words (as on the wire, ``address`` first) to drive units."""
        if len(words) != self.words:
            raise ValueError(f"{self.name}: needs {self.words} words, got {len(words)}")
        if self.words == 2 and self.word_order == "low_first":
            words = [words[1], words[0]]
        data = b"".join(int(w & WORD_MAX).to_bytes(2, "big") for w in words)
        raw: float | int = struct.unpack(">" + _STRUCT[self.type], data)[0]
        if self.type == "f32":
            return float(raw) * self.scale
        if self.scale == 1.0:
            return int(raw)
        return raw * self.scale

    def encode(self, value: float) -> list[int]:
        """Drive units to raw register words (``address`` first).  Raises ValueError when
        the value does not fit the register type."""
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: value {value!r} is not finite")
        scaled = value / self.scale
        if self.type == "f32":
            data = struct.pack(">f", scaled)
        else:
            raw = round(scaled)
            lo, hi = _RANGE[self.type]
            if not lo <= raw <= hi:
                raise ValueError(
                    f"{self.name}: value {value!r} (raw {raw}) does not fit {self.type} ({lo}..{hi})"
                )
            data = struct.pack(">" + _STRUCT[self.type], raw)
        words = [int.from_bytes(data[i : i + 2], "big") for i in range(0, len(data), 2)]
        if self.words == 2 and self.word_order == "low_first":
            words = [words[1], words[0]]
        return words


_STRUCT = {"u16": "H", "i16": "h", "u32": "I", "i32": "i", "f32": "f"}
_RANGE = {
    "u16": (0, WORD_MAX),
    "i16": (-(1 << 15), (1 << 15) - 1),
    "u32": (0, DWORD_MAX),
    "i32": (-(1 << 31), (1 << 31) - 1),
}


_A = ACCESS_KEYS  #: the defaults of AccessLimits are the declared ones


@dataclass(frozen=True)
class AccessLimits:
    """What the drive (and its transport) accepts per request and per cycle (the keys of
    ``[access]``, declared in :data:`~.keys.ACCESS_KEYS`)."""

    function_codes: frozenset[int] = KNOWN_FUNCTION_CODES
    max_read_words: int = _A["max_read_words"].default  #: words per FC03 request
    max_write_words: int = _A["max_write_words"].default  #: words per FC16 request
    response_timeout_s: float = _A["response_timeout_s"].default  #: per attempt
    #: extra attempts for reads and idempotent writes (never for the others)
    retries: int = _A["retries"].default
    #: RTU: silence before and after every message (Delta: 10 ms)
    inter_frame_silence_s: float = _A["inter_frame_silence_s"].default
    #: drive's processing time per request, for the cycle estimate
    turnaround_s: float = _A["turnaround_s"].default
    min_cycle_s: float = _A["min_cycle_s"].default  #: shortest cycle the drive accepts setpoints at
    #: feedback older than this many cycles is a DriveTimeout
    stale_limit_cycles: int = _A["stale_limit_cycles"].default


@dataclass(frozen=True)
class ControlMap:
    """Which registers carry the drive's command and feedback, and their values."""

    control: str  #: register written to enable / disable / reset / quick-stop
    status: str  #: register with the power-stage and fault bits
    velocity_target: str  #: velocity setpoint, counts/s after scaling
    position_actual: str  #: position feedback, counts after scaling
    enable_value: int
    disable_value: int
    fault_reset_value: int
    enabled_mask: int  #: status bits that are all set while the power stage is on
    fault_mask: int = 0  #: status bits of which any set means a fault (0: use the alarm only)
    quick_stop_value: int | None = None
    alarm: str | None = None  #: alarm / fault-code register; non-zero means a fault
    mode: str | None = None  #: operating-mode register (written at activate)
    velocity_actual: str | None = None


@dataclass(frozen=True)
class ReadBlock:
    """One FC03 request: ``count`` words from ``start``, covering ``registers``."""

    start: int
    count: int
    registers: tuple[Register, ...]


@dataclass(frozen=True)
class RegisterMap:
    """A validated drive profile for the Modbus driver."""

    path: str
    name: str
    registers: dict[str, Register]
    access: AccessLimits
    control: ControlMap
    modes: dict[Mode, int]  #: mode register value per supported mode
    init: dict[str, float] = field(default_factory=dict)  #: written at configure, read back
    alarms: dict[int, str] = field(default_factory=dict)  #: alarm code -> text
    description: str = ""

    def register(self, name: str) -> Register:
        return self.registers[name]

    def feedback_registers(self) -> list[Register]:
        """Registers read every cycle: status, position, and the optional ones."""
        c = self.control
        names = [c.status, c.position_actual, c.velocity_actual, c.alarm]
        return [self.registers[n] for n in dict.fromkeys(n for n in names if n is not None)]

    def plan_reads(self, registers: Iterable[Register]) -> list[ReadBlock]:
        """Group registers into as few FC03 requests as the access limits allow.  Only
        registers at consecutive addresses are merged: a drive may refuse to read
        addresses the map does not list (exception 02)."""
        ordered = sorted(set(registers), key=lambda r: r.address)
        blocks: list[ReadBlock] = []
        cur: list[Register] = []
        for reg in ordered:
            if cur and reg.address == cur[-1].end and reg.end - cur[0].address <= self.access.max_read_words:
                cur.append(reg)
                continue
            if cur:
                blocks.append(ReadBlock(cur[0].address, cur[-1].end - cur[0].address, tuple(cur)))
            cur = [reg]
        if cur:
            blocks.append(ReadBlock(cur[0].address, cur[-1].end - cur[0].address, tuple(cur)))
        return blocks

    def write_function(self, reg: Register) -> int:
        """FC06 for a single word when the drive supports it, otherwise FC16."""
        if reg.words == 1 and FC_WRITE_SINGLE in self.access.function_codes:
            return FC_WRITE_SINGLE
        return FC_WRITE_MULTIPLE

    def alarm_text(self, code: int) -> str:
        text = self.alarms.get(code)
        return f"alarm {code} (0x{code:04X}): {text}" if text else f"alarm {code} (0x{code:04X})"

    @property
    def protocol(self) -> str:
        """The driver of this profile (:class:`~hobsync.drivers.base.DriveProfile`)."""
        return PROTOCOL

    @property
    def min_cycle_s(self) -> float:
        """``access.min_cycle_s``: the shortest cycle the drive accepts setpoints at [s]
        (over RTU the bus may need longer: :meth:`ModbusBus.min_cycle_s
        <hobsync.drivers.modbus.bus.ModbusBus.min_cycle_s>`)."""
        return self.access.min_cycle_s

    def cycle_transactions(self) -> list[tuple[int, int]]:
        """(request bytes, response bytes) of the RTU frames of one streaming cycle: the
        velocity-setpoint write and the feedback reads."""
        frames: list[tuple[int, int]] = []
        vt = self.registers[self.control.velocity_target]
        frames.append(rtu_write_frame_bytes(self.write_function(vt), vt.words))
        for block in self.plan_reads(self.feedback_registers()):
            frames.append(rtu_read_frame_bytes(block.count))
        return frames


def rtu_read_frame_bytes(words: int) -> tuple[int, int]:
    """RTU bytes of an FC03 request and its response for ``words`` registers."""
    return 8, 5 + 2 * words


def rtu_write_frame_bytes(function_code: int, words: int) -> tuple[int, int]:
    """RTU bytes of an FC06 / FC16 request and its response."""
    if function_code == FC_WRITE_SINGLE:
        return 8, 8
    return 9 + 2 * words, 8


def rtu_char_s(baudrate: int, bits_per_char: int = 10) -> float:
    """Time of one character on the line [s] (8N1 = 10 bits, 8E1 / 8N2 = 11 bits)."""
    return bits_per_char / baudrate


def rtu_gap_s(baudrate: int, bits_per_char: int = 10, silence_s: float = 0.0) -> float:
    """Silence needed between two frames [s]: t3.5, fixed at 1.75 ms above 19200 baud, or
    the drive's own silence when that is longer."""
    t35 = (
        RTU_FIXED_T35_S if baudrate > RTU_FIXED_T35_ABOVE_BAUD else 3.5 * rtu_char_s(baudrate, bits_per_char)
    )
    return max(t35, silence_s)


def rtu_transaction_s(
    request_bytes: int, response_bytes: int, baudrate: int, bits_per_char: int = 10, silence_s: float = 0.0
) -> float:
    """Wire time of one request/response pair including the gap after each frame [s]."""
    return (request_bytes + response_bytes) * rtu_char_s(baudrate, bits_per_char) + 2 * rtu_gap_s(
        baudrate, bits_per_char, silence_s
    )


def rtu_cycle_s(rmap: RegisterMap, baudrate: int, bits_per_char: int = 10) -> float:
    """Shortest streaming cycle of one drive on an RTU line [s]: its write and reads,
    each with both gaps and the drive's turnaround."""
    a = rmap.access
    return sum(
        rtu_transaction_s(req, resp, baudrate, bits_per_char, a.inter_frame_silence_s) + a.turnaround_s
        for req, resp in rmap.cycle_transactions()
    )


# -- loading and validation ------------------------------------------------------------
# The keys of every table are declared in :mod:`.keys`; the functions below check them
# with the Collector and then the rules between keys and tables (:data:`~.keys.LOADER_ONLY`).
_INIT_VALUE = LAYOUT.tables["init"].value
_ALARM_TEXT = LAYOUT.tables["alarms"].value
assert _INIT_VALUE is not None and _ALARM_TEXT is not None


def load_register_map(path: str | Path) -> RegisterMap:
    """Read and validate a Modbus drive profile.  Every problem found is reported in one
    :class:`ProfileError` (file, ``table.key``, rule); nothing touches a bus."""
    file = str(path)
    return parse_register_map(read_toml(path, file), file)


def parse_register_map(data: Mapping[str, Any], file: str) -> RegisterMap:
    """Validate an already-parsed profile (see :func:`load_register_map`)."""
    c = Collector(file)
    c.unknown("", data, LAYOUT.known)
    c.get(data, "", "protocol", TOP_KEYS["protocol"])

    def table(name: str) -> dict[str, Any]:
        return c.table(data, name, required=LAYOUT.tables[name].required)

    drive = c.validate("drive", table("drive"), DRIVE_KEYS)
    name = drive.get("name")
    description = drive.get("description") or ""

    access = _parse_access(c, table("access"))
    reg_table = table("registers")
    registers = _parse_registers(c, reg_table, access)
    declared = set(reg_table)
    control = _parse_control(c, table("control"), registers, declared)
    modes = _parse_modes(c, table("modes"), control)
    init = _parse_init(c, table("init"), registers)
    alarms = _parse_alarms(c, table("alarms"))

    c.raise_if_any()
    assert control is not None
    return RegisterMap(file, name or "?", registers, access, control, modes, init, alarms, description)


def _parse_access(c: Collector, t: dict[str, Any]) -> AccessLimits:
    values = c.validate("access", t, ACCESS_KEYS)
    codes = values.pop("function_codes", None)
    return AccessLimits(function_codes=frozenset(KNOWN_FUNCTION_CODES if codes is None else codes), **values)


def _parse_registers(c: Collector, t: dict[str, Any], access: AccessLimits) -> dict[str, Register]:
    regs: dict[str, Register] = {}
    if not t:
        c.add("registers", "at least one register is needed")
    for rname, spec in t.items():
        reg = _parse_register(c, f"registers.{rname}", rname, spec, access)
        if reg is not None:
            regs[rname] = reg
    ordered = sorted(regs.values(), key=lambda r: r.address)
    for prev, nxt in itertools.pairwise(ordered):
        if nxt.address < prev.end:
            c.add(
                f"registers.{nxt.name}.address",
                f"0x{nxt.address:04X} overlaps registers.{prev.name} "
                f"(0x{prev.address:04X}..0x{prev.end - 1:04X})",
            )
    return regs


def _parse_register(c: Collector, key: str, rname: str, spec: Any, access: AccessLimits) -> Register | None:
    """One ``[registers.NAME]`` table, or None after a problem (reported)."""
    if not isinstance(spec, dict):
        c.add(key, f"must be a table, got {type(spec).__name__}")
        return None
    values = c.validate(key, spec, REGISTER_KEYS)
    rtype = values.get("type")
    if "word_order" in spec and rtype in TYPES and TYPES[rtype] == 1:
        c.add(f"{key}.word_order", f"only 32-bit registers have a word order; {rtype} is one word")
    if values.get("read_only") and values.get("idempotent"):
        c.add(f"{key}.idempotent", "applies to writes only; the register is read-only")
    needed = ("address", "type", "scale", "word_order", "read_only", "idempotent")
    if any(values.get(k) is None for k in needed):
        return None
    address, scale, order = values["address"], values["scale"], values["word_order"]
    read_only, idempotent = values["read_only"], values["idempotent"]
    words = TYPES[rtype]
    if address + words - 1 > ADDRESS_MAX:
        c.add(
            f"{key}.address", f"a {rtype} register needs {words} addresses; 0x{address:04X} is the last one"
        )
        return None
    if words > access.max_read_words:
        c.add(f"{key}.type", f"{words} words exceed access.max_read_words = {access.max_read_words}")
    return Register(rname, address, rtype, float(scale), order, bool(read_only), bool(idempotent))


def _parse_control(
    c: Collector, t: dict[str, Any], regs: dict[str, Register], declared: set[str]
) -> ControlMap | None:
    """The control table; a role naming a register that is declared but invalid was
    reported already and is not reported again."""
    c.unknown("control", t, CONTROL_KEYS)
    names: dict[str, str | None] = {}
    ok = True
    for role in CONTROL_REGISTER_ROLES + CONTROL_OPTIONAL_ROLES:
        value = t.get(role)
        names[role] = None
        if value is None:
            if CONTROL_KEYS[role].required:
                c.add(f"control.{role}", "missing required key")
                ok = False
            continue
        if not isinstance(value, str) or value not in regs:
            if not isinstance(value, str) or value not in declared:
                c.add(f"control.{role}", f"names no register in [registers]: {value!r}")
            ok = False
            continue
        names[role] = value
        if role in CONTROL_WRITTEN_ROLES and regs[value].read_only:
            c.add(f"control.{role}", f"the driver writes this role, but registers.{value} is read-only")
    nums: dict[str, int | None] = {}
    creg = regs.get(names.get("control") or "")
    sreg = regs.get(names.get("status") or "")
    for key in CONTROL_VALUES + CONTROL_OPTIONAL_VALUES:
        spec = CONTROL_KEYS[key]
        if key not in t:
            if spec.required:
                c.add(f"control.{key}", "missing required key")
                ok = False
            nums[key] = None
            continue
        # the declared bounds narrowed to the register's width (enabled_mask's lower bound,
        # at least one bit, has its own wording below)
        target = sreg if key.endswith("_mask") else creg
        hi = WORD_MAX if target is None or target.words == 1 else DWORD_MAX
        nums[key] = c.value(f"control.{key}", t[key], replace(spec, rule=Range(0, hi)))
        if nums[key] is None:
            ok = False
    if nums.get("enabled_mask") == 0:
        c.add("control.enabled_mask", "must have at least one bit set")
    if nums.get("enable_value") is not None and nums.get("enable_value") == nums.get("disable_value"):
        c.add("control.disable_value", "must differ from control.enable_value")
    if not ok:
        return None
    return ControlMap(
        control=str(names["control"]),
        status=str(names["status"]),
        velocity_target=str(names["velocity_target"]),
        position_actual=str(names["position_actual"]),
        enable_value=int(nums["enable_value"] or 0),
        disable_value=int(nums["disable_value"] or 0),
        fault_reset_value=int(nums["fault_reset_value"] or 0),
        enabled_mask=int(nums["enabled_mask"] or 0),
        fault_mask=int(nums["fault_mask"] or 0),
        quick_stop_value=nums["quick_stop_value"],
        alarm=names["alarm"],
        mode=names["mode"],
        velocity_actual=names["velocity_actual"],
    )


def _parse_modes(c: Collector, t: dict[str, Any], control: ControlMap | None) -> dict[Mode, int]:
    c.unknown("modes", t, MODES_KEYS)
    modes: dict[Mode, int] = {}
    for key, value in t.items():
        if key not in MODES_KEYS:
            continue
        v = c.value(f"modes.{key}", value, MODES_KEYS[key])
        if v is not None:
            modes[MODE_KEYS[key]] = v
    if not t:
        c.add("modes", "at least one mode (csv, profile_velocity) is needed")
    if control is not None and control.mode is None and len(modes) > 1:
        c.add("modes", "several modes need control.mode, the register that selects them")
    return modes


def _parse_init(c: Collector, t: dict[str, Any], regs: dict[str, Register]) -> dict[str, float]:
    out: dict[str, float] = {}
    for key, value in t.items():
        where = f"init.{key}"
        reg = regs.get(key)
        if reg is None:
            c.add(where, "names no register in [registers]")
            continue
        if reg.read_only:
            c.add(where, f"registers.{key} is read-only and cannot be initialised")
            continue
        f = c.value(where, value, _INIT_VALUE)
        if f is None:
            continue
        try:
            reg.encode(f)
        except ValueError as exc:
            c.add(where, str(exc))
            continue
        out[key] = f
    return out


def _parse_alarms(c: Collector, t: dict[str, Any]) -> dict[int, str]:
    out: dict[int, str] = {}
    for key, text in t.items():
        if re.fullmatch(ALARM_CODE, key) is None:
            c.add(f"alarms.{key}", 'key must be an alarm code such as "0x0007" or "7"')
            continue
        if c.value(f"alarms.{key}", text, _ALARM_TEXT) is None:
            continue
        out[int(key, 0)] = text
    return out
