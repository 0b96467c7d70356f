"""CiA 402 drive profiles (``profiles/drives/*.toml`` with ``protocol = "cia402"``).

Pure: reads TOML only, imports no protocol library.  :func:`load_drive_profile` checks
every key and collects every problem into one :class:`ProfileError` (file, ``table.key``,
rule) before any bus traffic, with the wording of
:class:`~hobsync.controller.config.collector.Collector`.  The keys of every table are
declared once in :mod:`hobsync.drivers.cia402.keys`, which the JSON Schema of
``hobsync schema drive`` is generated from; this module adds the checks between keys,
files and tables (:data:`~hobsync.drivers.cia402.keys.LOADER_ONLY`).  The format is
documented in ``profiles/drives/README.md``.

PDO objects are given by name (see :data:`OBJECT_NAMES`) or as ``"0xIIII:SS/BITS"``
(index, sub-index, size in bits), e.g. ``"0x6040:00/16"``.
"""

from __future__ import annotations

import configparser
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hobsync.controller.config.collector import Collector, Key, ListOf, Range, read_toml, type_problem
from hobsync.drivers.base import Mode

from . import objects as o
from .keys import (
    DRIVE_KEYS,
    HEARTBEAT_KEYS,
    LAYOUT,
    MODE_NAMES,
    MONITOR_KEYS,
    OBJECT_NAMES,
    OPTIONS_KEYS,
    PROTOCOL,
    RAW_OBJECT,
    REFRESH_CYCLES_DEFAULT,
    RPDO_KEYS,
    SEND_MODES,
    TOP_KEYS,
    TPDO_KEYS,
)

#: Setpoints the drive interpolates every cycle: only in ``send = "cycle"`` RPDOs.
CYCLIC_SETPOINTS = (o.TARGET_POSITION, o.TARGET_VELOCITY, o.VELOCITY_OFFSET)
_BY_INDEX = {(i, s): name for name, (i, s, _b, _sg) in OBJECT_NAMES.items()}

#: Objects a mode needs mapped in an RPDO (index -> profile object name).
MODE_RPDO_OBJECTS: dict[Mode, dict[int, str]] = {
    Mode.CSP: {o.TARGET_POSITION: "target_position"},
    Mode.CSV: {o.TARGET_VELOCITY: "target_velocity"},
    Mode.PROFILE_VELOCITY: {o.TARGET_VELOCITY: "target_velocity"},
    Mode.HOMING: {},
}

_RAW = re.compile(RAW_OBJECT)


@dataclass(frozen=True)
class PdoObject:
    index: int
    subindex: int
    bits: int
    name: str  #: our name, or ``"0xIIII:SS"`` for an unnamed object

    def __str__(self) -> str:
        return f"{self.name} (0x{self.index:04X}:{self.subindex:02X}/{self.bits})"


@dataclass(frozen=True)
class PdoSpec:
    direction: str  #: ``"rpdo"`` (master -> drive) or ``"tpdo"`` (drive -> master)
    number: int  #: 1..4 (communication 0x1400/0x1800 + number - 1)
    #: transmission type 1..240.  TPDO: the drive sends it every N-th SYNC.  RPDO: the
    #: drive applies it at the next SYNC (CiA 301: every synchronous type means that); how
    #: often the master sends it is ``send``.
    transmission: int
    objects: tuple[PdoObject, ...]
    #: RPDO only: ``"cycle"`` (sent every cycle) or ``"on_change"`` (sent in the cycle its
    #: content changes, and re-sent after ``refresh_cycles`` cycles without a change)
    send: str = "cycle"
    refresh_cycles: int = REFRESH_CYCLES_DEFAULT  #: on_change RPDOs: re-send period [cycles]

    @property
    def payload_bytes(self) -> int:
        """Data bytes on the wire (the bus-load calculator uses this)."""
        return sum(o.bits for o in self.objects) // 8

    @property
    def on_change(self) -> bool:
        return self.direction == "rpdo" and self.send == "on_change"

    @property
    def label(self) -> str:
        return f"{self.direction.upper()}{self.number}"


@dataclass(frozen=True)
class Cia402Profile:
    """A validated CiA 402 drive profile.  Times in the unit their name says."""

    path: str  #: the TOML file as given
    name: str
    eds_path: str  #: absolute path of the EDS
    modes: frozenset[Mode]
    min_cycle_s: float
    position_bits: int
    homing_method: int  #: 0x6098
    quick_stop_option: int  #: 0x605A
    fault_reaction_option: int  #: 0x605E
    abort_connection_option: int  #: 0x6007
    following_error_window_counts: int  #: 0x6065
    #: 0x6085 written by SDO at configure, counts/s^2; 0: leave the drive's own value (the
    #: static fallback for a mapping without ``quick_stop_deceleration`` in an RPDO)
    quick_stop_deceleration_counts_per_s2: int
    drive_producer_ms: int  #: 0x1017: the drive's heartbeat period
    drive_consumer_ms: int  #: 0x1016: the drive faults (0x6007) when the master is silent this long
    master_producer_ms: int  #: the master's own heartbeat period
    master_consumer_ms: int  #: the master faults the axis when the drive is silent this long
    tpdo_stale_cycles: int  #: TPDO age (cycles) past which the axis faults (DriveTimeout)
    enable_timeout_s: float  #: longest time from activate() to OPERATION ENABLED
    boot_timeout_s: float  #: longest wait for the first heartbeat after configuration
    rpdos: tuple[PdoSpec, ...]
    tpdos: tuple[PdoSpec, ...]

    @property
    def protocol(self) -> str:
        """The driver of this profile (:class:`~hobsync.drivers.base.DriveProfile`)."""
        return PROTOCOL

    def mapped(self, direction: str) -> dict[int, PdoObject]:
        """index -> object for every object mapped in the ``direction`` PDOs."""
        pdos = self.rpdos if direction == "rpdo" else self.tpdos
        return {o.index: o for p in pdos for o in p.objects}

    @property
    def maps_digital_inputs(self) -> bool:
        """0x60FD digital inputs are mapped in a TPDO with transmission = 1 (every SYNC,
        so each cycle's inputs are latched with its position: a tooth-gap probe)."""
        every_sync = (p for p in self.tpdos if p.transmission == 1)
        return any(x.index == o.DIGITAL_INPUTS for p in every_sync for x in p.objects)


def mapped_modes(profile: Cia402Profile) -> frozenset[Mode]:
    """The profile's modes whose RPDO objects (:data:`MODE_RPDO_OBJECTS`) are mapped."""
    rx = profile.mapped("rpdo")
    return frozenset(m for m in profile.modes if all(i in rx for i in MODE_RPDO_OBJECTS[m]))


def unsupported_reason(profile: Cia402Profile, mode: Mode) -> str:
    """Why ``profile`` cannot run ``mode``: the unmapped objects, or the mode list."""
    rx = profile.mapped("rpdo")
    missing = [f"{name} (0x{i:04X})" for i, name in MODE_RPDO_OBJECTS[mode].items() if i not in rx]
    offered = ", ".join(sorted(m.name for m in mapped_modes(profile))) or "none"
    if missing:
        return (
            f"it needs {' and '.join(missing)} mapped in an RPDO, which this profile does not map "
            f"(offered: {offered})"
        )
    return f"drive.modes does not list it (offered: {offered})"


# -- loading ---------------------------------------------------------------------------------
# The keys of every table are declared in :mod:`.keys`; the functions below check them
# with the Collector and then the rules between keys, files and tables
# (:data:`~.keys.LOADER_ONLY`).
TPDO_RATE_RULE = "only for [[rpdo]]: a TPDO's rate is its transmission type (N-th SYNC)"
REFRESH_RULE = 'only with send = "on_change" (a "cycle" RPDO goes out every cycle)'


_OBJECTS = RPDO_KEYS["objects"].rule
assert isinstance(_OBJECTS, ListOf)


def _value(c: Collector, t: dict[str, Any], prefix: str, key: str, spec: Key) -> Any:
    """``t[key]`` checked against its declaration.  After a problem (reported) a stand-in
    keeps the rules between keys running: an integer's lower bound, a number's default."""
    value = c.get(t, prefix, key, spec)
    if value is None and isinstance(spec.rule, Range):
        return spec.rule.lo if spec.kind == "int" else spec.default
    return value


def _table(c: Collector, table: str, data: dict[str, Any], keys: dict[str, Key]) -> dict[str, Any]:
    """The values of a table of declared ``keys`` (unknown keys are problems)."""
    c.unknown(table, data, keys)
    return {key: _value(c, data, table, key, spec) for key, spec in keys.items()}


def load_drive_profile(path: str | Path) -> Cia402Profile:
    """Read and fully validate a CiA 402 drive profile.

    :raises ProfileError: listing every problem (file, ``table.key``, rule).
    """
    file = str(path)
    data = read_toml(path, file)
    c = Collector(file)
    c.unknown("", data, LAYOUT.known)
    c.get(data, "", "protocol", TOP_KEYS["protocol"])
    name = c.get(data, "", "name", TOP_KEYS["name"]) or Path(file).stem
    eds_path = _eds(c, data, file)
    modes, drive = _drive(c, c.table(data, "drive"))
    options = _options(c, c.table(data, "options"))
    heartbeat = _heartbeat(c, c.table(data, "heartbeat"))
    monitor = _monitor(c, c.table(data, "monitor"))
    rpdos = _parse_pdos(c, data, "rpdo")
    tpdos = _parse_pdos(c, data, "tpdo")
    _check_mapping(c, rpdos, tpdos, modes)
    c.raise_if_any()
    return Cia402Profile(
        path=file,
        name=name,
        eds_path=eds_path,
        modes=frozenset(modes),
        **drive,
        **options,
        **heartbeat,
        **monitor,
        rpdos=rpdos,
        tpdos=tpdos,
    )


def _eds(c: Collector, data: dict[str, Any], file: str) -> str:
    """The EDS file named by ``eds``, resolved relative to the profile."""
    eds = c.get(data, "", "eds", TOP_KEYS["eds"])
    if not eds:
        return ""
    resolved = (Path(file).parent / eds).resolve()
    if not resolved.is_file():
        c.add("eds", f"file {str(resolved)!r} does not exist")
    else:
        problem = eds_problem(resolved)
        if problem is not None:
            c.add("eds", f"{str(resolved)!r} is not an EDS: {problem}")
    return str(resolved)


#: an EDS (CiA 306) has at least one of these sections (some real ones lack [FileInfo]),
#: and the objects no CiA 402 drive is without
EDS_SECTIONS = ("FileInfo", "DeviceInfo")
EDS_OBJECTS = (o.DEVICE_TYPE, o.CONTROLWORD, o.STATUSWORD)


def eds_problem(path: Path) -> str | None:
    """Why the file at ``path`` is not a CiA 306 EDS of a drive, or None.  Pure: read as an
    INI file with ``configparser`` (canopen's own parser would only fail later, at run)."""
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    try:
        text = path.read_bytes().decode("utf-8", errors="strict")
    except UnicodeDecodeError:
        try:
            text = path.read_bytes().decode("latin-1")  # EDS files are often Latin-1
        except UnicodeDecodeError as exc:  # pragma: no cover - latin-1 decodes every byte
            return f"cannot be decoded ({exc})"
    except OSError as exc:
        return f"cannot be read ({exc})"
    try:
        parser.read_string(text, source=str(path))
    except configparser.Error as exc:
        first = str(exc).splitlines()[0]
        return f"not an INI file of [sections] ({first})"
    sections = {name.upper() for name in parser.sections()}  # CiA 306 names are case-insensitive
    missing = [] if sections & {n.upper() for n in EDS_SECTIONS} else ["[FileInfo] or [DeviceInfo]"]
    missing += [f"object [{i:04X}]" for i in EDS_OBJECTS if f"{i:04X}" not in sections]
    if missing:
        return "it has no " + ", no ".join(missing)
    return None


def _drive(c: Collector, drive: dict[str, Any]) -> tuple[set[Mode], dict[str, Any]]:
    values = _table(c, "drive", drive, DRIVE_KEYS)
    raw = drive.get("modes", DRIVE_KEYS["modes"].default)
    ok = type_problem("str_list", raw) is None
    modes = {MODE_NAMES[m] for m in raw if m in MODE_NAMES} if ok else set()
    return modes, {k: values[k] for k in ("min_cycle_s", "position_bits", "homing_method")}


def _options(c: Collector, opts: dict[str, Any]) -> dict[str, int]:
    return _table(c, "options", opts, OPTIONS_KEYS)


def _heartbeat(c: Collector, hb: dict[str, Any]) -> dict[str, int]:
    values = _table(c, "heartbeat", hb, HEARTBEAT_KEYS)
    dp, dc = values["drive_producer_ms"], values["drive_consumer_ms"]
    mp, mc = values["master_producer_ms"], values["master_consumer_ms"]
    if mc <= dp:
        c.add("heartbeat.master_consumer_ms", f"must exceed drive_producer_ms ({dp}), got {mc}")
    if dc <= mp:
        c.add("heartbeat.drive_consumer_ms", f"must exceed master_producer_ms ({mp}), got {dc}")
    return values


def _monitor(c: Collector, mon: dict[str, Any]) -> dict[str, Any]:
    return _table(c, "monitor", mon, MONITOR_KEYS)


def _parse_object(c: Collector, key: str, item: object) -> PdoObject | None:
    if not isinstance(item, str):
        c.add(key, f"must be an object name or '0xIIII:SS/BITS', got {item!r}")
        return None
    if item in OBJECT_NAMES:
        index, sub, bits, _signed = OBJECT_NAMES[item]
        return PdoObject(index, sub, bits, item)
    m = _RAW.fullmatch(item)
    if m is None:
        c.add(key, f"unknown object {item!r} (names: {', '.join(sorted(OBJECT_NAMES))}; or '0xIIII:SS/BITS')")
        return None
    index, sub, bits = int(m.group(1), 16), int(m.group(2), 16), int(m.group(3))
    name = _BY_INDEX.get((index, sub), f"0x{index:04X}:{sub:02X}")
    if name in OBJECT_NAMES and OBJECT_NAMES[name][2] != bits:
        c.add(key, f"{item!r}: {name} is {OBJECT_NAMES[name][2]} bits, not {bits}")
    return PdoObject(index, sub, bits, name)


def _parse_pdos(c: Collector, data: dict[str, Any], direction: str) -> tuple[PdoSpec, ...]:
    raw = data.get(direction, [])
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        c.add(direction, f"must be an array of tables ([[{direction}]])")
        return ()
    out: list[PdoSpec] = []
    numbers: set[int] = set()
    for i, t in enumerate(raw):
        prefix = f"{direction}[{i}]"
        c.unknown(prefix, t, RPDO_KEYS)  # a TPDO's send keys are refused below, by name
        number = _value(c, t, prefix, "number", RPDO_KEYS["number"])
        if number in numbers:
            c.add(f"{prefix}.number", f"{direction.upper()}{number} is defined twice")
        numbers.add(number)
        trans = _value(c, t, prefix, "transmission", RPDO_KEYS["transmission"])
        send, refresh = _parse_send(c, t, prefix, direction)
        objs_raw = t.get("objects")
        objects: list[PdoObject] = []
        if "objects" not in t:
            c.add(f"{prefix}.objects", "missing required key")
        elif not isinstance(objs_raw, list) or len(objs_raw) < _OBJECTS.min_items:
            c.add(f"{prefix}.objects", f"must {_OBJECTS.what}, got {objs_raw!r}")
        else:
            for j, item in enumerate(objs_raw):
                obj = _parse_object(c, f"{prefix}.objects[{j}]", item)
                if obj is not None:
                    objects.append(obj)
        bits = sum(o.bits for o in objects)
        if bits > 64:
            c.add(f"{prefix}.objects", f"maps {bits} bits; a CAN PDO holds at most 64 (8 bytes)")
        out.append(PdoSpec(direction, number, trans, tuple(objects), send, refresh))
    return tuple(out)


def _parse_send(c: Collector, t: dict[str, Any], prefix: str, direction: str) -> tuple[str, int]:
    """``send`` and ``refresh_cycles`` of one PDO table (both RPDO-only keys)."""
    if direction == "tpdo":
        for key in RPDO_KEYS.keys() - TPDO_KEYS.keys():
            if key in t:
                c.add(f"{prefix}.{key}", TPDO_RATE_RULE)
        return "cycle", REFRESH_CYCLES_DEFAULT
    send = c.get(t, prefix, "send", RPDO_KEYS["send"]) or SEND_MODES[0]
    refresh = _value(c, t, prefix, "refresh_cycles", RPDO_KEYS["refresh_cycles"])
    if "refresh_cycles" in t and send != "on_change":
        c.add(f"{prefix}.refresh_cycles", REFRESH_RULE)
    return send, refresh


def _check_mapping(
    c: Collector, rpdos: tuple[PdoSpec, ...], tpdos: tuple[PdoSpec, ...], modes: set[Mode]
) -> None:
    """The objects the driver needs for the profile's modes must be mapped, each once."""
    for direction, pdos in (("rpdo", rpdos), ("tpdo", tpdos)):
        seen: dict[int, str] = {}
        for p in pdos:
            for obj in p.objects:
                if obj.index in seen:
                    c.add(direction, f"{obj} is mapped twice ({seen[obj.index]} and {p.label})")
                seen[obj.index] = p.label
    rx = {obj.index for p in rpdos for obj in p.objects}
    tx = {obj.index for p in tpdos for obj in p.objects}
    every_sync = {obj.index: p.label for p in tpdos for obj in p.objects if p.transmission != 1}
    for index, name in ((o.STATUSWORD, "statusword"), (o.POSITION_ACTUAL, "position_actual")):
        if index in every_sync:
            c.add(
                "tpdo",
                f"{name} is mapped in {every_sync[index]}, which is not sent every SYNC: it must be in a "
                "TPDO with transmission = 1 (the state machine and Actuals.age_cycles run from it)",
            )
    if rpdos and all(p.on_change for p in rpdos):
        c.add("rpdo", 'at least one RPDO must be send = "cycle": the drive expects a frame every SYNC')
    for i, p in enumerate(rpdos):
        setpoints = [obj.name for obj in p.objects if obj.index in CYCLIC_SETPOINTS]
        if p.on_change and setpoints:
            c.add(
                f"rpdo[{i}].send",
                f"{p.label} maps {', '.join(setpoints)}: a cyclic setpoint must be sent every cycle "
                '(send = "cycle"); a lost on_change frame would hold a stale target until the refresh',
            )
    needs: list[tuple[str, int, str]] = [
        ("rpdo", o.CONTROLWORD, "controlword is needed in an RPDO (the state machine runs from it)"),
        ("tpdo", o.STATUSWORD, "statusword is needed in a TPDO (the state machine runs from it)"),
        ("tpdo", o.POSITION_ACTUAL, "position_actual is needed in a TPDO"),
    ]
    if Mode.CSP in modes:
        needs.append(("rpdo", o.TARGET_POSITION, "target_position is needed in an RPDO for mode csp"))
    if Mode.CSV in modes or Mode.PROFILE_VELOCITY in modes:
        needs.append(("rpdo", o.TARGET_VELOCITY, "target_velocity is needed in an RPDO for modes csv/pv"))
    if len(modes) > 1:
        switch_rpdo = "modes_of_operation is needed in an RPDO to switch modes without SDO"
        switch_tpdo = "modes_of_operation_display is needed in a TPDO to confirm a mode switch"
        needs.append(("rpdo", o.MODES_OF_OPERATION, switch_rpdo))
        needs.append(("tpdo", o.MODES_OF_OPERATION_DISPLAY, switch_tpdo))
    for direction, index, rule in needs:
        if index not in (rx if direction == "rpdo" else tx):
            c.add(direction, rule)
