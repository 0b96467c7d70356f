"""The JSON Schemas of the profiles (:mod:`hobsync.controller.config.schema`) against the
stock ``jsonschema`` validator and hobsync's own loader.

* every shipped gear, hob, machine and job profile is valid, and each schema is a valid
  draft 2020-12 schema;
* the same for the drive profiles of the drivers (``drive``: CiA 402, ``regmap``: Modbus
  register maps, generated from the Layout their loaders validate with): every shipped
  ``profiles/drives/*.toml``, known-bad ones, and a mutation test over the shipped ones
  with its own allowed disagreements (the loader-only rules, named in each description);
* every known-bad profile whose fault the schema can express fails both the schema and
  the loader; the ones it cannot express are listed below, each with its reason;
* a seeded mutation test: one value of a shipped profile changed (wrong type, bounds,
  unknown key or table, missing key or table, bad choice, nan, an integral float), then
  the verdicts of the schema and of the loader compared.  The only disagreements allowed
  are the rules hobsync keeps for itself (listed below with a reason each, and named in
  each schema's description); any other fails with the mutation shown;
* ``hobsync schema KIND`` prints the schema; an unknown kind exits 2 without a traceback.

Set ``HOBSYNC_SCHEMA_SEED`` to repeat a run with another seed.
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from jsonschema import Draft202012Validator

from hobsync.controller.config import keys as K
from hobsync.controller.config.collector import Key, Range, Values, read_toml
from hobsync.controller.config.profiles import (
    builtin_dir,
    load_gear,
    load_hob,
    load_job,
    load_machine,
)
from hobsync.controller.config.schema import DRIVER_KINDS, KINDS, PROFILE_KINDS, SERVER_SIDE, schema
from hobsync.controller.errors import ProfileError
from hobsync.drivers.cia402 import keys as CK
from hobsync.drivers.cia402.profile import load_drive_profile
from hobsync.drivers.modbus import keys as MK
from hobsync.drivers.modbus.regmap import load_register_map

HERE = Path(__file__).parent
FOLDERS = {"gear": "gears", "hob": "hobs", "machine": "machines", "job": "jobs"}
LOADERS = {
    "gear": load_gear,
    "hob": load_hob,
    "machine": load_machine,
    "job": load_job,
    "drive": load_drive_profile,
    "regmap": load_register_map,
}
SHIPPED = [(kind, p) for kind in PROFILE_KINDS for p in sorted(builtin_dir(FOLDERS[kind]).glob("*.toml"))]
SEED = int(os.environ.get("HOBSYNC_SCHEMA_SEED", "20250611"))
MUTATIONS = 600
BUDGET_S = 30.0  #: the whole mutation run (it takes a few seconds): a hang fails

#: the known-bad profiles the schema cannot refuse: a rule only hobsync checks
NOT_EXPRESSIBLE = {
    "hob-lead-angle-disagrees.toml": "cross-key: lead angle against asin(starts x module / pitch diameter)",
    "job-base-pitch.toml": "reference + mesh: the referenced gear's base pitch against the hob's",
    "job-cycle-a.toml": "extends chain: a reference cycle between two files",
    "job-pressure-angle-mismatch.toml": "reference + mesh: the referenced gear's pressure angle",
    "not-toml.toml": "not TOML: read_toml refuses the file before any schema applies",
}

#: schema accepts, loader refuses: allowed when *every* problem of the loader matches one of
#: these (reason, "table.key: rule" pattern); each is named in the schema's description
ALLOWED: tuple[tuple[str, str], ...] = (
    (
        "integral float for an integer key (JSON Schema's integer takes 30.0)",
        r": must be an integer, got float -?\d+\.0$",
    ),
    (
        "integral float in a reduction pair (JSON Schema's integer takes 1.0)",
        r"\.reduction: must be a pair of positive integers \[motor, axis\], got \[.*\d\.0\b.*\]$",
    ),
    ("nan (JSON has no nan; JSON Schema bounds do not refuse it)", r": must be a finite number, got nan$"),
    (
        "gear: helix angle sign (procedural, the hand is gear.hand)",
        r"^gear\.helix_angle_deg: must be >= 0; give the hand",
    ),
    (
        "gear: root diameter against the tip diameter (cross-key)",
        r"^gear\.root_diameter_mm: root diameter must be in \(0, tip diameter\)$",
    ),
    (
        "hob: outside diameter against pitch diameter (cross-key)",
        r"^hob\.outside_diameter_mm: must be larger than hob\.pitch_diameter_mm$",
    ),
    (
        "hob: no real lead angle (cross-key)",
        r"^hob\.pitch_diameter_mm: starts x module / pitch diameter = .*: no real lead angle$",
    ),
    ("hob: stated lead angle disagrees (cross-key)", r"^hob\.lead_angle_deg: .* deg disagrees with asin"),
    (
        "gear: the drawing target's forms and deviations (cross-key, across extends)",
        r"^gear\.(span|over_balls|ball)_\w+: (belongs to gear\.\w+, which is not given|give both gear\.|"
        r"upper deviation .* is below|required with gear\.|give span_target_mm or over_balls_target_mm)",
    ),
    (
        "gear: the drawing target against the gear (cross-key)",
        r"^gear\.(span_target_mm: aim .* asks dX|over_balls_target_mm: (aim .* asks dX|.*(ball|base circle))"
        r"|span_teeth: k = \d+ must be below the tooth count)",
    ),
    (
        "machine: soft limits min < max (cross-key)",
        r"^axes\.[A-Z]\.min_position: must be below max_position$",
    ),
    ("machine: sync windows must grow (cross-key)", r"^monitor\.sync_coarse_um: windows must grow"),
    ("machine rules: the protocol's address range", r"^axes\.[A-Z]\.address: "),
    (
        "machine rules: encoder resolution, INT32 velocity",
        r"^axes\.[A-Z]\.counts_per_rev: .*(at least \d+ .* are needed|INT32 velocity range)",
    ),
    ("machine rules: rotary turn per cycle", r"^axes\.[A-Z]\.max_speed: .* deg per .* cycle: at most"),
    (
        "machine rules: the drives' shortest cycle",
        r"^machine\.cycle_ms: .* is shorter than the .* ms the drive of axis",
    ),
    ("job: the mesh of gear and hob (reference + cross-file)", r"^job\.hob: "),
    (
        "job: cut depths against the tooth depth (reference + cross-key)",
        r"^cuts\[\d+\]\.depth_mm: .*(deeper than 1\.5 x the tooth depth|cuts must not get shallower)",
    ),
)
#: schema accepts, loader refuses, and load_job(machine_rules=False) accepts: the refusal is
#: all rules.job_problems (what the job asks of its machine: speeds, travel, hob shift...)
JOB_VS_MACHINE = "job-vs-machine rules (rules.job_problems)"

#: the tables of each kind and their declared keys ("*": any name / index)
TABLES: dict[str, dict[tuple[str, ...], dict[str, Key]]] = {
    "gear": {("gear",): K.GEAR_KEYS},
    "hob": {("hob",): K.HOB_KEYS},
    "machine": {
        ("machine",): K.MACHINE_KEYS,
        ("buses", "*"): K.BUS_KEYS,
        ("axes", "*"): K.AXIS_KEYS,
        ("monitor",): K.MONITOR_KEYS,
        ("overrides",): K.OVERRIDE_KEYS,
    },
    "job": {
        ("job",): K.JOB_KEYS,
        ("cuts", "*"): K.CUT_KEYS,
        ("crowning",): K.CROWNING_KEYS,
        ("taper",): K.TAPER_KEYS,
        ("diagonal",): K.DIAGONAL_KEYS,
    },
}
#: values of another type than the key's kind
WRONG: dict[str, list[Any]] = {
    "int": ["one", 30.5, True, [1], {"a": 1}, -0.5],
    "float": ["2.0", True, [2.0], {"a": 1}],
    "str": [5, 2.5, True, ["right"], {"a": "b"}],
    "bool": [1, 0, "true", 1.0],
    "int_pair": [[1], [1, 2, 3], [0, 1], [1, -1], [1.5, 1], "1:1", 1, [True, 1]],
    "str_list": ["csp", [1], [True], [["csp"]], {"a": "b"}, 5],
    "int_list": [[3.5], ["3"], 3, [True], "3,6", [3.0, 6]],
}


def _validator(kind: str) -> Draft202012Validator:
    s = schema(kind)
    Draft202012Validator.check_schema(s)
    return Draft202012Validator(s)


VALIDATORS = {kind: _validator(kind) for kind in KINDS}


def _schema_errors(kind: str, doc: Any) -> list[str]:
    return [f"{e.json_path}: {e.message}" for e in VALIDATORS[kind].iter_errors(doc)]


def _loader_problems(kind: str, path: Path, **kw: Any) -> list[str]:
    """The loader's verdict: [] accepted, else every problem as "table.key: rule"."""
    try:
        LOADERS[kind](path, **kw)
    except ProfileError as exc:
        return [f"{p.key}: {p.rule}" for p in exc.problems]
    return []


def _kind_of(doc: dict[str, Any]) -> str | None:
    return next((k for k in ("job", "gear", "hob", "machine") if k in doc), None)


# -- the schemas themselves -------------------------------------------------------------------
@pytest.mark.parametrize("kind", PROFILE_KINDS)
def test_schema_is_draft_2020_12_and_names_the_server_side_rules(kind: str) -> None:
    s = schema(kind)
    Draft202012Validator.check_schema(s)
    assert s["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert s["$id"] == f"https://hobsync.invalid/schema/{kind}.json"
    for rule in SERVER_SIDE[kind]:
        assert rule in s["description"]
    assert "extends" in s["description"] and "nan" in s["description"]
    json.dumps(s)  # plain JSON: no tuples, no nan


def _objects(node: Any) -> list[dict[str, Any]]:
    out = []
    if isinstance(node, dict):
        if node.get("type") == "object":
            out.append(node)
        for v in node.values():
            out += _objects(v)
    elif isinstance(node, list):
        for v in node:
            out += _objects(v)
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_every_table_refuses_unknown_keys(kind: str) -> None:
    s = schema(kind)
    objects = _objects(s["$defs"] if kind in PROFILE_KINDS else s)  # the root of a kind with extends: if/then
    assert len(objects) >= 4
    for obj in objects:
        extra = obj.get("additionalProperties")
        # a dict: the names are data ([buses.NAME], [registers.NAME], [init], [alarms])
        assert extra is False or isinstance(extra, dict), obj


def test_key_schema_carries_title_unit_doc_bounds_default_and_choices() -> None:
    gear = schema("gear")["$defs"]["complete"]["properties"]["gear"]
    m = gear["properties"]["normal_module_mm"]
    assert m["title"] == "normal_module_mm (mm)" and m["description"] == "normal module m_n"
    assert (m["type"], m["minimum"], m["maximum"]) == ("number", 0.05, 100)
    h = gear["properties"]["helix_angle_deg"]
    assert (h["exclusiveMinimum"], h["exclusiveMaximum"]) == (-90, 90) and "minimum" not in h
    assert gear["properties"]["hand"]["enum"] == ["right", "left"]
    assert gear["properties"]["profile_shift"]["default"] == 0.0
    assert gear["properties"]["teeth"]["type"] == "integer"
    assert set(gear["required"]) == {k for k, s in K.GEAR_KEYS.items() if s.required}
    hob = schema("hob")["$defs"]["complete"]["properties"]["hob"]["properties"]
    assert "(starts = 0 is no hob)" in hob["starts"]["description"]
    axes = schema("machine")["$defs"]["complete"]["properties"]["axes"]
    assert axes["properties"]["X"]["properties"]["direction"]["enum"] == [1, -1]
    assert axes["properties"]["B"]["properties"]["kind"]["const"] == "rotary"
    assert set(axes["required"]) == {"B", "C", "X", "Z"}


def test_a_rule_class_the_schema_cannot_express_is_not_pretended() -> None:
    from hobsync.controller.config.collector import Rule
    from hobsync.controller.config.schema import key_schema

    class Even(Rule):
        name = "even"

        def check(self, value: Any) -> str | None:
            return None if value % 2 == 0 else f"must be even, got {value!r}"

        def describe(self) -> str:
            return "even"

    s = key_schema("n", Key("int", rule=Even(), doc="a count"))
    assert s == {
        "title": "n",
        "description": "a count; checked by hobsync only, not by this schema: must be even",
        "type": "integer",
    }


# -- shipped and known-bad profiles ----------------------------------------------------------
@pytest.mark.parametrize(("kind", "path"), SHIPPED, ids=lambda x: getattr(x, "name", x))
def test_shipped_profile_is_valid(kind: str, path: Path) -> None:
    assert _schema_errors(kind, read_toml(path)) == []


def test_every_kind_has_shipped_profiles() -> None:
    assert {k for k, _ in SHIPPED} == set(PROFILE_KINDS) and len(SHIPPED) >= 10


BAD = sorted((HERE / "bad").glob("*.toml"))
COVERED = [p for p in BAD if p.name not in NOT_EXPRESSIBLE]


@pytest.mark.parametrize("path", COVERED, ids=lambda p: p.name)
def test_known_bad_profile_fails_the_schema_and_the_loader(path: Path) -> None:
    doc = read_toml(path)
    kind = _kind_of(doc)
    assert kind is not None
    assert _schema_errors(kind, doc), f"{path.name}: the schema accepts it"
    assert _loader_problems(kind, path), f"{path.name}: the loader accepts it"


def test_the_not_expressible_list_is_reviewed() -> None:
    """Every listed bad profile exists, and the schema indeed accepts those it can read (a
    profile the schema learns to refuse must leave the list)."""
    names = {p.name for p in BAD}
    assert set(NOT_EXPRESSIBLE) <= names
    for name in NOT_EXPRESSIBLE:
        try:
            doc = read_toml(HERE / "bad" / name)
        except ProfileError:
            continue
        kind = _kind_of(doc)
        assert kind is not None and _schema_errors(kind, doc) == [], name
        assert _loader_problems(kind, HERE / "bad" / name), name
    assert len(COVERED) >= 7


# -- the mutation test ---------------------------------------------------------------------
def _tables(kind: str, doc: dict[str, Any]) -> list[tuple[tuple[Any, ...], dict[str, Key]]]:
    """Every table present in ``doc`` with its declared keys: (path, keys)."""
    if kind in DRIVER_KINDS:
        return _layout_tables(kind, doc)
    out = []
    for pattern, keys in TABLES[kind].items():
        node = doc.get(pattern[0])
        if len(pattern) == 1:
            if isinstance(node, dict):
                out.append(((pattern[0],), keys))
        elif isinstance(node, dict):
            out += [((pattern[0], n), keys) for n, t in node.items() if isinstance(t, dict)]
        elif isinstance(node, list):
            out += [((pattern[0], i), keys) for i, t in enumerate(node) if isinstance(t, dict)]
    return out


def _node(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _bounds(spec: Key) -> list[Any]:
    """Values on, just inside and just outside the bounds of a Range rule."""
    r = spec.rule
    assert isinstance(r, Range)
    out: list[Any] = []
    for b in (r.lo, r.hi):
        if b is None:
            continue
        if spec.kind == "int":
            out += [int(b) - 1, int(b), int(b) + 1]
        else:
            d = max(abs(b) * 1e-9, 1e-9)
            out += [float(b), b - d, b + d, float(b) * 10 + (1 if b >= 0 else -1)]
    return out


def _other_choice(spec: Key, rng: random.Random) -> Any:
    """Half the time another allowed value (a rotary axis made linear...), else a bad one."""
    allowed = spec.choices if spec.choices is not None else getattr(spec.rule, "allowed", ())
    if rng.random() < 0.5 and len(allowed) > 1:
        return rng.choice(allowed[1:])  # the shipped profiles mostly use the first
    if spec.choices is not None:
        return rng.choice(["sideways", spec.choices[0].upper(), spec.choices[0] + " ", ""])
    assert isinstance(spec.rule, Values)
    return rng.choice([0, 2, -2, 3])


def _mutate(kind: str, doc: dict[str, Any], rng: random.Random) -> tuple[str, str]:
    """Change ``doc`` in place by one mutation; returns (operator, what was done)."""
    tables = _tables(kind, doc)
    where, keys = rng.choice(tables)
    table = _node(doc, where)
    present = [k for k in table if k in keys]
    op = rng.choice(["type", "bounds", "bounds", "choice", "unknown", "delete", "nan", "integral", "table"])
    if op == "type" and present:
        key = rng.choice(present)
        table[key] = rng.choice(WRONG[keys[key].kind])
        return op, f"{where}.{key} = {table[key]!r}"
    ranged = [k for k, s in keys.items() if isinstance(s.rule, Range)]
    if op == "bounds" and ranged:
        key = rng.choice(ranged)
        table[key] = rng.choice(_bounds(keys[key]))
        return op, f"{where}.{key} = {table[key]!r}"
    chosen = [k for k, s in keys.items() if s.choices or isinstance(s.rule, Values)]
    if op == "choice" and chosen:
        key = rng.choice(chosen)
        table[key] = _other_choice(keys[key], rng)
        return op, f"{where}.{key} = {table[key]!r}"
    floats = [k for k, s in keys.items() if s.kind == "float"]
    if op == "nan" and floats:
        key = rng.choice(floats)
        table[key] = rng.choice([math.nan, math.inf, -math.inf])
        return op, f"{where}.{key} = {table[key]!r}"
    ints = [k for k in present if keys[k].kind in ("int", "int_pair")]
    if op == "integral" and ints:
        key = rng.choice(ints)
        v = table[key]
        table[key] = [float(v[0]), v[1]] if isinstance(v, list) else float(v)
        return op, f"{where}.{key} = {table[key]!r}"
    if op == "delete" and present:
        key = rng.choice(present)
        del table[key]
        return op, f"del {where}.{key}"
    if op == "table":
        return op, _mutate_table(doc, rng)
    key = rng.choice(["bogus", "Teeth", "hand ", "extend", "units"])
    table[key] = rng.choice([1, "x", 2.5])
    return "unknown", f"{where}.{key} = {table[key]!r} (unknown key)"


def _mutate_table(doc: dict[str, Any], rng: random.Random) -> str:
    """Whole tables: delete one, add an unknown one, an unknown axis, another bus."""
    what = rng.choice(["delete", "unknown", "axis", "bus"])
    if what == "axis" and isinstance(doc.get("axes"), dict) and doc["axes"]:
        letter = rng.choice(["Q", "x", "U", "A", "Y"])
        doc["axes"][letter] = copy.deepcopy(next(iter(doc["axes"].values())))
        return f"axes.{letter} = copy of the first axis"
    if what == "bus" and isinstance(doc.get("buses"), dict) and doc["buses"]:
        doc["buses"]["can7"] = copy.deepcopy(next(iter(doc["buses"].values())))
        return "buses.can7 = copy of the first bus"
    if what == "delete":
        paths = [(t,) for t in doc] + [
            (t, n) for t in ENTRIES if isinstance(doc.get(t), dict | list) for n in _names(doc[t])
        ]
        path = rng.choice(paths)
        parent = _node(doc, path[:-1])
        del parent[path[-1]]
        return f"del {'.'.join(map(str, path))} (table)"
    doc["bogus_table"] = {"a": 1}
    return "bogus_table (unknown table)"


#: the tables whose entries a table mutation may delete one of
ENTRIES = ("axes", "buses", "cuts", "rpdo", "tpdo", "registers", "init", "alarms")


def _names(node: Any) -> list[Any]:
    return list(node) if isinstance(node, dict) else list(range(len(node)))


def _references_are_builtin(kind: str, doc: dict[str, Any]) -> bool:
    """The premise of writing a mutated copy elsewhere: every reference of the shipped
    profile is a built-in name, which the loader finds wherever the referring file is."""
    refs = [doc[kind].get("extends")]
    if kind == "job":
        refs += [doc["job"].get(k) for k in ("gear", "hob", "machine")]
    if kind == "machine":
        refs += [a.get("drive") for a in doc["axes"].values()]
    return all(r is None or ("/" not in r and not r.endswith(".toml")) for r in refs)


def _disagreement(kind: str, path: Path, problems: list[str]) -> str | None:
    """Why the loader may refuse what the schema accepts (a reason of :data:`ALLOWED` or
    :data:`JOB_VS_MACHINE`), or None: then the disagreement is a bug."""
    reasons = set()
    allowed = ALLOWED_DRIVERS[kind] if kind in DRIVER_KINDS else ALLOWED
    for p in problems:
        hit = next((reason for reason, pattern in allowed if re.search(pattern, p)), None)
        if hit is None:
            break
        reasons.add(hit)
    else:
        return " + ".join(sorted(reasons))
    if kind == "job" and not _loader_problems(kind, path, machine_rules=False):
        return JOB_VS_MACHINE
    return None


def test_schema_and_loader_agree_on_mutated_profiles(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Mutated copies are written to ``tmp_path`` with their own names: the shipped profiles
    refer only to built-in names (asserted), which resolve from any folder, so extends,
    gear/hob/machine and drive references load as they do from profiles/.  The mutations
    never touch a reference's value except by type, so no reference breaks by the move."""
    _cached_entry_points(monkeypatch)
    docs = {(kind, p): read_toml(p) for kind, p in SHIPPED}
    for (kind, p), doc in docs.items():
        assert _references_are_builtin(kind, doc), p

    def where(i: int, src: Path) -> Path:
        path = tmp_path / f"{i:03d}" / src.name
        path.parent.mkdir()
        return path

    verdicts = _mutation_run(PROFILE_KINDS, docs, MUTATIONS, where)
    assert verdicts["agree: both refuse"] >= MUTATIONS // 3 and verdicts["agree: both accept"] >= 20


def _mutation_run(
    kinds: tuple[str, ...],
    docs: dict[tuple[str, Path], dict[str, Any]],
    count: int,
    where: Any,
) -> Counter[str]:
    """``count`` mutated copies of ``docs`` (each written to ``where(i, source)``), the
    kinds in turn, judged by the schema and the loader; fails on a disagreement that is
    not allowed (:func:`_disagreement`) or past :data:`BUDGET_S`.  Returns the verdicts."""
    rng = random.Random(SEED)
    verdicts: Counter[str] = Counter()
    failures: list[str] = []
    start = time.perf_counter()
    for i in range(count):
        kind = kinds[i % len(kinds)]  # each kind its share of the cases, whatever its count
        src = rng.choice([p for k, p in docs if k == kind])
        doc = copy.deepcopy(docs[(kind, src)])
        op, how = _mutate(kind, doc, rng)
        path = where(i, src)
        path.write_text(tomli_w.dumps(doc), encoding="utf-8")
        errors = _schema_errors(kind, read_toml(path))  # what the loader reads, exactly
        problems = _loader_problems(kind, path)
        case = f"[seed {SEED} #{i}] {src.parent.name}/{src.name}: {op}: {how}"
        if bool(errors) == bool(problems):
            verdicts["agree: both refuse" if errors else "agree: both accept"] += 1
        elif errors:
            failures.append(f"{case}\n  schema refuses, loader accepts: {errors}")
        elif (reason := _disagreement(kind, path, problems)) is not None:
            verdicts[f"allowed: {reason}"] += 1
        else:
            failures.append(f"{case}\n  schema accepts, loader refuses: {problems}")
    elapsed = time.perf_counter() - start
    summary = "\n".join(f"{n:4d}  {v}" for v, n in sorted(verdicts.items()))
    print(f"\n{count} mutations of {', '.join(kinds)} in {elapsed:.1f} s (seed {SEED}):\n{summary}")
    assert not failures, "\n".join(failures)
    assert elapsed < BUDGET_S
    return verdicts


def _cached_entry_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """The installed drivers do not change during a test: scan the entry points once (the
    scan is most of a machine's load time); the loader is otherwise untouched."""
    from hobsync.drivers import registry

    installed = tuple(registry.entry_points(group=registry.GROUP))
    monkeypatch.setattr(registry, "entry_points", lambda group: installed if group == registry.GROUP else ())


@pytest.mark.parametrize("letter", ["B", "C", "X", "Y", "Z", "A"])
def test_axis_kind_and_lead_agree_with_the_loader(
    letter: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every axis letter with either kind, with and without a lead: the per-letter rules of
    the schema (kind, lead only on linear axes) give the loader's verdict."""
    _cached_entry_points(monkeypatch)
    src = builtin_dir("machines") / "generic-5axis-sim.toml"
    base = read_toml(src)
    template = base["axes"]["B"] if letter == "A" else base["axes"][letter]
    for kind in ("rotary", "linear"):
        for lead in (None, 5.0):
            doc = copy.deepcopy(base)
            axis = doc["axes"][letter] = {**template, "kind": kind}
            axis.pop("lead_mm", None)
            if lead is not None:
                axis["lead_mm"] = lead
            path = tmp_path / f"{kind}-{lead}" / src.name
            path.parent.mkdir()
            path.write_text(tomli_w.dumps(doc), encoding="utf-8")
            errors = _schema_errors("machine", read_toml(path))
            problems = _loader_problems("machine", path)
            assert bool(errors) == bool(problems), (letter, kind, lead, errors, problems)
            want = (kind == "rotary") == (letter in "BCA") and (lead is None) == (kind == "rotary")
            assert bool(errors) != want, (letter, kind, lead, errors)


# -- the drive profiles of the drivers --------------------------------------------------------
DRIVES = builtin_dir("drives")
PROTOCOL_KINDS = {"cia402": "drive", "modbus": "regmap"}
DRIVE_SHIPPED = [(PROTOCOL_KINDS[read_toml(p)["protocol"]], p) for p in sorted(DRIVES.glob("*.toml"))]
LAYOUTS = {"drive": CK.LAYOUT, "regmap": MK.LAYOUT}
DRIVER_MUTATIONS = 400
MODBUS_BAD = sorted((HERE.parents[1] / "drivers" / "modbus" / "modbus_bad_maps").glob("*.toml"))

#: the known-bad register maps of tests/drivers/modbus the schema cannot refuse
MODBUS_NOT_EXPRESSIBLE = {
    "last_address.toml": "address + width: a 32-bit register at 0xFFFF",
    "modes_without_register.toml": "cross-table: several modes without control.mode",
    "overlap.toml": "register layout: two registers overlap",
    "readonly_control.toml": "reference: a written role names a read-only register",
    "not_toml.toml": "not TOML: read_toml refuses the file before any schema applies",
}

#: the drivers' disagreements allowed (schema accepts, loader refuses), each named in the
#: schema's description: (reason, "table.key: rule" pattern)
_JSON_ALLOWED = (
    ALLOWED[0],  # integral floats for integers
    ALLOWED[2],  # nan
    (
        "integral float in a list of integers (JSON Schema's integer takes 3.0)",
        r"\.function_codes: must be a list of integers, got \[.*\d\.0\b.*\]$",
    ),
    ("inf on a number without an upper bound (JSON has no inf)", r": must be a finite number, got -?inf$"),
)
ALLOWED_DRIVERS: dict[str, tuple[tuple[str, str], ...]] = {
    "drive": (
        *_JSON_ALLOWED,
        (
            "heartbeat: consumer timeouts exceed the other side's period (cross-key)",
            r"^heartbeat\.\w+: must exceed",
        ),
        (
            "refresh_cycles only with send = on_change (cross-key)",
            r"^rpdo\[\d+\]\.refresh_cycles: only with send",
        ),
        ("a PDO number once per direction", r"^[rt]pdo\[\d+\]\.number: [RT]PDO\d is defined twice$"),
        ("at most 64 bits per PDO", r"^[rt]pdo\[\d+\]\.objects: maps \d+ bits"),
        (
            "the PDO mapping (cross-table): the objects the modes and the state machine need, "
            "each once, the cyclic setpoints in cycle RPDOs",
            r"^(rpdo|tpdo): |^rpdo\[\d+\]\.send: RPDO\d maps .*: a cyclic setpoint",
        ),
    ),
    "regmap": (
        *_JSON_ALLOWED,
        (
            "registers: no overlaps (register layout)",
            r"^registers\.[^.]+\.address: 0x[0-9A-F]{4} overlaps registers\.",
        ),
        (
            "registers: a 32-bit register needs two addresses",
            r"^registers\.[^.]+\.address: a \w+ register needs 2",
        ),
        (
            "registers: wider than access.max_read_words (cross-table)",
            r"^registers\.[^.]+\.type: \d words exceed",
        ),
        (
            "registers: word_order only on 32-bit (cross-key)",
            r"^registers\.[^.]+\.word_order: only 32-bit registers",
        ),
        (
            "registers: idempotent not on read-only (cross-key)",
            r"^registers\.[^.]+\.idempotent: applies to writes",
        ),
        (
            "control: a role names a register (reference)",
            r"^control\.\w+: names no register in \[registers\]",
        ),
        ("control: a written role is writable (reference)", r"^control\.\w+: the driver writes this role"),
        (
            "control: a value within its 16-bit register (reference)",
            r"^control\.\w+: must be in \[0, 65535\], got",
        ),
        (
            "control: disable_value differs from enable_value (cross-key)",
            r"^control\.disable_value: must differ",
        ),
        ("modes: several modes need control.mode (cross-table)", r"^modes: several modes need control\.mode"),
        (
            "init: a writable register, a value that fits it (reference)",
            r"^init\.[^:]+: (names no register|registers\.\S+ is read-only|.*does not fit)",
        ),
    ),
}


def _edited(src: str, edit: Any) -> str:
    """The shipped CiA 402 profile ``src`` with ``edit`` applied to its document, as TOML."""
    doc = read_toml(DRIVES / src)
    edit(doc)
    return tomli_w.dumps(doc)


def _set(path: tuple[Any, ...], value: Any) -> Any:
    def edit(doc: dict[str, Any]) -> None:
        _node(doc, path[:-1])[path[-1]] = value

    return edit


#: known-bad CiA 402 profiles (edits of the shipped ones, after the driver tests): those
#: the schema refuses, and those only the loader refuses, with the reason
CIA402_BAD = {
    "quick-stop-option-9": _set(("options", "quick_stop_option"), 9),
    "protocol-modbus": _set(("protocol",), "modbus"),
    "unknown-mode": _set(("drive", "modes"), ["csp", "torque"]),
    "no-modes": _set(("drive", "modes"), []),
    "min-cycle-negative": _set(("drive", "min_cycle_s"), -1),
    "send-sometimes": _set(("rpdo", 0, "send"), "sometimes"),
    "send-on-a-tpdo": _set(("tpdo", 0, "send"), "on_change"),
    "refresh-1": _set(("rpdo", 0, "refresh_cycles"), 1),
    "transmission-255": _set(("rpdo", 0, "transmission"), 255),
    "unknown-object": _set(("rpdo", 0, "objects"), ["controlword", "nonsense"]),
    "no-objects": _set(("tpdo", 0, "objects"), []),
    "empty-eds": _set(("eds",), ""),
    "no-rpdo": lambda doc: doc.pop("rpdo"),
    "colour": _set(("colour",), "red"),
}
CIA402_NOT_EXPRESSIBLE = {
    "heartbeat-consumer-too-short": (
        _set(("heartbeat", "master_consumer_ms"), 40),
        "cross-key: master_consumer_ms against drive_producer_ms",
    ),
    "no-controlword": (_set(("rpdo", 0, "objects"), ["target_position"]), "the PDO mapping"),
    "refresh-without-on-change": (_set(("rpdo", 0, "refresh_cycles"), 20), "cross-key: send"),
    "statusword-every-10th-sync": (_set(("tpdo", 0, "transmission"), 10), "the PDO mapping"),
    "raw-object-wrong-size": (
        _set(("rpdo", 0, "objects"), ["0x6040:00/32", "target_position"]),
        "a raw object at a named index has its size",
    ),
    "missing-eds": (_set(("eds",), "missing.eds"), "another file: the EDS exists and is one"),
}


def _drive_folder(tmp_path: Path) -> Path:
    """A folder for CiA 402 profiles, with the EDS the shipped ones name."""
    folder = tmp_path / "drives"
    folder.mkdir()
    (folder / "hobsync-cia402.eds").write_bytes((DRIVES / "hobsync-cia402.eds").read_bytes())
    return folder


@pytest.mark.parametrize("kind", DRIVER_KINDS)
def test_driver_schema_is_draft_2020_12_and_names_the_loader_only_rules(kind: str) -> None:
    s = schema(kind)
    Draft202012Validator.check_schema(s)
    assert s["$id"] == f"https://hobsync.invalid/schema/{kind}.json"
    assert s["title"] == LAYOUTS[kind].title and s["additionalProperties"] is False
    for rule in LAYOUTS[kind].loader_only:
        assert f"- {rule}" in s["description"]
    assert "nan" in s["description"] and "extends" not in s["description"]
    assert set(s["properties"]) == LAYOUTS[kind].known
    json.dumps(s)


def test_driver_schemas_come_from_the_declared_keys() -> None:
    drive = schema("drive")["properties"]
    m = drive["drive"]["properties"]["min_cycle_s"]
    assert m["title"] == "min_cycle_s (s)" and m["default"] == 0.001
    assert (m["exclusiveMinimum"], m["maximum"]) == (0, 1)
    assert drive["drive"]["properties"]["modes"]["items"] == {"enum": list(CK.MODE_NAMES)}
    assert drive["eds"]["minLength"] == 1 and drive["protocol"]["enum"] == ["cia402"]
    rpdo, tpdo = drive["rpdo"]["items"], drive["tpdo"]["items"]
    assert set(rpdo["properties"]) == set(CK.RPDO_KEYS) and set(tpdo["properties"]) == set(CK.TPDO_KEYS)
    assert "send" not in tpdo["properties"] and drive["rpdo"]["minItems"] == 1
    raw = rpdo["properties"]["objects"]["items"]["anyOf"][1]["pattern"]
    assert re.search(raw, "0x6040:00/16") and not re.search(raw, "0x6040:00/17")
    regmap = schema("regmap")["properties"]
    fcs = regmap["access"]["properties"]["function_codes"]
    assert fcs["items"] == {"enum": [3, 6, 16]} and {"contains": {"enum": [6, 16]}} in fcs["allOf"]
    assert regmap["registers"]["minProperties"] == 1 and regmap["modes"]["minProperties"] == 1
    reg = regmap["registers"]["additionalProperties"]
    assert reg["properties"]["type"]["enum"] == ["u16", "i16", "u32", "i32", "f32"] and reg["required"] == [
        "address",
        "type",
    ]
    assert regmap["control"]["properties"]["enabled_mask"]["minimum"] == 1
    assert regmap["alarms"]["propertyNames"]["pattern"] == f"^(?:{MK.ALARM_CODE})$"
    assert regmap["init"]["additionalProperties"]["type"] == "number"


@pytest.mark.parametrize(
    ("kind", "table", "keys"),
    [
        ("drive", "drive", CK.DRIVE_KEYS),
        ("drive", "heartbeat", CK.HEARTBEAT_KEYS),
        ("drive", "", CK.LAYOUT.known),
        ("regmap", "access", MK.ACCESS_KEYS),
        ("regmap", "control", MK.CONTROL_KEYS),
    ],
)
def test_the_loaders_read_the_declared_keys(kind: str, table: str, keys: Any, tmp_path: Path) -> None:
    """One source: an unknown key's problem lists exactly the declared keys of its table."""
    src = next(p for k, p in DRIVE_SHIPPED if k == kind)
    doc = read_toml(src)
    (doc.setdefault(table, {}) if table else doc)["bogus"] = 1
    path = _drive_folder(tmp_path) / src.name
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    where = f"{table}.bogus" if table else "bogus"
    assert f"{where}: unknown key (known keys: {', '.join(sorted(keys))})" in _loader_problems(kind, path)


@pytest.mark.parametrize(("kind", "path"), DRIVE_SHIPPED, ids=lambda x: getattr(x, "name", x))
def test_shipped_drive_profile_is_valid(kind: str, path: Path) -> None:
    assert _schema_errors(kind, read_toml(path)) == []
    assert _loader_problems(kind, path) == []


def test_both_driver_kinds_have_shipped_profiles() -> None:
    # cia402: full, lean csp, lean csp with the probe input; modbus: two register maps
    assert sorted(k for k, _ in DRIVE_SHIPPED) == ["drive", "drive", "drive", "regmap", "regmap"]


@pytest.mark.parametrize("path", MODBUS_BAD, ids=lambda p: p.name)
def test_known_bad_register_map(path: Path) -> None:
    assert _loader_problems("regmap", path), path.name
    if path.name in MODBUS_NOT_EXPRESSIBLE:
        if path.name != "not_toml.toml":
            assert _schema_errors("regmap", read_toml(path)) == [], path.name
    else:
        assert _schema_errors("regmap", read_toml(path)), f"{path.name}: the schema accepts it"


def test_known_bad_cia402_profiles(tmp_path: Path) -> None:
    folder = _drive_folder(tmp_path)
    cases = {**{n: (e, "") for n, e in CIA402_BAD.items()}, **CIA402_NOT_EXPRESSIBLE}
    for name, (edit, why) in cases.items():
        path = folder / f"{name}.toml"
        path.write_text(_edited("hobsync-cia402.toml", edit), encoding="utf-8")
        assert _loader_problems("drive", path), name
        errors = _schema_errors("drive", read_toml(path))
        assert bool(errors) != bool(why), (name, why, errors)


def test_schema_and_loader_agree_on_mutated_drive_profiles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The shipped CiA 402 profiles and register maps mutated as above, the mutated copies
    in one folder with the EDS the CiA 402 ones name."""
    folder = _drive_folder(tmp_path)
    docs = {(kind, p): read_toml(p) for kind, p in DRIVE_SHIPPED}
    verdicts = _mutation_run(
        tuple(DRIVER_KINDS), docs, DRIVER_MUTATIONS, lambda i, src: folder / f"{i:03d}-{src.name}"
    )
    assert verdicts["agree: both refuse"] >= DRIVER_MUTATIONS // 3 and verdicts["agree: both accept"] >= 20


def _layout_tables(kind: str, doc: dict[str, Any]) -> list[tuple[tuple[Any, ...], dict[str, Key]]]:
    """The tables of a driver's profile present in ``doc`` with their declared keys, from
    its Layout: the top level, each table, each item or named table; a map's entries with
    its value's declaration."""
    layout = LAYOUTS[kind]
    out: list[tuple[tuple[Any, ...], dict[str, Key]]] = [((), dict(layout.keys))]
    for name, table in layout.tables.items():
        node = doc.get(name)
        if table.shape == "table" and isinstance(node, dict):
            out.append(((name,), dict(table.keys)))
        elif table.shape == "array" and isinstance(node, list):
            out += [((name, i), dict(table.keys)) for i, t in enumerate(node) if isinstance(t, dict)]
        elif table.shape == "named" and isinstance(node, dict):
            out += [((name, n), dict(table.keys)) for n, t in node.items() if isinstance(t, dict)]
        elif table.shape == "map" and isinstance(node, dict) and node and table.value is not None:
            out.append(((name,), dict.fromkeys(node, table.value)))
    return out


# -- the command -----------------------------------------------------------------------------
def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hobsync.controller", *args], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize("kind", ["gear", "drive", "regmap"])
def test_hobsync_schema_prints_the_schema(kind: str) -> None:
    r = _run("schema", kind)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s == schema(kind)
    Draft202012Validator.check_schema(s)


def test_the_driver_schemas_import_no_protocol_library() -> None:
    code = (
        "import sys; import hobsync.controller.config.schema as s; s.schema('drive'); s.schema('regmap'); "
        "print([m for m in sys.modules if m.startswith(('canopen', 'pymodbus', 'can'))])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stdout.strip()) == (0, "[]"), r.stderr


def test_hobsync_schema_unknown_kind_exits_2() -> None:
    r = _run("schema", "nope")
    assert r.returncode == 2 and r.stdout == ""
    assert "Traceback" not in r.stderr and "unknown profile kind 'nope'" in r.stderr
