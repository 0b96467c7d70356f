"""The run-record format, shared by the runtime (writer) and ``hobsync replay`` /
``hobsync inspect`` (readers).

A record ``NAME`` is a pair of files next to each other::

    NAME.npz            1-D float64 arrays of equal length, one entry per cycle:
                          t_s            time, s, strictly increasing
                          act_L, cmd_L   actual and commanded position of axis L for L in
                                         B, C, X, Y, Z (A optional): B, C, A in degrees,
                                         unwrapped (continuous, not modulo 360);
                                         X, Y, Z in mm; X = centre distance hob axis - work axis
                          sync_error_um  sync error at the pitch circle, um
                        the runtime's further columns (:data:`COLUMNS`, below; a writer
                        may add more 1-D columns), and a 0-d string array
                        ``meta_json`` holding one JSON object:
                          {"gear": {...}, "hob": {...}  (keys as in profiles/gears, profiles/hobs),
                           "job": {...}, "machine": {...},
                           "cycle_s": float, "swivel_deg": float  (the A angle actually set),
                           "columns": [...], "result": {...}  (written at the end of a run)}
    NAME.events.jsonl   one JSON object per line (t_s, cycle, kind, message, ...)

A record may also be a folder ``NAME/`` holding ``NAME.npz`` (and ``NAME.events.jsonl``);
while a run is writing it, or after a killed run, the rows are in ``NAME.npz.part`` with
the meta in ``NAME.npz.part.meta.json`` (:func:`hobsync.controller.record.recorder.recover`).
Axis senses are those of docs/sign-conventions.md.

**The runtime's columns**, so anyone can check the stop invariants from a record:

=====================  ==================================================================
``sync_error_arcsec``  the sync error as an angle of the table, arcsec
``vel_L``              actual velocity of L in B, C, X, Y, Z, deg/s or mm/s
``phase``              the sequence phase, a code of :data:`PHASES` (index in that tuple)
``coupling``           the coupling state, a code of :data:`COUPLING_STATES`: 0 disengaged,
                       1 synchronising, 2 engaged
``stopping``           1.0 from the cycle a synchronized stop starts to the end of the run
``cut``                the cut index, 0-based; -1 outside the cuts
``face_fraction``      the fraction of the present axial pass done, 0..1
``feed_scale``         the feed in force as a share of the programmed one: the feed
                       override, 0 during a feed hold
``hob_override``       the hob speed override in force (the table follows)
``part``               the part (blank) being cut, 1-based
=====================  ==================================================================

For example, "the table stays coupled until X has retracted" reads: in every row with
``stopping == 1`` and ``act_X < x_clear``, ``coupling != 0``.

:func:`read_record` validates everything it returns and reports *every* problem in one
:class:`~hobsync.controller.errors.ProfileError` (file, ``table.key``, rule).

**A record is untrusted input.**  The readers (:func:`read_record`, :func:`read_events`,
:func:`~hobsync.controller.record.recorder.load`, :func:`gear_and_hob`,
:func:`~hobsync.controller.record.recorder.recover`) turn every damaged or hostile file
into a :class:`~hobsync.controller.errors.ProfileError`, never another exception, and
bound what they read (:mod:`.reading`):

* a ``.npz`` (and a ``.part``) of at most 2 GiB, unpacked too (5.7 hours of 2 ms cycles
  of the runtime's 26 columns; the recorder itself writes any length), with at most 256
  members, each a ``.npy`` array whose header is checked before anything is allocated; object
  arrays are refused (no pickle is ever loaded) and the zip's CRC-32 is checked, so a bit
  flip is an error, not a changed value;
* arrays 1-D real (integer or float, stored as float64); ``t_s``, ``sync_error_um`` and
  every position finite (positions may start with NaN, see above) and within
  :data:`MAX_ABS_VALUE` (the other columns are the runtime's: any real values);
* JSON (the meta, the ``.part`` sidecar, each event line) UTF-8, nested at most 32 levels,
  numbers finite (``NaN``/``Infinity`` are not JSON: the writers write null) and integers
  below 2**63; the meta at most 4 MiB, the events file at most 64 MiB, one event line at
  most 1 MiB, and each event a JSON object with the keys of :data:`EVENT_KINDS`;
* the meta keys the readers use of their kind (:data:`META_KINDS`, checked when present);
  ``meta.result`` (written by :meth:`~hobsync.controller.record.recorder.Recorder.close`)
  with ``completed`` true or false, ``cycles`` (when given) equal to the number of rows.
  A record without ``result`` is one recovered from a killed run: its outcome is
  "unknown" (:func:`run_outcome`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.errors import Problem, ProfileError

from .reading import (
    MAX_EVENT_LINE_BYTES,
    MAX_EVENTS_BYTES,
    MAX_META_BYTES,
    parse_json,
    read_npz,
    read_text,
)

#: axes whose actual and commanded positions every record carries
AXES = ("B", "C", "X", "Y", "Z")
#: the phases of a run, in code order: ``phase`` column value = index (append only, so the
#: codes of older records stay valid)
PHASES: tuple[str, ...] = (
    "start",
    "enable",
    "reference",
    "swivel",
    "approach",
    "ramp_hob",
    "engage",
    "infeed",
    "cut",
    "return",
    "shift",
    "retract",
    "hob_stop",
    "disengage",
    "stop",
    "done",
    "measure_phase",
    "jog",  #: a jog of the ready machine (not in a job's record)
)
PHASE_CODES: dict[str, int] = {name: i for i, name in enumerate(PHASES)}
#: the coupling states, in code order (``coupling`` column value = index)
COUPLING_STATES: tuple[str, ...] = ("disengaged", "syncing", "engaged")
#: the columns the runtime writes, in order
COLUMNS: tuple[str, ...] = (
    "t_s",
    *(f"{p}_{a}" for a in AXES for p in ("cmd", "act")),
    "sync_error_um",
    "sync_error_arcsec",
    *(f"vel_{a}" for a in AXES),
    "phase",
    "coupling",
    "stopping",
    "cut",
    "face_fraction",
    "feed_scale",
    "hob_override",
    "part",
)
#: the arrays a record must have (A is optional and then constant = meta swivel_deg)
REQUIRED_ARRAYS: tuple[str, ...] = (
    "t_s",
    *(f"{p}_{a}" for a in AXES for p in ("act", "cmd")),
    "sync_error_um",
)
#: the meta keys a record must have, with their JSON types
REQUIRED_META: dict[str, type | tuple[type, ...]] = {
    "gear": dict,
    "hob": dict,
    "job": dict,
    "machine": dict,
    "cycle_s": (int, float),
    "swivel_deg": (int, float),
}


#: the largest magnitude of t_s (s), sync_error_um (um) and every position (deg, mm): no run
#: comes near it, and angles beyond it lose the resolution the inspection needs
MAX_ABS_VALUE = 1e9
#: the longest cycle a record may state, s
MAX_CYCLE_S = 10.0
#: the arrays whose values must be finite and within MAX_ABS_VALUE (and every act_*, cmd_*)
BOUNDED_ARRAYS = ("t_s", "sync_error_um")
#: the meta keys the readers use, with their JSON kinds (checked wherever present; the
#: gear and hob tables are checked in full by :func:`gear_and_hob`)
META_KINDS: dict[str, str] = {
    "gear": "table",
    "hob": "table",
    "job": "table",
    "machine": "table",
    "cycle_s": "number",
    "swivel_deg": "number",
    "columns": "list[str]",
    "gear.teeth": "int",
    "gear.normal_module_mm": "number",
    "gear.helix_angle_deg": "number",
    "job.face_z0_mm": "number|null",
    "job.blank_diameter_mm": "number|null",
    "job.cuts": "list",
    "dry_run": "bool|null",
    "realtime": "bool|null",
    "infeed_correction_mm": "number|null",
    "measured_span_mm": "number|null",
    "recovered": "bool",
    "recovered_dropped_bytes": "int",
    "result": "table",
    "result.completed": "bool",
    "result.stop_reason": "str|null",
    "result.cycles": "int",
    "result.aborted_before_start": "bool",
    "result.homed": "list[str]",
    "result.phase_deg": "number|null",
    "result.phase_measured_deg": "number|null",
}
#: the keys of an event line and their kinds (``|optional``: may be left out)
EVENT_KINDS: dict[str, str] = {
    "t_s": "number|null",
    "kind": "str",
    "message": "str",
    "cycle": "int|optional",
    "axis": "str|null|optional",
    "code": "int|null|optional",
}
#: at most this many problems of an events file are listed (and a count of the rest)
MAX_LISTED_PROBLEMS = 10


def record_files(path: str | Path) -> tuple[Path, Path]:
    """``(NAME.npz, NAME.events.jsonl)`` for ``NAME``, ``NAME.npz``, ``NAME.npz.part``,
    its sidecar ``NAME.npz.part.meta.json``, ``NAME.events.jsonl`` or a record folder
    ``NAME/``."""
    p = Path(path)
    if p.is_dir():
        return p / f"{p.name}.npz", p / f"{p.name}.events.jsonl"
    name = p.name
    for suffix in (".events.jsonl", ".npz.part.meta.json", ".npz.part", ".npz"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return p.with_name(name + ".npz"), p.with_name(name + ".events.jsonl")


def json_safe(v: Any) -> Any:
    """Plain JSON values: non-finite floats become null, numpy scalars plain numbers,
    tuples lists, and anything else its ``str``."""
    if isinstance(v, Mapping):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, str | int | float | bool) or v is None:
        return v
    return str(v)


def write_record(
    path: str | Path,
    arrays: Mapping[str, Any],
    meta: Mapping[str, Any],
    *,
    events: list[dict[str, Any]] | None = None,
) -> Path:
    """Write ``arrays`` and ``meta`` as a record; returns the path of the ``.npz``.

    ``path`` ending in ``.npz`` is written exactly there (the runtime's recorder writes a
    temporary name and renames it); otherwise ``NAME.npz`` is derived as in
    :func:`record_files`.  The file is written to a temporary name and renamed, so a
    reader never sees half a record.  ``events`` (if given) are written as JSON lines.
    Arrays are stored as 1-D float64; arrays of unequal length are refused.
    """
    npz = Path(path) if str(path).endswith(".npz") else record_files(path)[0]
    out: dict[str, np.ndarray] = {}
    lengths = set()
    for name, values in arrays.items():
        a = np.asarray(values, dtype=np.float64)
        if a.ndim != 1:
            raise ValueError(f"record array {name!r} must be 1-D, got shape {a.shape}")
        out[name] = np.ascontiguousarray(a)
        lengths.add(a.size)
    if len(lengths) > 1:
        raise ValueError(f"record arrays have unequal lengths {sorted(lengths)}")
    if "meta_json" in out:
        raise ValueError("'meta_json' is reserved for the meta data")
    npz.parent.mkdir(parents=True, exist_ok=True)
    tmp = npz.with_name(npz.name + ".writing")
    with open(tmp, "wb") as f:
        np.savez(f, meta_json=np.array(json.dumps(json_safe(meta))), **out)  # type: ignore[arg-type]
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, npz)
    if events is not None:
        ev = record_files(npz)[1]
        ev.write_text("".join(json.dumps(json_safe(e)) + "\n" for e in events), encoding="utf-8")
    return npz


def read_record(
    path: str | Path, *, allow_short: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and validate a record: ``(arrays, meta)``.

    Raises :class:`ProfileError` listing every problem: a missing or unreadable file, a
    missing or malformed array (not 1-D numeric, not the common length, NaN/inf, beyond
    :data:`MAX_ABS_VALUE`, time not strictly increasing),
    missing or mistyped meta keys (:data:`META_KINDS`), a ``result`` that contradicts the
    rows.  Axis positions (``act_*``, ``cmd_*``) may start with NaN: the axis was not
    referenced yet, so its machine position was unknown.  Gear and hob tables are
    validated by :mod:`hobsync.controller.config.profiles` when they are used (see
    :func:`gear_and_hob`).

    A record returned has at least 2 cycles, unless ``allow_short``: then a record of 0
    or 1 cycles is valid too (a run that ended before or in its first cycle, e.g. a drive
    that never booted: its events say why).  Readers that need motion (``hobsync
    inspect``) keep the default; the runtime's own readers (``hobsync replay``) pass
    ``allow_short=True``.
    """
    npz, _ = record_files(path)
    disp = str(npz)
    if not npz.is_file():
        raise ProfileError([Problem(disp, "(file)", _missing_rule(npz))])
    raw = read_npz(npz)
    problems: list[Problem] = []
    meta = _read_meta(disp, raw.pop("meta_json", None), problems)
    arrays = _read_arrays(disp, raw, problems)
    t = arrays.get("t_s")
    if t is not None and np.isfinite(t).all():
        if t.size < 2 and not allow_short:
            problems.append(
                Problem(
                    disp,
                    "arrays.t_s",
                    f"a record needs at least 2 cycles, this one has {t.size} (the run ended before it "
                    "moved: see its events file)",
                )
            )
        elif t.size >= 2 and not (np.diff(t) > 0).all():
            problems.append(Problem(disp, "arrays.t_s", "time must increase strictly from cycle to cycle"))
        _check_result(disp, meta, t.size, problems)
    if problems:
        raise ProfileError(problems)
    return arrays, meta


def _missing_rule(npz: Path) -> str:
    """The rule of a missing record; it names the ``.part`` a killed run left, if any."""
    part = npz.with_name(npz.name + ".part")
    if part.is_file():
        name = str(npz)[: -len(".npz")]
        return (
            f"no such record, but a killed run left {part.name}: `hobsync replay {name}` or "
            f"`hobsync inspect {name}` recovers it (hobsync.controller.record.recorder.recover)"
        )
    return "no such record (expected NAME.npz)"


def _lookup(meta: Mapping[str, Any], dotted: str) -> tuple[bool, Any]:
    """``(present, value)`` of a dotted key in nested tables."""
    v: Any = meta
    for part in dotted.split("."):
        if not isinstance(v, Mapping) or part not in v:
            return False, None
        v = v[part]
    return True, v


def _kind_ok(v: Any, kind: str) -> bool:
    base, _, nullable = kind.partition("|")
    if v is None:
        return nullable == "null"
    if base == "number":
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if base == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if base == "list[str]":
        return isinstance(v, list) and all(isinstance(x, str) for x in v)
    return isinstance(v, _KIND_TYPES[base])


_KIND_TYPES: dict[str, type] = {"table": dict, "bool": bool, "str": str, "list": list}
_KIND_WORDS = {
    "table": "a table",
    "number": "a finite number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "list": "a list",
    "list[str]": "a list of strings",
}


def _read_meta(disp: str, raw_meta: np.ndarray | None, problems: list[Problem]) -> dict[str, Any]:
    """The meta object of a record, its keys checked (problems appended)."""
    if raw_meta is None:
        problems.append(Problem(disp, "meta_json", "missing (a 0-d string array with the meta JSON)"))
        return {}
    if raw_meta.shape != () or raw_meta.dtype.kind != "U":
        problems.append(
            Problem(disp, "meta_json", f"must be a 0-d string array, got {raw_meta.dtype} {raw_meta.shape}")
        )
        return {}
    text = str(raw_meta[()])
    if len(text) > MAX_META_BYTES:
        problems.append(Problem(disp, "meta_json", f"{len(text)} characters: more than {MAX_META_BYTES}"))
        return {}
    try:
        loaded = parse_json(text)
    except ValueError as exc:
        problems.append(Problem(disp, "meta_json", str(exc)))
        return {}
    if not isinstance(loaded, dict):
        problems.append(Problem(disp, "meta_json", "must hold a JSON object"))
        return {}
    _check_meta(disp, loaded, problems)
    return loaded


def _check_meta(disp: str, meta: Mapping[str, Any], problems: list[Problem]) -> None:
    """The required meta keys (:data:`REQUIRED_META`) and the kinds of every key the
    readers use (:data:`META_KINDS`); problems appended."""
    for key in REQUIRED_META:
        if key not in meta:
            problems.append(Problem(disp, f"meta.{key}", "missing required key"))
    for key, kind in META_KINDS.items():
        present, v = _lookup(meta, key)
        if present and not _kind_ok(v, kind):
            want = _KIND_WORDS[kind.partition("|")[0]] + (" or null" if kind.endswith("|null") else "")
            got = type(v).__name__ if v is not None else "null"
            problems.append(Problem(disp, f"meta.{key}", f"must be {want}, got {got} {_short(v)}"))
    cycle = meta.get("cycle_s")
    if _kind_ok(cycle, "number") and not 0 < cycle <= MAX_CYCLE_S:
        problems.append(Problem(disp, "meta.cycle_s", f"must be in (0, {MAX_CYCLE_S:g}] s, got {cycle!r}"))
    swivel = meta.get("swivel_deg")
    if _kind_ok(swivel, "number") and not abs(swivel) <= 360:
        problems.append(Problem(disp, "meta.swivel_deg", f"must be in [-360, 360] deg, got {swivel!r}"))


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _check_result(disp: str, meta: Mapping[str, Any], rows: int, problems: list[Problem]) -> None:
    """``meta.result`` (written when a run closes its record) must agree with the rows."""
    result = meta.get("result")
    if not isinstance(result, dict):
        return  # no result (a recovered record), or a mistyped one (_check_meta said so)
    if "completed" not in result:
        problems.append(Problem(disp, "meta.result.completed", "missing required key"))
    cycles = result.get("cycles")
    if _kind_ok(cycles, "int") and (cycles < 0 or cycles != rows):
        problems.append(
            Problem(disp, "meta.result.cycles", f"says {cycles} cycles, the record has {rows} rows")
        )
    if result.get("aborted_before_start") is True and rows != 0:
        problems.append(
            Problem(disp, "meta.result.aborted_before_start", f"true, but the record has {rows} rows")
        )


def run_outcome(meta: Mapping[str, Any]) -> str:
    """``"completed"``, ``"stopped"`` or ``"unknown"`` (no ``result``: a run killed before
    it closed its record) of a record :func:`read_record` accepted."""
    result = meta.get("result")
    if not isinstance(result, dict):
        return "unknown"
    return "completed" if result.get("completed") is True else "stopped"


def _read_arrays(disp: str, raw: dict[str, np.ndarray], problems: list[Problem]) -> dict[str, np.ndarray]:
    """The arrays of a record as float64, each checked (problems appended)."""
    arrays: dict[str, np.ndarray] = {}
    n_ref = raw["t_s"].size if "t_s" in raw and raw["t_s"].ndim == 1 else None
    for name in REQUIRED_ARRAYS:
        if name not in raw:
            problems.append(Problem(disp, f"arrays.{name}", "missing required array"))
    for name, a in raw.items():
        if a.ndim != 1 or a.dtype.kind not in "iuf":
            problems.append(
                Problem(disp, f"arrays.{name}", f"must be a 1-D real array, got {a.dtype} {a.shape}")
            )
            continue
        if n_ref is not None and a.size != n_ref:
            problems.append(Problem(disp, f"arrays.{name}", f"has {a.size} entries, t_s has {n_ref}"))
            continue
        a = a.astype(np.float64)
        rule = _value_problem(name, a)
        if rule:
            problems.append(Problem(disp, f"arrays.{name}", rule))
        arrays[name] = a
    return arrays


def _value_problem(name: str, a: np.ndarray) -> str | None:
    """What is wrong with the values of array ``name`` (None: nothing)."""
    if name not in BOUNDED_ARRAYS and not name.startswith(("act_", "cmd_")):
        return None
    bad = ~np.isfinite(a)
    if name.startswith(("act_", "cmd_")) and bad.any():
        # positions are NaN while an axis is not referenced yet: allowed as a leading run
        lead = int(np.argmin(np.isnan(a))) if not np.isnan(a).all() else a.size
        bad[:lead] = False
    if bad.any():
        return f"{int(bad.sum())} entries are NaN or inf (first at {int(np.argmax(bad))})"
    with np.errstate(invalid="ignore"):
        big = np.abs(a) > MAX_ABS_VALUE
    if big.any():
        first = int(np.argmax(big))
        return f"{int(big.sum())} entries beyond +-{MAX_ABS_VALUE:g} (first at {first}: {a[first]!r})"
    return None


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """The event log of a record (empty if the record has none): one JSON object per line,
    each line at most :data:`MAX_EVENT_LINE_BYTES`, UTF-8, nested at most
    :data:`MAX_JSON_DEPTH` deep, with the keys of :data:`EVENT_KINDS` of their kinds."""
    _, ev = record_files(path)
    if not ev.is_file():
        return []
    text = read_text(ev, MAX_EVENTS_BYTES)
    disp = str(ev)
    out: list[dict[str, Any]] = []
    problems: list[Problem] = []
    for i, line in enumerate(text.split("\n"), 1):  # JSON Lines: "\n" ends a line, nothing else
        line = line.removesuffix("\r")
        if not line.strip():
            continue
        rule = _event_problem(line)
        if isinstance(rule, str):
            problems.append(Problem(disp, f"events line {i}", rule))
        else:
            out.append(rule)
    if len(problems) > MAX_LISTED_PROBLEMS:
        more = len(problems) - MAX_LISTED_PROBLEMS
        problems = problems[:MAX_LISTED_PROBLEMS]
        problems.append(Problem(disp, "events", f"and {more} more lines with problems"))
    if problems:
        raise ProfileError(problems)
    return out


def _event_problem(line: str) -> dict[str, Any] | str:
    """The event on ``line``, or the rule it breaks."""
    if len(line.encode("utf-8", "surrogatepass")) > MAX_EVENT_LINE_BYTES:
        return f"longer than {MAX_EVENT_LINE_BYTES} bytes"
    try:
        event = parse_json(line)
    except ValueError as exc:
        return str(exc)
    if not isinstance(event, dict):
        return f"must be a JSON object, got {type(event).__name__}"
    for key, kind in EVENT_KINDS.items():
        if key not in event:
            if not kind.endswith("|optional"):
                return f"{key}: missing required key"
        elif not _kind_ok(event[key], kind.removesuffix("|optional")):
            return f"{key}: must be {_KIND_WORDS[kind.partition('|')[0]]}, got {_short(event[key])}"
    return event


def gear_and_hob(meta: Mapping[str, Any], file: str) -> tuple[Any, Any]:
    """The :class:`Gear` and :class:`Hob` of a record's meta data, validated by the profile
    schema (every problem reported, keys named ``meta.gear.KEY``)."""
    from hobsync.controller.config.profiles import Loader, gear_from, hob_from

    problems = [
        Problem(file, f"meta.{key}", "missing, or not a table")
        for key in ("gear", "hob")
        if not isinstance(meta.get(key), dict)
    ]
    if problems:
        raise ProfileError(problems)
    lo = Loader()
    gear = gear_from(file, {"gear": dict(meta["gear"])}, lo)
    hob = hob_from(file, {"hob": dict(meta["hob"])}, lo)
    if lo.problems:
        raise ProfileError([Problem(p.file, f"meta.{p.key}", p.rule) for p in lo.problems])
    return gear, hob
