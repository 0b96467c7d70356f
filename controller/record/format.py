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
=====================  ==================================================================

For example, "the table stays coupled until X has retracted" reads: in every row with
``stopping == 1`` and ``act_X < x_clear``, ``coupling != 0``.

:func:`read_record` validates everything it returns and reports *every* problem in one
:class:`~hobsync.controller.errors.ProfileError` (file, ``table.key``, rule).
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


def record_files(path: str | Path) -> tuple[Path, Path]:
    """``(NAME.npz, NAME.events.jsonl)`` for ``NAME``, ``NAME.npz``, ``NAME.npz.part``,
    ``NAME.events.jsonl`` or a record folder ``NAME/``."""
    p = Path(path)
    if p.is_dir():
        return p / f"{p.name}.npz", p / f"{p.name}.events.jsonl"
    name = p.name
    for suffix in (".events.jsonl", ".npz.part", ".npz"):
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

    Raises :class:`ProfileError` listing every problem: a missing file, a missing or
    malformed array (not 1-D, not the common length, NaN/inf, time not strictly
    increasing), missing or mistyped meta keys.  Axis positions (``act_*``, ``cmd_*``) may
    start with NaN: the axis was not referenced yet, so its machine position was unknown.
    Gear and hob tables are validated by :mod:`hobsync.controller.config.profiles` when they are
    used (see :func:`gear_and_hob`).

    A record returned has at least 2 cycles, unless ``allow_short``: then a record of 0
    or 1 cycles is valid too (a run that ended before or in its first cycle, e.g. a drive
    that never booted: its events say why).  Readers that need motion (``hobsync
    inspect``) keep the default; the runtime's own readers (``hobsync replay``) pass
    ``allow_short=True``.
    """
    npz, _ = record_files(path)
    disp = str(npz)
    if not npz.is_file():
        raise ProfileError([Problem(disp, "(file)", "no such record (expected NAME.npz)")])
    try:
        with np.load(npz, allow_pickle=False) as z:
            raw = {k: np.array(z[k]) for k in z.files}
    except (OSError, ValueError) as exc:
        raise ProfileError([Problem(disp, "(file)", f"not a readable .npz record: {exc}")]) from exc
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
    if problems:
        raise ProfileError(problems)
    return arrays, meta


def _read_meta(disp: str, raw_meta: np.ndarray | None, problems: list[Problem]) -> dict[str, Any]:
    """The meta object of a record, its required keys checked (problems appended)."""
    if raw_meta is None:
        problems.append(Problem(disp, "meta_json", "missing (a 0-d string array with the meta JSON)"))
        return {}
    try:
        loaded = json.loads(str(raw_meta[()]))
    except json.JSONDecodeError as exc:
        problems.append(Problem(disp, "meta_json", f"not valid JSON: {exc}"))
        return {}
    if not isinstance(loaded, dict):
        problems.append(Problem(disp, "meta_json", "must hold a JSON object"))
        return {}
    meta: dict[str, Any] = loaded
    for key, kind in REQUIRED_META.items():
        if key not in meta:
            problems.append(Problem(disp, f"meta.{key}", "missing required key"))
        elif not isinstance(meta[key], kind) or isinstance(meta[key], bool):
            problems.append(Problem(disp, f"meta.{key}", f"has the wrong type {type(meta[key]).__name__}"))
        elif kind is not dict and not math.isfinite(float(meta[key])):
            problems.append(Problem(disp, f"meta.{key}", "must be a finite number"))
    if isinstance(meta.get("cycle_s"), int | float) and not meta["cycle_s"] > 0:
        problems.append(Problem(disp, "meta.cycle_s", "must be > 0"))
    return meta


def _read_arrays(disp: str, raw: dict[str, np.ndarray], problems: list[Problem]) -> dict[str, np.ndarray]:
    """The arrays of a record as float64, each checked (problems appended)."""
    arrays: dict[str, np.ndarray] = {}
    n_ref = raw["t_s"].size if "t_s" in raw and raw["t_s"].ndim == 1 else None
    for name in REQUIRED_ARRAYS:
        if name not in raw:
            problems.append(Problem(disp, f"arrays.{name}", "missing required array"))
    for name, a in raw.items():
        if a.ndim != 1 or not np.issubdtype(a.dtype, np.number):
            problems.append(
                Problem(disp, f"arrays.{name}", f"must be a 1-D numeric array, got {a.dtype} {a.shape}")
            )
            continue
        if n_ref is not None and a.size != n_ref:
            problems.append(Problem(disp, f"arrays.{name}", f"has {a.size} entries, t_s has {n_ref}"))
            continue
        a = a.astype(np.float64)
        if name in REQUIRED_ARRAYS or name == "act_A":
            bad = ~np.isfinite(a)
            if name.startswith(("act_", "cmd_")) and bad.any():
                # positions are NaN while an axis is not referenced yet: allowed as a leading run
                lead = int(np.argmin(np.isnan(a))) if not np.isnan(a).all() else a.size
                bad[:lead] = False
            if bad.any():
                problems.append(
                    Problem(
                        disp,
                        f"arrays.{name}",
                        f"{int(bad.sum())} entries are NaN or inf (first at {int(np.argmax(bad))})",
                    )
                )
        arrays[name] = a
    return arrays


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """The event log of a record (empty if the record has none)."""
    _, ev = record_files(path)
    if not ev.is_file():
        return []
    out: list[dict[str, Any]] = []
    for i, line in enumerate(ev.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ProfileError([Problem(str(ev), f"line {i}", f"not valid JSON: {exc}")]) from exc
    return out


def gear_and_hob(meta: Mapping[str, Any], file: str) -> tuple[Any, Any]:
    """The :class:`Gear` and :class:`Hob` of a record's meta data, validated by the profile
    schema (every problem reported, keys named ``meta.gear.KEY``)."""
    from hobsync.controller.config.profiles import Loader, gear_from, hob_from

    lo = Loader()
    gear = gear_from(file, {"gear": dict(meta.get("gear", {}))}, lo)
    hob = hob_from(file, {"hob": dict(meta.get("hob", {}))}, lo)
    if lo.problems:
        raise ProfileError([Problem(p.file, f"meta.{p.key}", p.rule) for p in lo.problems])
    return gear, hob
