"""The one collector of profile problems, with one wording, used by every loader.

Like Klipper's ``ConfigWrapper`` + ``check_unused``, but it reports *every* problem at
once: each key is declared with its type, its rule (a named, introspectable
:class:`Rule` that carries its bounds), its default and its unit; unknown keys, missing
keys, wrong types, NaN and inf are problems.  The gear, hob, machine and job loaders
declare their keys as tables of :class:`Key` (:mod:`hobsync.controller.config.keys`);
the drive-profile loaders of the protocol packages (CiA 402 profiles, Modbus register
maps) declare theirs the same way, put together in a :class:`Layout`
(``drivers/*/keys.py``), and call the same :class:`Collector`.  The JSON Schemas
(:mod:`hobsync.controller.config.schema`) are generated from these declarations.  Either
way a problem reads the same:

================================  ===============================================
what                              wording
================================  ===============================================
a key the table does not know     ``unknown key (known keys: a, b, c)``
a key that must be there          ``missing required key`` / ``missing required table``
the wrong type                    ``must be an integer, got str 'one'``
NaN or inf                        ``must be a finite number, got nan``
outside the bounds                ``must be in [1, 127], got 200`` / ``must be > 0, got -2``
not one of the choices            ``must be one of 'right', 'left', got 'up'``
================================  ===============================================

This module imports only :mod:`hobsync.controller.errors`, so the protocol packages in
``drivers/`` may use it without depending on the rest of the controller.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hobsync.controller.errors import Problem, ProfileError

#: the largest profile file read, bytes (a profile is a few kB; this bounds a hostile input)
MAX_PROFILE_BYTES = 1 << 20
#: tables and arrays nested deeper than this are refused before the TOML parser recurses
MAX_NESTING = 32


def read_toml(path: str | Path, display: str | None = None) -> dict[str, Any]:
    """Parse a TOML profile.  Anything that is not a readable, UTF-8, reasonably sized and
    nested TOML document is a :class:`ProfileError` naming the file, never a traceback."""
    file = display or str(path)

    def bad(rule: str) -> ProfileError:
        return ProfileError([Problem(file, "(file)", rule)])

    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_PROFILE_BYTES + 1)
    except OSError as exc:
        raise bad(f"cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_PROFILE_BYTES:
        raise bad(f"larger than {MAX_PROFILE_BYTES} bytes: not a profile")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise bad(f"not UTF-8 text (byte {exc.start}): save the profile as UTF-8") from None
    if "\x00" in text:
        raise bad("contains NUL characters: not a text profile")
    depth = _bracket_depth(text)
    if depth > MAX_NESTING:
        raise bad(f"nested {depth} levels deep (at most {MAX_NESTING})")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise bad(f"not valid TOML: {exc}") from None
    except RecursionError:
        raise bad(f"nested too deeply (at most {MAX_NESTING} levels)") from None
    return doc


def _bracket_depth(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` outside strings and comments: a cheap bound
    taken before the recursive TOML parser runs (table headers count one or two)."""
    depth = deepest = 0
    quote = ""
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if quote:
            if ch == "\\" and quote == '"':
                i += 2
                continue
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return deepest


# -- rules ------------------------------------------------------------------------------
class Rule:
    """A named check of a value that already has the right type.  ``check`` returns the
    rule broken in plain words (the part after ``must be``), or None."""

    name = "rule"

    def check(self, value: Any) -> str | None:
        raise NotImplementedError

    def problems(self, value: Any) -> list[str]:
        """Every way ``value`` breaks the rule (a rule on a list may name several items);
        :meth:`check` is the first of them."""
        msg = self.check(value)
        return [] if msg is None else [msg]

    def describe(self) -> str:
        """The rule as documentation text."""
        raise NotImplementedError


def _g(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Range(Rule):
    """Bounds, each optional and open or closed: ``Range(lo=0, lo_open=True)`` is > 0,
    ``Range(1, 127)`` is [1, 127].  ``note`` is appended to the message (why the bound)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    note: str = ""
    name = "range"

    def check(self, value: Any) -> str | None:
        lo, hi = self.lo, self.hi
        ok_lo = lo is None or (value > lo if self.lo_open else value >= lo)
        ok_hi = hi is None or (value < hi if self.hi_open else value <= hi)
        if ok_lo and ok_hi:
            return None
        note = f" {self.note}" if self.note else ""
        return f"must be {self.describe()}{note}, got {value!r}"

    def describe(self) -> str:
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"in {left}{_g(lo)}, {_g(hi)}{right}"
        if lo is not None:
            return f"{'>' if self.lo_open else '>='} {_g(lo)}"
        if hi is not None:
            return f"{'<' if self.hi_open else '<='} {_g(hi)}"
        return "any value"


POSITIVE = Range(lo=0, lo_open=True)
NON_NEGATIVE = Range(lo=0)


@dataclass(frozen=True)
class Values(Rule):
    """One of a few allowed values of a number (``direction``: 1 or -1)."""

    allowed: tuple[Any, ...]
    name = "values"

    def check(self, value: Any) -> str | None:
        if value in self.allowed:
            return None
        return f"must be {self.describe()}, got {value!r}"

    def describe(self) -> str:
        return " or ".join(repr(v) for v in self.allowed)


@dataclass(frozen=True)
class NonEmpty(Rule):
    """A string or a list with at least one character or item; ``what`` is the rule in
    words, after ``must`` (``"be a non-empty string"``)."""

    what: str = "be a non-empty string"
    name = "non_empty"

    def check(self, value: Any) -> str | None:
        return None if len(value) else f"must {self.what}, got {value!r}"

    def describe(self) -> str:
        return "non-empty"


@dataclass(frozen=True)
class ListOf(Rule):
    """A list of strings: at least ``min_items`` of them (``what``: that rule in words,
    after ``must``), each one of ``names`` or, when given, matching the regular expression
    ``pattern`` (the same in Python and in JSON Schema).  Every bad item is a problem."""

    names: tuple[str, ...]
    pattern: str = ""
    min_items: int = 0
    what: str = ""
    name = "list_of"

    def item_problem(self, item: Any) -> str | None:
        if item in self.names:
            return None
        if self.pattern and isinstance(item, str) and re.fullmatch(self.pattern, item):
            return None
        also = f" or match {self.pattern}" if self.pattern else ""
        return f"must be one of {', '.join(repr(n) for n in self.names)}{also}, got {item!r}"

    def problems(self, value: Any) -> list[str]:
        if len(value) < self.min_items:
            return [f"must {self.what}, got {value!r}"]
        return [p for p in map(self.item_problem, value) if p is not None]

    def check(self, value: Any) -> str | None:
        return next(iter(self.problems(value)), None)

    def describe(self) -> str:
        items = ", ".join(self.names) + (f" or {self.pattern}" if self.pattern else "")
        least = f"at least {self.min_items} of " if self.min_items else ""
        return f"{least}{items}"


@dataclass(frozen=True)
class Members(Rule):
    """A list of values from ``allowed`` (``what``: their name, ``allowed_by``: who allows
    them) with at least one of every group of ``needs``: (values, why) pairs."""

    allowed: tuple[int, ...]
    needs: tuple[tuple[tuple[int, ...], str], ...] = ()
    what: str = "value(s)"
    allowed_by: str = "allowed:"
    name = "members"

    def problems(self, value: Any) -> list[str]:
        out = []
        unknown = sorted(set(value) - set(self.allowed))
        if unknown:
            out.append(f"unsupported {self.what} {unknown}; {self.allowed_by} {sorted(self.allowed)}")
        for group, why in self.needs:
            if not set(value) & set(group):
                out.append(f"must include {' or '.join(map(str, group))} ({why})")
        return out

    def check(self, value: Any) -> str | None:
        return next(iter(self.problems(value)), None)

    def describe(self) -> str:
        needs = " and ".join(f"{' or '.join(map(str, g))} ({why})" for g, why in self.needs)
        including = f"; including {needs}" if needs else ""
        return f"each of {', '.join(map(str, sorted(self.allowed)))}{including}"


# -- keys -------------------------------------------------------------------------------
KINDS = ("int", "float", "str", "bool", "int_pair", "table", "str_list", "int_list")
REQUIRED = object()  #: the default of a required key in the imperative helpers


@dataclass(frozen=True)
class Key:
    """One declared key.  ``kind``: one of :data:`KINDS`; ``unit``: the unit of a number
    (documentation and schema titles)."""

    kind: str
    required: bool = True
    default: Any = None
    rule: Rule | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""
    unit: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown key kind {self.kind!r} (known: {', '.join(KINDS)})")


def optional(
    kind: str,
    default: Any,
    rule: Rule | None = None,
    *,
    choices: tuple[str, ...] | None = None,
    unit: str = "",
    doc: str = "",
) -> Key:
    """An optional key with its default: the most common declaration, in one line."""
    return Key(kind, False, default, rule, choices, doc, unit)


_KIND_WORDS = {
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "bool": "true or false",
    "table": "a table",
    "str_list": "a list of strings",
    "int_list": "a list of integers",
}


def type_problem(kind: str, value: Any) -> str | None:
    """The wording of a wrong type, or None when ``value`` is of ``kind``."""
    got = f"got {type(value).__name__} {value!r}"
    if kind == "int":
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == "float":
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok and isinstance(value, float) and not math.isfinite(value):
            return f"must be a finite number, got {value!r}"
    elif kind == "str":
        ok = isinstance(value, str)
    elif kind == "bool":
        ok = isinstance(value, bool)
    elif kind == "int_pair":
        ok = (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
        )
        if not ok:
            return f"must be a pair of positive integers [motor, axis], got {value!r}"
    elif kind in ("str_list", "int_list"):
        item = str if kind == "str_list" else int
        ok = isinstance(value, list) and all(isinstance(v, item) and not isinstance(v, bool) for v in value)
        if not ok:
            return f"must be {_KIND_WORDS[kind]}, got {value!r}"
    else:  # table
        ok = isinstance(value, dict)
        got = f"got {type(value).__name__}"
    return None if ok else f"must be {_KIND_WORDS[kind]}, {got}"


def value_problems(spec: Key, value: Any) -> list[str]:
    """Type, choices and rule of one present value, in that order: the type's or the
    choice's problem alone, else every problem of the rule."""
    msg = type_problem(spec.kind, value)
    if msg is None and spec.choices is not None and value not in spec.choices:
        msg = f"must be one of {', '.join(repr(c) for c in spec.choices)}, got {value!r}"
    if msg is not None:
        return [msg]
    return spec.rule.problems(value) if spec.rule is not None else []


def value_problem(spec: Key, value: Any) -> str | None:
    """The first of :func:`value_problems`, or None."""
    return next(iter(value_problems(spec, value)), None)


# -- the layout of a document -----------------------------------------------------------------
SHAPES = ("table", "array", "named", "map")


@dataclass(frozen=True)
class Table:
    """One top-level table of a profile declared as data (the drive profiles of the
    protocol packages): the JSON Schema generator and the loader read the same.

    ``shape``: ``"table"`` (``[name]``, of ``keys``), ``"array"`` (``[[name]]``, each
    item of ``keys``), ``"named"`` (``[name.NAME]``, any NAME matching ``names``, each of
    ``keys``) or ``"map"`` (``NAME = value``, any NAME matching ``names``, each value of
    ``value``).  ``min_size``: at least this many items or entries."""

    keys: Mapping[str, Key] = field(default_factory=dict)
    shape: str = "table"
    required: bool = False
    min_size: int = 0
    names: str = ""
    value: Key | None = None
    doc: str = ""

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"unknown table shape {self.shape!r} (known: {', '.join(SHAPES)})")


@dataclass(frozen=True)
class Layout:
    """A whole profile declared as data: its top-level ``keys`` and ``tables``; ``title``
    and ``source`` (the module that declares it) for the schema; ``loader_only``: every
    check the loader makes beyond the declarations (references, other files, several
    keys), named in the schema's description."""

    title: str
    source: str
    keys: Mapping[str, Key]
    tables: Mapping[str, Table]
    loader_only: tuple[str, ...] = ()

    @property
    def known(self) -> set[str]:
        """Every top-level name: the keys and the tables."""
        return {*self.keys, *self.tables}


# -- the collector ------------------------------------------------------------------------
class Collector:
    """Collects every :class:`Problem` of one file.  ``raise_if_any`` ends the loading."""

    def __init__(self, file: str, problems: list[Problem] | None = None):
        self.file = file
        #: the problems so far (a caller may pass a shared list: several files, one report)
        self.problems: list[Problem] = problems if problems is not None else []

    def __len__(self) -> int:
        return len(self.problems)

    def add(self, key: str, rule: str) -> None:
        self.problems.append(Problem(self.file, key, rule))

    def raise_if_any(self) -> None:
        if self.problems:
            raise ProfileError(self.problems)

    def unknown(self, prefix: str, data: Mapping[str, Any], known: set[str] | Mapping[str, Any]) -> None:
        """Every key of ``data`` not in ``known`` is a problem (``prefix.key``)."""
        names = ", ".join(sorted(known))
        for key in data:
            if key not in known:
                self.add(_join(prefix, key), f"unknown key (known keys: {names})")

    def tables(self, data: Mapping[str, Any], known: set[str], required: set[str]) -> None:
        """The top-level tables of a document: unknown ones and missing required ones."""
        for t in data:
            if t not in known:
                self.add(t, f"unknown table (known: {', '.join(sorted(known))})")
        for t in sorted(required - set(data)):
            self.add(t, "missing required table")

    def table(self, data: Mapping[str, Any], key: str, *, required: bool = False) -> dict[str, Any]:
        """A sub-table of ``data`` (``{}`` when absent or not a table, which is reported)."""
        if key not in data:
            if required:
                self.add(key, "missing required table")
            return {}
        value = data[key]
        if not isinstance(value, dict):
            self.add(key, f"must be a table, got {type(value).__name__}")
            return {}
        return value

    def value(self, key: str, value: Any, spec: Key) -> Any:
        """Check one present value; returns it (floats as float), or None after a problem."""
        msgs = value_problems(spec, value)
        for msg in msgs:
            self.add(key, msg)
        if msgs:
            return None
        return float(value) if spec.kind == "float" else value

    def get(self, data: Mapping[str, Any], prefix: str, key: str, spec: Key) -> Any:
        """``data[key]`` checked against ``spec``; its default when absent and optional."""
        if key not in data:
            if spec.required:
                self.add(_join(prefix, key), "missing required key")
            return spec.default
        return self.value(_join(prefix, key), data[key], spec)

    def integer(
        self, data: Mapping[str, Any], prefix: str, key: str, lo: int, hi: int, default: Any = REQUIRED
    ) -> Any:
        """An integer key in [lo, hi] (required unless ``default`` is given)."""
        required = default is REQUIRED
        return self.get(data, prefix, key, Key("int", required, None if required else default, Range(lo, hi)))

    def number(
        self,
        data: Mapping[str, Any],
        prefix: str,
        key: str,
        rule: Rule | None,
        default: Any = REQUIRED,
    ) -> Any:
        """A finite number key (required unless ``default`` is given)."""
        required = default is REQUIRED
        return self.get(data, prefix, key, Key("float", required, None if required else default, rule))

    def validate(self, table: str, data: Any, keys: Mapping[str, Key]) -> dict[str, Any]:
        """Check a whole table against its declared ``keys``: unknown keys, missing keys,
        each value.  Returns the values that passed, with defaults filled in."""
        out: dict[str, Any] = {}
        if not isinstance(data, dict):
            self.add(table, f"must be a table, got {type(data).__name__}")
            return out
        self.unknown(table, data, keys)
        for key, spec in keys.items():
            if key not in data:
                if spec.required:
                    self.add(_join(table, key), "missing required key")
                else:
                    out[key] = spec.default
                continue
            v = self.value(_join(table, key), data[key], spec)
            if v is not None:
                out[key] = v
        return out


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


__all__ = [
    "MAX_NESTING",
    "NON_NEGATIVE",
    "POSITIVE",
    "REQUIRED",
    "Collector",
    "Key",
    "Layout",
    "ListOf",
    "Members",
    "NonEmpty",
    "Range",
    "Rule",
    "Table",
    "Values",
    "optional",
    "read_toml",
    "type_problem",
    "value_problem",
    "value_problems",
]
