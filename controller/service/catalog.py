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

import math
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.config.loader import builtin_profiles
from hobsync.controller.errors import HobsyncError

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
        out.append({"name": p.stem, "open": False, "bytes": p.stat().st_size})
    for p in sorted(record_dir.glob("*.npz.part")):
        name = p.name.removesuffix(".npz.part")
        if not (record_dir / f"{name}.npz").exists():
            out.append({"name": name, "open": True, "bytes": p.stat().st_size})
    return out


def record_detail(record_dir: Path, name: str) -> dict[str, Any] | None:
    """The detail of record ``name`` (None: there is none of that name)."""
    if not name or set(name) - NAME_CHARS or name.startswith("."):
        return None
    path = record_dir / f"{name}.npz"
    if not path.is_file():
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
        from hobsync.controller.inspect import inspect_record

        try:
            detail["inspection"] = inspect_record(path).to_dict()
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
