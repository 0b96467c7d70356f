"""JSON Schema (draft 2020-12) of the gear, hob, machine and job profiles, generated from
the declared keys of :mod:`hobsync.controller.config.keys`: the same source of truth as
the validation and the README key tables (:mod:`hobsync.controller.config.describe`).
Also of the drive profiles of the protocol packages, kind ``drive`` (CiA 402,
:mod:`hobsync.drivers.cia402.keys`) and ``regmap`` (Modbus register maps,
:mod:`hobsync.drivers.modbus.keys`), generated from the
:class:`~hobsync.controller.config.collector.Layout` their loaders validate with, which
the driver's entry point gives (``DriverFactory.profile_layout``, through the registry:
the config layer imports no protocol package, and no protocol library is imported).

What a schema checks, per key: the JSON type, the choices (``enum``), the bounds of a
:class:`~hobsync.controller.config.collector.Range` (``minimum`` / ``exclusiveMinimum``
...), the allowed values of a :class:`~hobsync.controller.config.collector.Values`; per
table: the required keys and no unknown key (``additionalProperties: false``).  A rule
class it cannot express is *not* pretended: the key's description says hobsync checks it.

Names that are data (``[buses.NAME]``, ``[registers.NAME]``, ``[init]``, ``[alarms]``)
take a schema for every name (``additionalProperties``, and ``propertyNames`` for a
pattern) instead of ``false``.

A profile that ``extends`` another is checked as written: its values and keys, but not
the required keys (the merged profile has them, which only hobsync can see).  Arrays of
tables (``[[cuts]]``) replace the base's, so their items are always complete.

Everything that needs more than one key, another file or the machine stays in hobsync
(``hobsync check``); each schema names those rules in its top-level ``description``.

``hobsync schema KIND`` prints one (:mod:`hobsync.controller.cli.schema`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hobsync.drivers import registry

from .collector import Key, Layout, ListOf, Members, NonEmpty, Range, Rule, Table, Values
from .keys import (
    AXIS_KEYS,
    BUS_KEYS,
    CROWNING_KEYS,
    CUT_KEYS,
    CUT_SPEED_KEYS,
    DIAGONAL_KEYS,
    GEAR_KEYS,
    HELICAL_KEYS,
    HOB_KEYS,
    HOB_SIZE_KEYS,
    JOB_KEYS,
    MACHINE_KEYS,
    MONITOR_KEYS,
    OVERRIDE_KEYS,
    PROBE_KEYS,
    SHIFT_KEYS,
    TAPER_KEYS,
)
from .model import AXIS_LETTERS, REQUIRED_AXES, ROTARY_AXES

DIALECT = "https://json-schema.org/draft/2020-12/schema"
BASE_ID = "https://hobsync.invalid/schema/"
#: the profile kinds of hobsync itself (keys.py)
PROFILE_KINDS = ("gear", "hob", "machine", "job")
#: the profile kinds of the drivers: kind -> the driver (entry point) that declares it
DRIVER_KINDS = {"drive": "cia402", "regmap": "modbus"}
KINDS = (*PROFILE_KINDS, *DRIVER_KINDS)

_TYPES: dict[str, dict[str, Any]] = {
    "int": {"type": "integer"},
    "float": {"type": "number"},
    "str": {"type": "string"},
    "bool": {"type": "boolean"},
    "int_pair": {
        "type": "array",
        "items": {"type": "integer", "minimum": 1},
        "minItems": 2,
        "maxItems": 2,
    },
    "table": {"type": "object"},
    "str_list": {"type": "array", "items": {"type": "string"}},
    "int_list": {"type": "array", "items": {"type": "integer"}},
}

#: what the kinds with ``extends`` leave to hobsync
_EXTENDS = (
    "extends: the base profile (a built-in name or a path relative to this file) is "
    "found, reference cycles are refused and the merged profile is checked; a table with "
    "extends need not repeat the required keys here",
)
#: what every kind leaves to hobsync: the limits of JSON and of JSON Schema
_JSON_LIMITS = (
    "finite numbers: hobsync refuses TOML's nan and inf; JSON has neither, and JSON "
    "Schema bounds refuse inf (where a number has a bound on that side) but not nan",
    "integers: hobsync refuses a TOML float with a zero fraction (30.0) for an integer key; "
    "JSON Schema's integer type accepts it",
)

#: the rules of each kind that only hobsync checks (cross-key, references, the machine)
SERVER_SIDE: dict[str, tuple[str, ...]] = {
    "gear": (
        "gear.helix_angle_deg must be >= 0 (the hand is gear.hand)",
        "gear.root_diameter_mm must be in (0, tip diameter), with the tip and root "
        "diameters defaulted from module, teeth, helix angle and profile shift",
        "the drawing's target: span_target_mm or over_balls_target_mm, not both; deviations "
        "both or neither, upper >= lower, each only with its target; ball_diameter_mm with "
        "over_balls_target_mm; span_teeth below teeth; the aim within 0.25 m_n of X from the "
        "zero-backlash value",
    ),
    "hob": (
        "hob.outside_diameter_mm must be larger than the pitch diameter (given, or from "
        "the lead angle: d0 = starts x module / sin(lead_angle_deg))",
        "starts x module / pitch diameter must be in (0, 1): a real lead angle",
        "hob.lead_angle_deg, if given, must agree with asin(starts x module / pitch "
        "diameter) within 1 arcmin",
    ),
    "machine": (
        "axes.L.bus must name a [buses.NAME] table (reference)",
        "axes.L.drive must resolve to a drive profile (a built-in name or a relative path), "
        "which its protocol's loader validates (reference)",
        "axes.L.min_position must be below axes.L.max_position",
        "monitor: sync_fine_um < sync_coarse_um < sync_retract_um",
        "machine rules (rules.machine_problems): every bus names an installed driver that "
        "accepts its spec and, with simulate, has a simulator; every address is one of its "
        "protocol; every drive profile is of the bus's protocol, offers a cyclic mode and "
        "supports cycle_ms",
        "axis rules (rules.axis_problems): encoder resolution per revolution or mm, "
        "max_speed within the drives' INT32 velocities, a rotary axis turns less than "
        "90 deg per cycle",
    ),
    "job": (
        "job.gear, job.hob and job.machine must resolve (a built-in name or a relative "
        "path) and each must be a valid profile of its kind (reference)",
        "the merged job (with extends) needs at least one [[cuts]] table",
        "the mesh: the hob must fit the gear (hobbing relation, normal base pitches)",
        "cuts[i].depth_mm at most 1.5 x the tooth depth; cuts must not get shallower",
        "job-vs-machine rules (rules.job_problems): the blank, crowning and taper, the hob "
        "shift within the hob's length, the pass time, speeds and feeds within the axes' "
        "max_speed, the travel of every axis within its soft limits, a Y axis for a shift "
        "or diagonal hobbing",
        "[shift]: the keys its strategy uses (step_mm, every_parts) and no others, not "
        "together with job.shift_between_parts_mm, diagonal needs a [diagonal] table, a step "
        "within the hob's usable length and the window within the Y soft limits",
    ),
}


def rule_schema(rule: Rule, kind: str = "") -> tuple[dict[str, Any], str]:
    """The JSON Schema keywords of ``rule`` (on a key of ``kind``) and a note for the
    description: empty when the keywords say it all, else what hobsync checks beyond them."""
    if isinstance(rule, NonEmpty):
        return {"minLength" if kind == "str" else "minItems": 1}, ""
    if isinstance(rule, ListOf):
        item: dict[str, Any] = {"enum": list(rule.names)}
        if rule.pattern:
            item = {"anyOf": [item, {"type": "string", "pattern": f"^(?:{rule.pattern})$"}]}
        return {"items": item, **({"minItems": rule.min_items} if rule.min_items else {})}, ""
    if isinstance(rule, Members):
        needs = [{"contains": {"enum": list(group)}} for group, _why in rule.needs]
        return {"items": {"enum": list(rule.allowed)}, **({"allOf": needs} if needs else {})}, rule.describe()
    if isinstance(rule, Range):
        out: dict[str, Any] = {}
        if rule.lo is not None:
            out["exclusiveMinimum" if rule.lo_open else "minimum"] = rule.lo
        if rule.hi is not None:
            out["exclusiveMaximum" if rule.hi_open else "maximum"] = rule.hi
        return out, rule.note
    if isinstance(rule, Values):
        return {"enum": list(rule.allowed)}, ""
    return {}, f"checked by hobsync only, not by this schema: must be {rule.describe()}"


def key_schema(name: str, spec: Key) -> dict[str, Any]:
    """One key: title (with the unit), description (the doc), type, choices, bounds, default."""
    keywords, note = rule_schema(spec.rule, spec.kind) if spec.rule is not None else ({}, "")
    notes = [n for n in (spec.doc, note) if n]
    out: dict[str, Any] = {"title": f"{name} ({spec.unit})" if spec.unit else name}
    if notes:
        out["description"] = "; ".join(notes)
    out.update(_TYPES[spec.kind])
    if spec.choices is not None:
        out["enum"] = list(spec.choices)
    out.update(keywords)
    if not spec.required and spec.default is not None:
        out["default"] = spec.default
    return out


def table_schema(keys: Mapping[str, Key], *, complete: bool = True) -> dict[str, Any]:
    """A table of declared keys; ``complete=False``: a table of a profile that extends
    another (no required keys: the merge may supply them)."""
    out: dict[str, Any] = {
        "type": "object",
        "properties": {name: key_schema(name, spec) for name, spec in keys.items()},
        "additionalProperties": False,
    }
    required = [name for name, spec in keys.items() if spec.required]
    if complete and required:
        out["required"] = required
    return out


def _axis_schema(letter: str, complete: bool) -> dict[str, Any]:
    """One ``[axes.L]`` table: the declared keys, the kind its letter has, the lead only
    (and always) on a linear axis."""
    out = table_schema(AXIS_KEYS, complete=complete)
    props = out["properties"]
    rotary = letter in ROTARY_AXES
    props["kind"] = {**props["kind"], "const": "rotary" if rotary else "linear"}
    if rotary:
        props["lead_mm"] = {"not": {}, "description": "only linear axes have a lead"}
    elif complete:
        out["required"] = [*out["required"], "lead_mm"]
    return out


def _document(tables: Mapping[str, dict[str, Any]], required: list[str]) -> dict[str, Any]:
    """A whole profile: its top-level tables, the required ones, no other table."""
    return {
        "type": "object",
        "properties": dict(tables),
        "required": required,
        "additionalProperties": False,
    }


def _gear_or_hob(table: str, keys: Mapping[str, Key], complete: bool) -> dict[str, Any]:
    """A gear's or a hob's table, with the key groups of a complete one: a helical gear's
    hand (helix angle other than 0), a hob's pitch diameter or lead angle."""
    t = table_schema(keys, complete=complete)
    if complete and table == "gear":
        t["if"] = {"properties": {"helix_angle_deg": {"not": {"const": 0}}}, "required": ["helix_angle_deg"]}
        t["then"] = {"required": list(HELICAL_KEYS)}
    if complete and table == "hob":
        t["anyOf"] = [{"required": [k]} for k in HOB_SIZE_KEYS]
    return _document({table: t}, [table])


def _machine(complete: bool) -> dict[str, Any]:
    buses: dict[str, Any] = {
        "type": "object",
        "description": "[buses.NAME]: any name; the axes refer to it",
        "additionalProperties": table_schema(BUS_KEYS, complete=complete),
    }
    axes: dict[str, Any] = {
        "type": "object",
        "description": f"[axes.L]: L one of {', '.join(AXIS_LETTERS)}; "
        f"{', '.join(ROTARY_AXES)} rotary, the others linear",
        "properties": {letter: _axis_schema(letter, complete) for letter in AXIS_LETTERS},
        "additionalProperties": False,
    }
    if complete:
        buses["minProperties"] = 1
        axes["required"] = list(REQUIRED_AXES)
    tables = {
        "machine": table_schema(MACHINE_KEYS, complete=complete),
        "buses": buses,
        "axes": axes,
        "monitor": table_schema(MONITOR_KEYS, complete=complete),
        "overrides": table_schema(OVERRIDE_KEYS, complete=complete),
        "probe": table_schema(PROBE_KEYS, complete=complete),
    }
    required = ["machine", "buses", "axes"] if complete else ["machine"]
    return _document(tables, required)


def _cut_schema() -> dict[str, Any]:
    """A ``[[cuts]]`` table: its keys, and exactly one of its speed keys."""
    return {**table_schema(CUT_KEYS), "oneOf": [{"required": [k]} for k in CUT_SPEED_KEYS]}


def _job(complete: bool) -> dict[str, Any]:
    tables = {
        "job": table_schema(JOB_KEYS, complete=complete),
        # an array replaces the base's: its tables are complete also in a profile that extends
        "cuts": {"type": "array", "minItems": 1, "items": _cut_schema()},
        "crowning": table_schema(CROWNING_KEYS, complete=complete),
        "taper": table_schema(TAPER_KEYS, complete=complete),
        "diagonal": table_schema(DIAGONAL_KEYS, complete=complete),
        "shift": table_schema(SHIFT_KEYS, complete=complete),
    }
    required = ["job", "cuts"] if complete else ["job"]
    return _document(tables, required)


def _variants(kind: str, complete: bool) -> dict[str, Any]:
    if kind == "gear":
        return _gear_or_hob("gear", GEAR_KEYS, complete)
    if kind == "hob":
        return _gear_or_hob("hob", HOB_KEYS, complete)
    if kind == "machine":
        return _machine(complete)
    return _job(complete)


# -- the drive profiles of the drivers: a declared Layout --------------------------------------
def shape_schema(name: str, table: Table) -> dict[str, Any]:
    """One top-level table of a :class:`Layout`, by its shape: a table, an array of
    tables, tables under any name, or values under any name."""
    size = "minItems" if table.shape == "array" else "minProperties"
    if table.shape == "table":
        out = table_schema(table.keys)
    elif table.shape == "array":
        out = {"type": "array", "items": table_schema(table.keys)}
    else:
        each = table_schema(table.keys) if table.value is None else key_schema(f"{name}.NAME", table.value)
        out = {"type": "object", "additionalProperties": each}
        if table.names:
            out["propertyNames"] = {"pattern": f"^(?:{table.names})$"}
    if table.min_size:
        out[size] = table.min_size
    if table.doc:
        out = {"description": table.doc, **out}
    return out


def layout_schema(layout: Layout) -> dict[str, Any]:
    """A whole profile declared as a :class:`Layout`: its top-level keys and tables, the
    required ones, nothing else."""
    props = {name: key_schema(name, spec) for name, spec in layout.keys.items()}
    props.update({name: shape_schema(name, table) for name, table in layout.tables.items()})
    required = [n for n, spec in layout.keys.items() if spec.required]
    required += [n for n, table in layout.tables.items() if table.required]
    return {"type": "object", "properties": props, "required": required, "additionalProperties": False}


def driver_layout(kind: str) -> Layout:
    """The declared layout of a driver's profile kind (:data:`DRIVER_KINDS`), from the
    driver's entry point (importing no protocol library)."""
    layout = registry.load(DRIVER_KINDS[kind]).profile_layout()
    if layout is None:
        raise ValueError(f"driver {DRIVER_KINDS[kind]!r} declares no profile layout")
    return layout


def description(kind: str) -> str:
    """The top-level description: what the schema is, and every rule left to hobsync."""
    if kind in DRIVER_KINDS:
        layout = driver_layout(kind)
        source, rules = layout.source, [*layout.loader_only, *_JSON_LIMITS]
        what = f"A {layout.title} (TOML)"
    else:
        source, rules = "hobsync.controller.config.keys", [*SERVER_SIDE[kind], *_EXTENDS, *_JSON_LIMITS]
        what = f"A hobsync {kind} profile (TOML)"
    lines = [
        f"{what}, generated from {source}. "
        "Checked here: types, choices, bounds, required keys, no unknown key or table. "
        "Checked only by hobsync (hobsync check), not by this schema:",
        *(f"- {r}" for r in rules),
    ]
    return "\n".join(lines)


def schema(kind: str) -> dict[str, Any]:
    """The JSON Schema 2020-12 of a ``gear``, ``hob``, ``machine`` or ``job`` profile, or
    of a ``drive`` (CiA 402) or ``regmap`` (Modbus) drive profile."""
    if kind not in KINDS:
        raise ValueError(f"unknown profile kind {kind!r} (known: {', '.join(KINDS)})")
    head = {"$schema": DIALECT, "$id": f"{BASE_ID}{kind}.json"}
    if kind in DRIVER_KINDS:
        layout = driver_layout(kind)
        return {**head, "title": layout.title, "description": description(kind), **layout_schema(layout)}
    return {
        **head,
        "title": f"hobsync {kind} profile",
        "description": description(kind),
        "type": "object",
        # a profile that extends another is checked as written, without its required keys
        "if": {"properties": {kind: {"required": ["extends"]}}, "required": [kind]},
        "then": {"$ref": "#/$defs/extending"},
        "else": {"$ref": "#/$defs/complete"},
        "$defs": {"complete": _variants(kind, True), "extending": _variants(kind, False)},
    }


__all__ = [
    "DIALECT",
    "DRIVER_KINDS",
    "KINDS",
    "PROFILE_KINDS",
    "SERVER_SIDE",
    "key_schema",
    "layout_schema",
    "rule_schema",
    "schema",
    "table_schema",
]
