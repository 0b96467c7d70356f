"""The control API over HTTP with JSON: a FastAPI application around one
:class:`~hobsync.controller.control.controller.MachineController`.

Every route calls the controller's methods; none keeps state of its own.  ``docs/control.md``
has the table of routes, bodies and answers.  The answers to errors, always JSON:

* ``400`` a malformed body (not JSON, a missing or extra field, a wrong type, a value out
  of range): ``{"error": ...}``;
* ``401`` a request without the right ``Authorization: Bearer TOKEN`` when the service has a
  token (nothing happens); only the web HMI's own files (``/``, ``/ui/...``) are served
  without it;
* ``404`` an unknown record;
* ``409`` a command that is illegal in the present state: ``{"error", "state", "command"}``;
* ``422`` a job that does not validate: ``{"problems": [{"file", "key", "rule"}]}``.

``GET /api/events`` is a Server-Sent Events stream: an ``event: status`` with the snapshot
every :data:`SSE_STATUS_EVERY_S`, and an ``event: log`` for every entry of the event log
(``id`` = its sequence number; a client that reconnects with ``Last-Event-ID`` gets the
entries it missed, as far as the log still holds them).
"""

from __future__ import annotations

import asyncio
import hmac
import json
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Body, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr
from sse_starlette.sse import EventSourceResponse

from hobsync.controller.control.controller import MachineController
from hobsync.controller.control.state import BadCommand, CommandRefused
from hobsync.controller.errors import HobsyncError

from .catalog import job_list, job_ref, record_detail, record_list
from .profile_routes import profile_routes
from .profile_store import ProfileStore
from .web_routes import web_routes

SSE_STATUS_EVERY_S = 0.05  #: the status snapshot goes out on the stream at 20 Hz
SSE_PING_S = 15.0  #: a comment line keeps idle proxies from closing the stream

Number = StrictFloat | StrictInt


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class JobBody(_Body):
    job: StrictStr = Field(min_length=1, max_length=4096)


class StartBody(_Body):
    unattended: StrictBool = False  #: confirm the prompts as they come (like ``run --yes``)


class ConfirmBody(_Body):
    id: StrictStr = Field(min_length=1, max_length=64)


class MeasurementBody(_Body):
    """A part's measured span W_k or over-balls dimension M_dK, mm (one of them)."""

    span_mm: Number | None = None
    over_balls_mm: Number | None = None


class OverridesBody(_Body):
    feed: Number | None = None
    hob: Number | None = None


class JogBody(_Body):
    """One of: ``distance_mm`` / ``velocity_mm_per_s`` (X, Y, Z), ``distance_deg`` /
    ``velocity_deg_per_s`` (A).  A velocity jog runs while it is repeated (keep-alive)."""

    axis: Literal["X", "Y", "Z", "A", "B", "C"]
    distance_mm: Number | None = None
    distance_deg: Number | None = None
    velocity_mm_per_s: Number | None = None
    velocity_deg_per_s: Number | None = None


class TokenCheck:
    """Every request needs ``Authorization: Bearer TOKEN``; without it the answer is 401 and
    the request goes no further.  A plain ASGI middleware: it costs a read almost nothing
    (Starlette's ``BaseHTTPMiddleware`` wraps every request in extra tasks and streams)."""

    def __init__(self, app: Any, token: str):
        self.app = app
        self.expected = f"Bearer {token}".encode()

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] == "http" and not _public(scope.get("path", "")):
            given = dict(scope.get("headers") or ()).get(b"authorization", b"")
            if not hmac.compare_digest(given, self.expected):
                answer = _error(401, "this service needs 'Authorization: Bearer TOKEN' (its --token-file)")
                await answer(scope, receive, send)
                return
        await self.app(scope, receive, send)


def _public(path: str) -> bool:
    """The web HMI's page and files (no machine data in them): served without the token;
    the page sends it with every /api call."""
    return path == "/" or path.startswith("/ui/")


def _error(status: int, message: str, **fields: Any) -> JSONResponse:
    return JSONResponse({"error": message, **fields}, status_code=status)


def make_app(
    ctl: MachineController,
    *,
    token: str | None = None,
    jobs_dir: Path | None = None,
    profiles_dir: Path | None = None,
) -> FastAPI:
    """The application serving ``ctl``; with ``token`` every request needs it."""
    app = FastAPI(title="hobsync", version="1", docs_url="/api/docs", openapi_url="/api/openapi.json")
    store = ProfileStore(profiles_dir or Path("hobsync-profiles"))
    # local jobs: the --jobs folder, then the profile folder's jobs/ (the profile API's)
    job_dirs = [d for d in (jobs_dir, store.root / "jobs") if d is not None]
    _guard(app, ctl, token)
    _reading_routes(app, ctl, job_dirs)
    _command_routes(app, ctl, job_dirs)
    profile_routes(app, store)
    web_routes(app, ctl, store, job_dirs)
    return app


def _guard(app: FastAPI, ctl: MachineController, token: str | None) -> None:
    """The token check and the error answers (module docstring)."""

    if token is not None:
        app.add_middleware(TokenCheck, token=token)

    @app.exception_handler(RequestValidationError)
    async def bad_body(_request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = []
        for e in exc.errors():
            where = ".".join(str(x) for x in e.get("loc", ()) if x != "body") or "body"
            parts.append(f"{where}: {e.get('msg', 'invalid')}")
        return _error(400, "; ".join(parts) or "malformed body")

    @app.exception_handler(CommandRefused)
    async def refused(_request: Request, exc: CommandRefused) -> JSONResponse:
        return _error(409, str(exc), state=exc.state.value, command=exc.command)

    @app.exception_handler(BadCommand)
    async def bad_command(_request: Request, exc: BadCommand) -> JSONResponse:
        return _error(400, str(exc))

    @app.exception_handler(HobsyncError)
    async def hobsync_error(_request: Request, exc: HobsyncError) -> JSONResponse:
        return _error(409, str(exc), state=ctl.state.value)


def _reading_routes(app: FastAPI, ctl: MachineController, job_dirs: list[Path]) -> None:
    @app.get("/api/status")
    async def status() -> Response:
        # the snapshot's JSON, made once per snapshot; async: no thread hop per read
        return Response(ctl.status_json(), media_type="application/json")

    @app.get("/api/events")
    async def events(request: Request) -> EventSourceResponse:
        last = request.headers.get("last-event-id", "")
        seq = int(last) if last.isdigit() else ctl.latest_seq

        async def stream() -> Any:
            nonlocal seq
            while not await request.is_disconnected():
                for e in ctl.events_since(seq):
                    seq = e["seq"]
                    yield {"event": "log", "id": str(seq), "data": json.dumps(e, default=str)}
                yield {"event": "status", "data": ctl.status_json().decode()}
                await asyncio.sleep(SSE_STATUS_EVERY_S)

        return EventSourceResponse(stream(), ping=int(SSE_PING_S))

    @app.get("/api/jobs")
    def jobs() -> dict[str, Any]:
        return {"jobs": job_list(job_dirs), "loaded": _loaded(ctl)}

    @app.get("/api/schema/{kind}")
    def profile_schema(kind: str) -> Any:
        from hobsync.controller.config.schema import KINDS, schema

        if kind not in KINDS:
            return _error(404, f"no schema {kind!r} (kinds: {', '.join(KINDS)})")
        return schema(kind)

    @app.get("/api/records")
    def records() -> dict[str, Any]:
        return {"records": record_list(ctl.record_dir)}

    @app.get("/api/records/{name}")
    def record(name: str) -> Any:
        detail = record_detail(ctl.record_dir, name)
        if detail is None:
            return _error(404, f"no record {name!r} in {ctl.record_dir}")
        return detail


def _command_routes(app: FastAPI, ctl: MachineController, job_dirs: list[Path]) -> None:
    def done(**extra: Any) -> dict[str, Any]:
        return {"ok": True, "state": ctl.state.value, **extra}

    @app.post("/api/job")
    def load(body: JobBody) -> Any:
        problems = ctl.load(job_ref(body.job, job_dirs))
        if problems:
            return JSONResponse(
                {"problems": [{"file": p.file, "key": p.key, "rule": p.rule} for p in problems]},
                status_code=422,
            )
        return done(job=body.job)

    @app.post("/api/home")
    def home() -> dict[str, Any]:
        ctl.home()
        return done()

    @app.post("/api/cycle/start")
    def start(body: Annotated[StartBody | None, Body()] = None) -> dict[str, Any]:
        record_path = ctl.start(unattended=body.unattended if body is not None else False)
        return done(record=record_path.name)

    @app.post("/api/cycle/hold")
    def hold() -> dict[str, Any]:
        ctl.hold()
        return done()

    @app.post("/api/cycle/resume")
    def resume() -> dict[str, Any]:
        ctl.resume()
        return done()

    @app.post("/api/cycle/stop")
    def stop() -> dict[str, Any]:
        ctl.stop()
        return done()

    @app.post("/api/estop")
    def estop() -> dict[str, Any]:
        ctl.estop()
        return done()

    @app.post("/api/reset")
    def reset() -> dict[str, Any]:
        ctl.reset()
        return done()

    @app.post("/api/confirm")
    def confirm(body: ConfirmBody) -> dict[str, Any]:
        ctl.confirm(body.id)
        return done(confirmed=body.id)

    @app.post("/api/measurement")
    def measurement(body: MeasurementBody) -> Any:
        span, balls = body.span_mm, body.over_balls_mm
        if (span is None) == (balls is None):
            return _error(400, "give span_mm or over_balls_mm (one of them)")
        return done(**ctl.measured(span_mm=span, over_balls_mm=balls))

    @app.put("/api/overrides")
    def overrides(body: OverridesBody) -> Any:
        if body.feed is None and body.hob is None:
            return _error(400, "give feed, hob or both")
        ctl.set_override(feed=body.feed, hob=body.hob)
        return done(feed=body.feed, hob=body.hob)

    @app.post("/api/jog")
    def jog(body: JogBody) -> Any:
        unit = "deg" if body.axis == "A" else "mm"
        given = {k: v for k, v in body.model_dump().items() if k != "axis" and v is not None}
        allowed = {f"distance_{unit}", f"velocity_{unit}_per_s"}
        if len(given) != 1 or not set(given) <= allowed:
            names = " or ".join(sorted(allowed))
            return _error(400, f"jog {body.axis} needs one of {names} (and nothing else)")
        ((key, value),) = given.items()
        if key.startswith("distance"):
            ctl.jog(body.axis, float(value))
        else:
            ctl.jog(body.axis, velocity=float(value))
        return done(axis=body.axis, **given)


def _loaded(ctl: MachineController) -> str | None:
    job = ctl.job
    return (job.name or job.file) if job is not None else None
