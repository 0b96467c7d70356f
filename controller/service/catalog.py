"""What the service lists: the jobs it can load and the records it wrote.

* Jobs: the built-in ones (``profiles/jobs``) and the local ones (``*.toml`` in the jobs
  folder, ``hobsync serve --jobs DIR``, and in the profile folder's ``jobs/``, ``--profiles``).
* Records: every ``NAME.npz`` in the record folder; a record that is still being written
  (only ``NAME.npz.part``) is listed as ``open``.  The detail of one record is its result,
  the sync-error summary (:func:`hobsync.controller.record.summary.summarize_record`) and,
  for a completed cut that is not a dry run, the inspection of the gear
  (:func:`hobsync.controller.inspect.inspect_record`).
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.config.loader import builtin_profiles
from hobsync.controller.errors import HobsyncError

INSPECTIONS_KEPT = 4  #: inspections kept in memory (the newest records' ones)
NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


def job_list(job_dirs: list[Path]) -> list[dict[str, str]]:
    out = [{"name": n, "source": "built-in"} for n in builtin_profiles()["jobs"]]
    for d in job_dirs:
        if d.is_dir():
            out += [{"name": p.stem, "source": str(p)} for p in sorted(d.glob("*.toml"))]
    return out


def record_list(record_dir: Path) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    if not record_dir.is_dir():
        return out
    for p in sorted(record_dir.glob("*.npz")):
        out.append({"name": p.stem, "open": False, "bytes": p.stat().st_size, **_list_meta(p)})
    for p in sorted(record_dir.glob("*.npz.part")):
        name = p.name.removesuffix(".npz.part")
        if not (record_dir / f"{name}.npz").exists():
            out.append({"name": name, "open": True, "bytes": p.stat().st_size})
    return out


def job_ref(ref: str, job_dirs: list[Path]) -> str:
    """A job name of a local jobs folder to its path (the first folder that has it);
    anything else as given (a path or a built-in name)."""
    if "/" not in ref:
        for d in job_dirs:
            if (d / f"{ref}.toml").is_file():
                return str(d / f"{ref}.toml")
    return ref


def record_path(record_dir: Path, name: str) -> Path | None:
    """The completed record ``name`` in ``record_dir`` (None: no such record, or a name
    that is not a plain record name)."""
    if not name or set(name) - NAME_CHARS or name.startswith("."):
        return None
    path = record_dir / f"{name}.npz"
    return path if path.is_file() else None


class _Inspections:
    """The inspection of a record, computed once per record version (it takes seconds):
    the record's detail and its charts share it."""

    def __init__(self, size: int):
        self.size = size
        self._lock = threading.Lock()
        self._kept: OrderedDict[tuple[str, int], Any] = OrderedDict()

    def __call__(self, path: Path) -> Any:
        from hobsync.controller.inspect import inspect_record

        key = (str(path.resolve()), path.stat().st_mtime_ns)
        with self._lock:
            if key not in self._kept:
                self._kept[key] = inspect_record(path)
                while len(self._kept) > self.size:
                    self._kept.popitem(last=False)
            return self._kept[key]


inspection_of = _Inspections(INSPECTIONS_KEPT)


def _list_meta(path: Path) -> dict[str, Any]:
    """What the record list shows of a record: its job, part, result and start time, read
    from the meta alone (one member of the ``.npz``; the arrays are not read)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
    except (OSError, KeyError, ValueError) as exc:
        return {"error": f"unreadable: {exc}"}
    if not isinstance(meta, dict):
        return {"error": "unreadable: the meta is not a table"}
    job = meta.get("job")
    return jsonable(
        {
            "job": job.get("name") if isinstance(job, dict) else job,
            "part": meta.get("part"),
            "dry_run": bool(meta.get("dry_run")),
            "result": meta.get("result") if isinstance(meta.get("result"), dict) else None,
            "modified_unix_s": path.stat().st_mtime,
        }
    )


def record_detail(record_dir: Path, name: str) -> dict[str, Any] | None:
    """The detail of record ``name`` (None: there is none of that name)."""
    path = record_path(record_dir, name)
    if path is None:
        return None
    from hobsync.controller.record.recorder import load
    from hobsync.controller.record.summary import summarize_record

    arrays, meta, events = load(path)
    result = meta.get("result", {})
    detail: dict[str, Any] = {
        "name": name,
        "result": result,
        "part": meta.get("part"),
        "summary": summarize_record(arrays, meta),
        "events": len(events),
        "inspection": None,
        "inspection_note": None,
    }
    if not result.get("completed"):
        detail["inspection_note"] = "the run did not complete: no gear to inspect"
    elif meta.get("dry_run"):
        detail["inspection_note"] = "a dry run cuts nothing"
    else:
        try:
            detail["inspection"] = inspection_of(path).to_dict()
        except HobsyncError as exc:
            detail["inspection_note"] = f"inspection not possible: {exc}"
    return jsonable(detail)


def jsonable(obj: Any) -> Any:
    """Plain JSON values: numpy scalars and arrays as Python ones, NaN and infinities as
    None (JSON has neither)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
