"""The declared keys of a CiA 402 drive profile (``profiles/drives/*.toml`` with
``protocol = "cia402"``): one source of truth for the loader
(:func:`hobsync.drivers.cia402.profile.load_drive_profile`) and the JSON Schema of
``hobsync schema drive`` (:mod:`hobsync.controller.config.schema`, through
:meth:`Cia402Plugin.profile_layout <hobsync.drivers.cia402.plugin.Cia402Plugin.profile_layout>`).

Pure data: imports the collector's declarations and the object numbers, no protocol
library.  Each :class:`~hobsync.controller.config.collector.Key` carries its type, its
default, its rule (a named :class:`~hobsync.controller.config.collector.Rule` with its
bounds), its unit and a line of documentation; :data:`LAYOUT` puts the tables together
and names every check only the loader makes (:data:`LOADER_ONLY`).
"""

from __future__ import annotations

from hobsync.controller.config.collector import Key, Layout, ListOf, NonEmpty, Range, Table, Values, optional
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
    "digital_inputs": (o.DIGITAL_INPUTS, 0, 32, False),
    "quick_stop_deceleration": (o.QUICK_STOP_DECELERATION, 0, 32, False),
}
#: an object by number, ``"0xIIII:SS/BITS"`` (a Python and JSON Schema regex, matched whole)
RAW_OBJECT = r"0x([0-9A-Fa-f]{4}):(?:0x)?([0-9A-Fa-f]{1,2})/(8|16|32)"

MODE_NAMES: dict[str, Mode] = {
    "csp": Mode.CSP,
    "csv": Mode.CSV,
    "pv": Mode.PROFILE_VELOCITY,
    "homing": Mode.HOMING,
}

#: ``send`` values of an RPDO: every cycle, or only when its content changes (plus a refresh).
SEND_MODES = ("cycle", "on_change")
REFRESH_CYCLES_DEFAULT = 50

MS = Range(1, o.UINT16_MAX)  #: heartbeat periods and timeouts, ms (UNSIGNED16 objects)
SECONDS = Range(0.0, 60.0, lo_open=True)  #: monitor timeouts, s

TOP_KEYS: dict[str, Key] = {
    "protocol": Key("str", rule=Values((PROTOCOL,)), doc="selects this format (the cia402 driver)"),
    "name": Key("str", required=False, doc="shown in messages; default: the file name without .toml"),
    "eds": Key(
        "str",
        rule=NonEmpty("be the EDS file name, relative to this profile"),
        doc="the drive's EDS (CiA 306), relative to this profile or absolute",
    ),
}

DRIVE_KEYS: dict[str, Key] = {
    "modes": optional(
        "str_list",
        ["csp"],
        ListOf(tuple(MODE_NAMES), "", 1, what=f"list at least one mode of {', '.join(MODE_NAMES)}"),
        doc="modes the axis may use (pv: profile velocity)",
    ),
    "min_cycle_s": optional(
        "float",
        0.001,
        Range(0.0, 1.0, lo_open=True),
        unit="s",
        doc="shortest SYNC period the drive accepts",
    ),
    "position_bits": optional("int", 32, Range(32, 32), unit="bits", doc="width of 0x6064 (wraps)"),
    "homing_method": optional("int", 35, Range(-128, 127), doc="0x6098"),
}

OPTIONS_KEYS: dict[str, Key] = {
    "quick_stop_option": optional("int", 6, Range(0, 8), doc="0x605A (5..8 stay in QUICK STOP ACTIVE)"),
    "fault_reaction_option": optional("int", 2, Range(0, 4), doc="0x605E"),
    "abort_connection_option": optional(
        "int",
        1,
        Range(0, 3),
        doc="0x6007: 0 none, 1 fault, 2 disable voltage, 3 quick stop",
    ),
    "following_error_window_counts": optional(
        "int", 1 << 19, Range(1, o.UINT32_MAX), unit="counts", doc="0x6065"
    ),
    "quick_stop_deceleration_counts_per_s2": optional(
        "int",
        0,
        Range(0, o.UINT32_MAX),
        unit="counts/s^2",
        doc="0x6085 written by SDO at configure (0: leave the drive's own)",
    ),
}


def _ms(default: int, doc: str) -> Key:
    return optional("int", default, MS, unit="ms", doc=doc)


def _seconds(doc: str) -> Key:
    return optional("float", 1.0, SECONDS, unit="s", doc=doc)


HEARTBEAT_KEYS: dict[str, Key] = {
    "drive_producer_ms": _ms(50, "0x1017: the drive's heartbeat period"),
    "drive_consumer_ms": _ms(150, "0x1016: the drive applies 0x6007 after this silence of the master"),
    "master_producer_ms": _ms(50, "the master's heartbeat period"),
    "master_consumer_ms": _ms(150, "the master faults the axis after this silence of the drive"),
}

MONITOR_KEYS: dict[str, Key] = {
    "tpdo_stale_cycles": optional(
        "int", 3, Range(1, 1000), unit="cycles", doc="TPDO older than this: STALE_DATA + DriveTimeout"
    ),
    "enable_timeout_s": _seconds("activate() to OPERATION ENABLED"),
    "boot_timeout_s": _seconds("wait for the first heartbeat after configuration"),
}

#: the keys of a ``[[tpdo]]`` table (a TPDO's rate is its transmission type)
TPDO_KEYS: dict[str, Key] = {
    "number": Key("int", rule=Range(1, 4), doc="PDO number (0x1400/0x1800 + number - 1)"),
    "transmission": optional(
        "int",
        1,
        Range(1, 240),
        doc="synchronous transmission type: a TPDO every N-th SYNC; an RPDO applied at the next SYNC",
    ),
    "objects": Key(
        "str_list",
        rule=ListOf(tuple(OBJECT_NAMES), RAW_OBJECT, 1, "be a non-empty list of objects"),
        doc="object names or '0xIIII:SS/BITS', at most 64 bits",
    ),
}
#: the keys of an ``[[rpdo]]`` table: a TPDO's and how often the master sends it
RPDO_KEYS: dict[str, Key] = {
    **TPDO_KEYS,
    "send": optional(
        "str",
        "cycle",
        choices=SEND_MODES,
        doc="every cycle, or in the cycle its content changes and every refresh_cycles",
    ),
    "refresh_cycles": optional(
        "int",
        REFRESH_CYCLES_DEFAULT,
        Range(2, 10_000),
        unit="cycles",
        doc='re-send period of a send = "on_change" RPDO',
    ),
}

#: what the loader checks beyond the declared keys (JSON Schema cannot: other files,
#: several keys, the PDO mapping as a whole)
LOADER_ONLY: tuple[str, ...] = (
    "eds: the file exists (relative to this profile) and is an EDS: an INI file with "
    "[FileInfo] or [DeviceInfo] and the objects 0x1000, 0x6040 and 0x6041; at configure the "
    "driver also checks that it has every object the modes and the mapping need (PDO-mappable, "
    "the same size)",
    "heartbeat: master_consumer_ms > drive_producer_ms and drive_consumer_ms > "
    "master_producer_ms (cross-key)",
    "rpdo/tpdo objects: a '0xIIII:SS/BITS' object at the index of a named one has its size; "
    "at most 64 bits per PDO; each PDO number once per direction; each object mapped once "
    "per direction",
    'rpdo.refresh_cycles only with send = "on_change" (cross-key)',
    "the PDO mapping (cross-table): controlword in an RPDO; statusword and position_actual "
    "in a TPDO with transmission = 1; target_position for csp, target_velocity for csv/pv; "
    "with several modes modes_of_operation in an RPDO and modes_of_operation_display in a "
    "TPDO; the cyclic setpoints (target_position, target_velocity, velocity_offset) only "
    'in send = "cycle" RPDOs, and at least one such RPDO',
)

LAYOUT = Layout(
    title="hobsync CiA 402 drive profile",
    source=__name__,
    keys=TOP_KEYS,
    tables={
        "drive": Table(DRIVE_KEYS),
        "options": Table(OPTIONS_KEYS, doc="written by SDO at configure, read back"),
        "heartbeat": Table(HEARTBEAT_KEYS),
        "monitor": Table(MONITOR_KEYS),
        "rpdo": Table(RPDO_KEYS, "array", required=True, min_size=1, doc="[[rpdo]]: master -> drive"),
        "tpdo": Table(TPDO_KEYS, "array", required=True, min_size=1, doc="[[tpdo]]: drive -> master"),
    },
    loader_only=LOADER_ONLY,
)
