"""CiA 402 drive profiles (``profiles/drives/*.toml`` with ``protocol = "cia402"``).

Pure: reads TOML only, imports no protocol library.  :func:`load_drive_profile` checks
every key and collects every problem into one :class:`ProfileError` (file, ``table.key``,
rule) before any bus traffic, with the wording of
:class:`~hobsync.controller.config.collector.Collector`.  The format is documented in
``profiles/drives/README.md``.

PDO objects are given by name (see :data:`OBJECT_NAMES`) or as ``"0xIIII:SS/BITS"``
(index, sub-index, size in bits), e.g. ``"0x6040:00/16"``.
"""

from __future__ import annotations

import configparser
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hobsync.controller.config.collector import REQUIRED, Collector, Key, Range, Values, read_toml
from hobsync.drivers.base import Mode

from . import objects as o

PROTOCOL = "cia402"

#: Object names usable in PDO lists -> (index, sub-index, bits, signed).
OBJECT_NAMES: dict[str, tuple[int, int, int, bool]] = {
    "controlword": (o.CONTROLWORD, 0, 16, False),
    "statusword": (o.STATUSWORD, 0, 16, False),
    "modes_of_operation": (o.MODES_OF_OPERATION, 0, 8, True),
    "modes_of_operation_display": (o.MODES_OF_OPERATION_DISPLAY, 0, 8, True),
    "error_code": (o.ERROR_CODE, 0, 16, False),
    "position_actual": (o.POSITION_ACTUAL, 0, 32, True),
    "velocity_actual": (o.VELOCITY_ACTUAL, 0, 32, True),
    "target_position": (o.TARGET_POSITION, 0, 32, True),
    "target_velocity": (o.TARGET_VELOCITY, 0, 32, True),
    "velocity_offset": (o.VELOCITY_OFFSET, 0, 32, True),
    "following_error_actual": (o.FOLLOWING_ERROR_ACTUAL, 0, 32, True),
    "position_demand": (o.POSITION_DEMAND, 0, 32, True),
    "quick_stop_deceleration": (o.QUICK_STOP_DECELERATION, 0, 32, False),
}
#: Setpoints the drive interpolates every cycle: only in ``send = "cycle"`` RPDOs.
CYCLIC_SETPOINTS = (o.TARGET_POSITION, o.TARGET_VELOCITY, o.VELOCITY_OFFSET)
_BY_INDEX = {(i, s): name for name, (i, s, _b, _sg) in OBJECT_NAMES.items()}

MODE_NAMES: dict[str, Mode] = {
    "csp": Mode.CSP,
    "csv": Mode.CSV,
    "pv": Mode.PROFILE_VELOCITY,
    "homing": Mode.HOMING,
}
#: Objects a mode needs mapped in an RPDO (index -> profile object name).
MODE_RPDO_OBJECTS: dict[Mode, dict[int, str]] = {
    Mode.CSP: {o.TARGET_POSITION: "target_position"},
    Mode.CSV: {o.TARGET_VELOCITY: "target_velocity"},
    Mode.PROFILE_VELOCITY: {o.TARGET_VELOCITY: "target_velocity"},
    Mode.HOMING: {},
}

_RAW = re.compile(r"^0x([0-9A-Fa-f]{4}):(?:0x)?([0-9A-Fa-f]{1,2})/(8|16|32)$")


@dataclass(frozen=True)
class PdoObject:
    index: int
    subindex: int
    bits: int
    name: str  #: our name, or ``"0xIIII:SS"`` for an unnamed object

    def __str__(self) -> str:
        return f"{self.name} (0x{self.index:04X}:{self.subindex:02X}/{self.bits})"


#: ``send`` values of an RPDO: every cycle, or only when its content changes (plus a refresh).
SEND_MODES = ("cycle", "on_change")
REFRESH_CYCLES_DEFAULT = 50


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
_TOP = {"protocol", "name", "eds", "drive", "options", "heartbeat", "monitor", "rpdo", "tpdo"}
_DRIVE = {"modes", "min_cycle_s", "position_bits", "homing_method"}
_OPTIONS = {
    "quick_stop_option",
    "fault_reaction_option",
    "abort_connection_option",
    "following_error_window_counts",
    "quick_stop_deceleration_counts_per_s2",
}
_HEARTBEAT = {"drive_producer_ms", "drive_consumer_ms", "master_producer_ms", "master_consumer_ms"}
_MONITOR = {"tpdo_stale_cycles", "enable_timeout_s", "boot_timeout_s"}
_PDO = {"number", "transmission", "objects", "send", "refresh_cycles"}
TPDO_RATE_RULE = "only for [[rpdo]]: a TPDO's rate is its transmission type (N-th SYNC)"
REFRESH_RULE = 'only with send = "on_change" (a "cycle" RPDO goes out every cycle)'


def _int(
    c: Collector, t: dict[str, Any], prefix: str, key: str, lo: int, hi: int, default: Any = REQUIRED
) -> int:
    """An integer key in [lo, hi]; after a problem (reported) ``lo`` stands in, so the
    rules between keys still run."""
    value = c.integer(t, prefix, key, lo, hi, default)
    return lo if value is None else int(value)


def _num(c: Collector, t: dict[str, Any], prefix: str, key: str, hi: float, default: float) -> float:
    """A number in (0, hi]; after a problem (reported) the default stands in."""
    value = c.number(t, prefix, key, Range(0.0, hi, lo_open=True), default)
    return default if value is None else float(value)


def load_drive_profile(path: str | Path) -> Cia402Profile:
    """Read and fully validate a CiA 402 drive profile.

    :raises ProfileError: listing every problem (file, ``table.key``, rule).
    """
    file = str(path)
    data = read_toml(path, file)
    c = Collector(file)
    c.unknown("", data, _TOP)
    c.get(data, "", "protocol", Key("str", rule=Values((PROTOCOL,))))
    name = c.get(data, "", "name", Key("str", required=False, default=Path(file).stem)) or Path(file).stem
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
    eds = c.get(data, "", "eds", Key("str", doc="the EDS file name, relative to this profile"))
    if eds is None:
        return ""
    if not eds:
        c.add("eds", "must be the EDS file name, relative to this profile, got ''")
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
    c.unknown("drive", drive, _DRIVE)
    modes: set[Mode] = set()
    raw_modes = c.get(drive, "drive", "modes", Key("str_list", required=False, default=["csp"]))
    if raw_modes is not None and not raw_modes:
        c.add("drive.modes", f"must list at least one mode of {', '.join(MODE_NAMES)}, got []")
    for m in raw_modes or []:
        if c.value("drive.modes", m, Key("str", choices=tuple(MODE_NAMES))) is not None:
            modes.add(MODE_NAMES[m])
    return modes, {
        "min_cycle_s": _num(c, drive, "drive", "min_cycle_s", 1.0, 0.001),
        "position_bits": _int(c, drive, "drive", "position_bits", 32, 32, 32),
        "homing_method": _int(c, drive, "drive", "homing_method", -128, 127, 35),
    }


def _options(c: Collector, opts: dict[str, Any]) -> dict[str, int]:
    c.unknown("options", opts, _OPTIONS)
    return {
        "quick_stop_option": _int(c, opts, "options", "quick_stop_option", 0, 8, 6),
        "fault_reaction_option": _int(c, opts, "options", "fault_reaction_option", 0, 4, 2),
        "abort_connection_option": _int(c, opts, "options", "abort_connection_option", 0, 3, 1),
        "following_error_window_counts": _int(
            c, opts, "options", "following_error_window_counts", 1, o.UINT32_MAX, 1 << 19
        ),
        "quick_stop_deceleration_counts_per_s2": _int(
            c, opts, "options", "quick_stop_deceleration_counts_per_s2", 0, o.UINT32_MAX, 0
        ),
    }


def _heartbeat(c: Collector, hb: dict[str, Any]) -> dict[str, int]:
    c.unknown("heartbeat", hb, _HEARTBEAT)
    dp = _int(c, hb, "heartbeat", "drive_producer_ms", 1, o.UINT16_MAX, 50)
    dc = _int(c, hb, "heartbeat", "drive_consumer_ms", 1, o.UINT16_MAX, 150)
    mp = _int(c, hb, "heartbeat", "master_producer_ms", 1, o.UINT16_MAX, 50)
    mc = _int(c, hb, "heartbeat", "master_consumer_ms", 1, o.UINT16_MAX, 150)
    if mc <= dp:
        c.add("heartbeat.master_consumer_ms", f"must exceed drive_producer_ms ({dp}), got {mc}")
    if dc <= mp:
        c.add("heartbeat.drive_consumer_ms", f"must exceed master_producer_ms ({mp}), got {dc}")
    return {
        "drive_producer_ms": dp,
        "drive_consumer_ms": dc,
        "master_producer_ms": mp,
        "master_consumer_ms": mc,
    }


def _monitor(c: Collector, mon: dict[str, Any]) -> dict[str, Any]:
    c.unknown("monitor", mon, _MONITOR)
    return {
        "tpdo_stale_cycles": _int(c, mon, "monitor", "tpdo_stale_cycles", 1, 1000, 3),
        "enable_timeout_s": _num(c, mon, "monitor", "enable_timeout_s", 60.0, 1.0),
        "boot_timeout_s": _num(c, mon, "monitor", "boot_timeout_s", 60.0, 1.0),
    }


def _parse_object(c: Collector, key: str, item: object) -> PdoObject | None:
    if not isinstance(item, str):
        c.add(key, f"must be an object name or '0xIIII:SS/BITS', got {item!r}")
        return None
    if item in OBJECT_NAMES:
        index, sub, bits, _signed = OBJECT_NAMES[item]
        return PdoObject(index, sub, bits, item)
    m = _RAW.match(item)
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
        c.unknown(prefix, t, _PDO)
        number = _int(c, t, prefix, "number", 1, 4)
        if number in numbers:
            c.add(f"{prefix}.number", f"{direction.upper()}{number} is defined twice")
        numbers.add(number)
        trans = _int(c, t, prefix, "transmission", 1, 240, 1)
        send, refresh = _parse_send(c, t, prefix, direction)
        objs_raw = t.get("objects")
        objects: list[PdoObject] = []
        if "objects" not in t:
            c.add(f"{prefix}.objects", "missing required key")
        elif not isinstance(objs_raw, list) or not objs_raw:
            c.add(f"{prefix}.objects", f"must be a non-empty list of objects, got {objs_raw!r}")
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
        for key in ("send", "refresh_cycles"):
            if key in t:
                c.add(f"{prefix}.{key}", TPDO_RATE_RULE)
        return "cycle", REFRESH_CYCLES_DEFAULT
    send = c.get(t, prefix, "send", Key("str", required=False, default="cycle", choices=SEND_MODES))
    send = send or "cycle"
    refresh = _int(c, t, prefix, "refresh_cycles", 2, 10_000, REFRESH_CYCLES_DEFAULT)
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
