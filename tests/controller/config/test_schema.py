"""The JSON Schemas of the profiles (:mod:`hobsync.controller.config.schema`) against the
stock ``jsonschema`` validator and hobsync's own loader.

* every shipped gear, hob, machine and job profile is valid, and each schema is a valid
  draft 2020-12 schema;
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
from hobsync.controller.config.schema import KINDS, SERVER_SIDE, schema
from hobsync.controller.errors import ProfileError

HERE = Path(__file__).parent
FOLDERS = {"gear": "gears", "hob": "hobs", "machine": "machines", "job": "jobs"}
LOADERS = {"gear": load_gear, "hob": load_hob, "machine": load_machine, "job": load_job}
SHIPPED = [(kind, p) for kind in KINDS for p in sorted(builtin_dir(FOLDERS[kind]).glob("*.toml"))]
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
@pytest.mark.parametrize("kind", KINDS)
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
    for obj in _objects(schema(kind)["$defs"]):
        extra = obj.get("additionalProperties")
        assert extra is False or isinstance(extra, dict), obj  # a dict: [buses.NAME] tables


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
    assert {k for k, _ in SHIPPED} == set(KINDS) and len(SHIPPED) >= 10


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
            (t, n) for t in ("axes", "buses", "cuts") if t in doc for n in _names(doc[t])
        ]
        path = rng.choice(paths)
        parent = _node(doc, path[:-1])
        del parent[path[-1]]
        return f"del {'.'.join(map(str, path))} (table)"
    doc["bogus_table"] = {"a": 1}
    return "bogus_table (unknown table)"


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
    for p in problems:
        hit = next((reason for reason, pattern in ALLOWED if re.search(pattern, p)), None)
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
    rng = random.Random(SEED)
    docs = {(kind, p): read_toml(p) for kind, p in SHIPPED}
    for (kind, p), doc in docs.items():
        assert _references_are_builtin(kind, doc), p
    verdicts: Counter[str] = Counter()
    failures: list[str] = []
    start = time.perf_counter()
    for i in range(MUTATIONS):
        kind = KINDS[i % len(KINDS)]  # each kind a quarter of the cases, whatever its count
        src = rng.choice([p for k, p in SHIPPED if k == kind])
        doc = copy.deepcopy(docs[(kind, src)])
        op, how = _mutate(kind, doc, rng)
        path = tmp_path / f"{i:03d}" / src.name
        path.parent.mkdir()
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
    print(f"\n{MUTATIONS} mutations in {elapsed:.1f} s (seed {SEED}):\n{summary}")
    assert not failures, "\n".join(failures)
    assert verdicts["agree: both refuse"] >= MUTATIONS // 3 and verdicts["agree: both accept"] >= 20
    assert elapsed < BUDGET_S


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


# -- the command -----------------------------------------------------------------------------
def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hobsync.controller", *args], capture_output=True, text=True, timeout=60
    )


def test_hobsync_schema_prints_the_schema() -> None:
    r = _run("schema", "gear")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s == schema("gear")
    Draft202012Validator.check_schema(s)


def test_hobsync_schema_unknown_kind_exits_2() -> None:
    r = _run("schema", "nope")
    assert r.returncode == 2 and r.stdout == ""
    assert "Traceback" not in r.stderr and "unknown profile kind 'nope'" in r.stderr
