"""What the web HMI needs beyond the control API, and the HMI itself.

* ``GET /`` the HMI's page, ``GET /ui/{file}`` its scripts and style (``web/``: plain HTML,
  CSS and JavaScript in the wheel, no build step, nothing from a CDN).  They hold no machine
  data, so they are served without the token; every ``/api`` call of the page carries it.
  The page is sent with a Content-Security-Policy that allows only this origin's scripts
  and styles: text from a profile can never run as script.
* ``GET /api/machine``: the machine's name, its axes and units, the override limits, the
  legal commands per state (the state machine's table, for the buttons).
* ``GET /api/jobs/{name}/sheet``: a job's setup sheet (the same as ``hobsync setup
  --json``), its cutting data (:meth:`~hobsync.controller.config.plan.JobPlan.cutting_data`),
  its shop warnings (undercut, no hunting tooth, ...) and the profiles it uses, each as
  ``{"kind", "name", "source"}`` for the profile API.
* ``GET /api/records/{name}/inspection.png`` and ``.../motion.png``: the inspection's
  profile, helix and pitch charts and the record's motion plot (matplotlib, as
  ``hobsync inspect --plot`` and ``hobsync replay --plot`` draw them).
"""

from __future__ import annotations

import io
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.responses import FileResponse, JSONResponse, Response

from hobsync.controller.config.loader import builtin_dir
from hobsync.controller.control.controller import MachineController
from hobsync.controller.control.state import LEGAL, State
from hobsync.controller.errors import HobsyncError, ProfileError

from .catalog import inspection_of, job_ref, jsonable, record_path
from .profile_store import KINDS as PROFILE_FOLDERS
from .profile_store import ProfileStore

WEB_DIR = Path(__file__).with_name("web")
WEB_FILES = frozenset(p.name for p in WEB_DIR.iterdir() if p.is_file())
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)
MEDIA = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}
CHARTS_KEPT = 8  #: charts drawn are kept (per record and its modification time)


def web_routes(app: FastAPI, ctl: MachineController, store: ProfileStore, job_dirs: list[Path]) -> None:
    headers = {
        "Content-Security-Policy": CSP,
        "X-Content-Type-Options": "nosniff",
        "Cache-Control": "no-cache",
    }

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(WEB_DIR / "index.html", media_type="text/html", headers=headers)

    @app.get("/ui/{file}", include_in_schema=False)
    def asset(file: str) -> Any:
        if file not in WEB_FILES:  # a fixed set: nothing else of the disk is reachable
            return JSONResponse({"error": f"no file {file!r}"}, 404)
        media = MEDIA.get(Path(file).suffix, "application/octet-stream")
        return FileResponse(WEB_DIR / file, media_type=media, headers=headers)

    @app.get("/api/machine")
    def machine() -> dict[str, Any]:
        m = ctl.machine
        return {
            "name": m.name,
            "file": m.file,
            "cycle_s": m.cycle_s,
            "axes": {k: {"unit": "deg" if a.rotary else "mm"} for k, a in m.axes.items()},
            "overrides": dict(m.overrides),
            "legal": {cmd: sorted(s.value for s in states) for cmd, states in LEGAL.items()},
            "states": [s.value for s in State],
        }

    @app.get("/api/jobs/{name}/sheet")
    def sheet(name: str) -> Any:
        try:
            return job_sheet(job_ref(name, job_dirs), store)
        except ProfileError as exc:
            problems = [{"file": p.file, "key": p.key, "rule": p.rule} for p in exc.problems]
            return JSONResponse({"problems": problems}, 422)

    charts = _Charts(ctl.record_dir)

    @app.get("/api/records/{name}/{chart}.png")
    def chart(name: str, chart: str) -> Any:
        if chart not in ("inspection", "motion"):
            return JSONResponse({"error": f"no chart {chart!r} (inspection, motion)"}, 404)
        try:
            png = charts.get(name, chart)
        except HobsyncError as exc:
            return JSONResponse({"error": str(exc)}, 409)
        if png is None:
            return JSONResponse({"error": f"no record {name!r} in {ctl.record_dir}"}, 404)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})


def job_sheet(ref: str, store: ProfileStore) -> dict[str, Any]:
    """The setup sheet, the cutting data and the profiles of job ``ref`` (ProfileError)."""
    from hobsync.controller.config.plan import JobPlan
    from hobsync.controller.config.profiles import load_job, resolve_path
    from hobsync.controller.kinematics.setup_sheet import setup_sheet

    job = load_job(resolve_path(ref, "jobs"))
    plan = JobPlan.of(job)
    return jsonable(
        {
            "job": job.name or Path(job.file).stem,
            "setup": setup_sheet(job.gear, job.hob, method=job.method, feed=job.feed_direction),
            "cutting": plan.cutting_data(),
            "warnings": [w.to_json() for w in plan.warnings()],
            "profiles": {
                "job": _profile_ref("job", job.file, store),
                "gear": _profile_ref("gear", job.gear_file, store),
                "hob": _profile_ref("hob", job.hob_file, store),
                "machine": _profile_ref("machine", job.machine.file, store),
            },
        }
    )


def _profile_ref(kind: str, file: str, store: ProfileStore) -> dict[str, Any]:
    """Where a profile file lives, for the profile API: a built-in name, a local name (the
    profile folder), or only a path (not editable through the API)."""
    p = Path(file).resolve()
    folder = PROFILE_FOLDERS[kind]
    if p.parent == builtin_dir(folder).resolve():
        return {"kind": kind, "name": p.stem, "source": "built-in"}
    if p.parent == (store.root / folder).resolve():
        return {"kind": kind, "name": p.stem, "source": "local"}
    return {"kind": kind, "name": p.stem, "source": "path", "path": str(p)}


class _Charts:
    """PNG charts of records, drawn once per record version (matplotlib, in the request's
    worker thread; one at a time, so two readers do not draw the same chart twice)."""

    def __init__(self, record_dir: Path):
        self.record_dir = record_dir
        self._lock = threading.Lock()
        self._kept: OrderedDict[tuple[str, str, int], bytes] = OrderedDict()

    def get(self, name: str, chart: str) -> bytes | None:
        path = record_path(self.record_dir, name)
        if path is None:
            return None
        key = (name, chart, path.stat().st_mtime_ns)
        with self._lock:
            if key not in self._kept:
                self._kept[key] = _draw(path, chart)
                while len(self._kept) > CHARTS_KEPT:
                    self._kept.popitem(last=False)
            return self._kept[key]


def _draw(path: Path, chart: str) -> bytes:
    import tempfile

    out = io.BytesIO()
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "chart.png"
        if chart == "inspection":
            from hobsync.controller.inspect.report import plot

            plot(inspection_of(path), png)
        else:
            from hobsync.controller.record.recorder import load
            from hobsync.controller.record.summary import plot as motion_plot

            arrays, meta, _ = load(path)
            motion_plot(arrays, str(png), title=path.stem, meta=meta)  # meta: the sync windows
        out.write(png.read_bytes())
    return out.getvalue()
