"""The declared keys of a Modbus register map (``profiles/drives/*.toml`` with
``protocol = "modbus"``): one source of truth for the loader
(:func:`hobsync.drivers.modbus.regmap.load_register_map`) and the JSON Schema of
``hobsync schema regmap`` (:mod:`hobsync.controller.config.schema`, through
:meth:`ModbusPlugin.profile_layout <hobsync.drivers.modbus.plugin.ModbusPlugin.profile_layout>`).

Pure data: imports the collector's declarations and the Modbus numbers, no protocol
library.  :data:`LAYOUT` puts the tables together and names every check only the loader
makes (:data:`LOADER_ONLY`).
"""

from __future__ import annotations

from hobsync.controller.config.collector import (
    NON_NEGATIVE,
    POSITIVE,
    Key,
    Layout,
    Members,
    NonEmpty,
    Range,
    Table,
    Values,
    optional,
)
from hobsync.drivers.base import Mode

from .objects import (
    ADDRESS_MAX,
    CONTROL_OPTIONAL_ROLES,
    CONTROL_OPTIONAL_VALUES,
    CONTROL_REGISTER_ROLES,
    CONTROL_VALUES,
    DWORD_MAX,
    FC_READ_HOLDING,
    FC_WRITE_MULTIPLE,
    FC_WRITE_SINGLE,
    KNOWN_FUNCTION_CODES,
    PROTOCOL_MAX_READ_WORDS,
    PROTOCOL_MAX_WRITE_WORDS,
    TYPES,
    WORD_MAX,
    WORD_ORDERS,
)

PROTOCOL = "modbus"
#: the keys of ``[modes]`` and the mode each selects
MODE_KEYS: dict[str, Mode] = {"csv": Mode.CSV, "profile_velocity": Mode.PROFILE_VELOCITY}
#: an alarm code as ``int(code, 0)`` reads it: decimal, 0x / 0o / 0b, underscores between
#: digits (a Python and JSON Schema regex, matched whole)
ALARM_CODE = (
    r"[+-]?(?:0[xX](?:_?[0-9a-fA-F])+|0[oO](?:_?[0-7])+|0[bB](?:_?[01])+"
    r"|[1-9](?:_?[0-9])*|0(?:_?0)*)"
)


def _doc() -> Key:
    return Key("str", required=False, doc="documentation only")


def _seconds(default: float, rule: Range, doc: str) -> Key:
    return optional("float", default, rule, unit="s", doc=doc)


TOP_KEYS: dict[str, Key] = {
    "protocol": Key("str", rule=Values((PROTOCOL,)), doc="selects this format (the modbus driver)"),
}

DRIVE_KEYS: dict[str, Key] = {
    "name": Key("str", rule=NonEmpty(), doc="profile name"),
    "description": optional("str", "", doc="shown with the name"),
    "vendor": _doc(),
    "manual": _doc(),
    "notes": _doc(),
}

#: ``[access]``: what the drive (and its transport) accepts, in the order it is checked
ACCESS_KEYS: dict[str, Key] = {
    "function_codes": optional(
        "int_list",
        sorted(KNOWN_FUNCTION_CODES),
        Members(
            tuple(sorted(KNOWN_FUNCTION_CODES)),
            (
                ((FC_READ_HOLDING,), "read holding registers"),
                ((FC_WRITE_SINGLE, FC_WRITE_MULTIPLE), "write registers"),
            ),
            "function code(s)",
            "the driver uses",
        ),
        doc="function codes the drive supports",
    ),
    "max_read_words": optional(
        "int",
        16,
        Range(1, PROTOCOL_MAX_READ_WORDS),
        unit="words",
        doc="per FC03 request",
    ),
    "max_write_words": optional(
        "int",
        16,
        Range(1, PROTOCOL_MAX_WRITE_WORDS),
        unit="words",
        doc="per FC16 request",
    ),
    "retries": optional(
        "int",
        2,
        Range(0, 10),
        doc="extra attempts for reads and idempotent writes (never for the others)",
    ),
    "stale_limit_cycles": optional(
        "int",
        3,
        Range(1, 1000),
        unit="cycles",
        doc="feedback older than this is a DriveTimeout",
    ),
    "response_timeout_s": _seconds(0.2, POSITIVE, "per attempt"),
    "min_cycle_s": _seconds(0.002, POSITIVE, "shortest cycle the drive accepts setpoints at"),
    "inter_frame_silence_s": _seconds(
        0.0, NON_NEGATIVE, "RTU: silence before and after every message (Delta: 0.010)"
    ),
    "turnaround_s": _seconds(
        0.0, NON_NEGATIVE, "the drive's processing time per request, for the cycle estimate"
    ),
}

#: ``[registers.NAME]``: one holding register (16-bit) or register pair (32-bit)
REGISTER_KEYS: dict[str, Key] = {
    "address": Key("int", rule=Range(0, ADDRESS_MAX), doc="protocol address of the first word"),
    "type": Key("str", choices=tuple(TYPES), doc="u16, i16: one word; u32, i32, f32: two"),
    "scale": optional(
        "float",
        1.0,
        POSITIVE,
        unit="drive units per raw unit",
        doc="value = raw * scale",
    ),
    "word_order": optional(
        "str",
        "high_first",
        choices=WORD_ORDERS,
        doc="32-bit only: which word sits at address",
    ),
    "read_only": optional("bool", False, doc="the driver never writes it"),
    "idempotent": optional("bool", False, doc="writing the same value twice is harmless: retried"),
    "checked": Key("bool", required=False, doc="documentation: verified against the manual"),
    "note": _doc(),
}

#: the roles of ``[control]`` (each names a ``[registers]`` table) and its values (a
#: value is at most 0xFFFF when its register is 16-bit: the loader checks)
_ROLE_DOCS = {
    "control": "register written to command the power stage (writable)",
    "status": "register with the power-stage and fault bits, read every cycle",
    "velocity_target": "velocity setpoint register, counts/s after scaling (writable)",
    "position_actual": "position feedback register, counts after scaling",
    "alarm": "alarm / fault-code register (non-zero: a fault)",
    "mode": "operating-mode register, written at activate (writable)",
    "velocity_actual": "velocity feedback register",
}
_VALUE_DOCS = {
    "enable_value": "written to control to enable",
    "disable_value": "written to control to disable",
    "fault_reset_value": "written to control to reset a fault",
    "enabled_mask": "status bits all set while the power stage is on (at least one bit)",
    "fault_mask": "status bits of which any set is a fault",
    "quick_stop_value": "written to control for a quick stop",
}
CONTROL_KEYS: dict[str, Key] = {
    **{
        role: Key("str", required=role in CONTROL_REGISTER_ROLES, doc=_ROLE_DOCS[role])
        for role in CONTROL_REGISTER_ROLES + CONTROL_OPTIONAL_ROLES
    },
    **{
        key: Key(
            "int",
            required=key in CONTROL_VALUES,
            rule=Range(1 if key == "enabled_mask" else 0, DWORD_MAX),
            doc=_VALUE_DOCS[key],
        )
        for key in CONTROL_VALUES + CONTROL_OPTIONAL_VALUES
    },
}

MODES_KEYS: dict[str, Key] = {
    "csv": Key("int", required=False, rule=Range(0, WORD_MAX), doc="mode register value: setpoint at once"),
    "profile_velocity": Key(
        "int", required=False, rule=Range(0, WORD_MAX), doc="mode register value: the drive ramps"
    ),
}

#: what the loader checks beyond the declared keys (references between tables, the
#: register layout, several keys)
LOADER_ONLY: tuple[str, ...] = (
    "registers: no two overlap; a 32-bit register needs two addresses (not at 0xFFFF); "
    "none is wider than access.max_read_words; word_order only on a 32-bit register; "
    "idempotent not on a read-only register (cross-key)",
    "control: every role names a [registers] table; the written roles (control, mode, "
    "velocity_target) name writable registers; a value is at most 0xFFFF when its register "
    "(control, or status for the masks) is 16-bit; disable_value differs from enable_value",
    "modes: several modes need control.mode (cross-table)",
    "init: every key names a writable register and its value fits the register's type and "
    "scale (cross-table)",
)

LAYOUT = Layout(
    title="hobsync Modbus register map",
    source=__name__,
    keys=TOP_KEYS,
    tables={
        "drive": Table(DRIVE_KEYS, required=True),
        "access": Table(ACCESS_KEYS, required=True, doc="what the drive accepts per request and cycle"),
        "registers": Table(
            REGISTER_KEYS, "named", required=True, min_size=1, doc="[registers.NAME]: any name"
        ),
        "control": Table(CONTROL_KEYS, required=True, doc="which registers and values command the drive"),
        "modes": Table(MODES_KEYS, required=True, min_size=1, doc="mode register value per supported mode"),
        "init": Table(
            shape="map",
            value=Key("float", doc="written at configure, in file order, and read back"),
            doc="REGISTER = value",
        ),
        "alarms": Table(
            shape="map",
            names=ALARM_CODE,
            value=Key("str", doc="the alarm's text in messages"),
            doc='"code" = "text", the code decimal or 0x...',
        ),
    },
    loader_only=LOADER_ONLY,
)
