"""The profile API: ``/api/profiles/{kind}`` and ``/api/profiles/{kind}/{name}`` over a
:class:`~.profile_store.ProfileStore` (its module docstring has the rules).

* ``GET /api/profiles/{kind}``: the names, built-in and local.
* ``GET /api/profiles/{kind}/{name}``: ``{"kind", "name", "source", "text", "data",
  "inherited", "etag"}`` and the ``ETag`` header (``inherited``: the document merged with
  its ``extends`` chain, or None).
* ``PUT /api/profiles/{kind}/{name}`` with ``{"text": TOML}`` or ``{"data": {...}}`` (a JSON
  object, written as TOML) and ``If-Match: ETAG`` when the profile exists: 200 with the new
  ETag; 422 ``{"problems": [...]}`` and nothing written; 409 a stale or missing ETag
  (``etag``: the present one); 403 a built-in name; 400 a name that is a path.
* ``DELETE /api/profiles/{kind}/{name}`` with ``If-Match``: 200; 404, 403, 409 as above
  (409 also when another local profile uses it).
* 507: the folder cannot be written (the path and the reason).
"""

from __future__ import annotations

from typing import Any

import tomli_w
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StrictStr

from .profile_store import Conflict, Invalid, ProfileStore, StoreError


class ProfileBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    text: StrictStr | None = Field(default=None, max_length=1_000_000)
    data: dict[str, Any] | None = None


def _answer(exc: StoreError) -> JSONResponse:
    body: dict[str, Any] = {"error": str(exc)}
    if isinstance(exc, Invalid):
        body = {"problems": [{"file": p.file, "key": p.key, "rule": p.rule} for p in exc.problems]}
    if isinstance(exc, Conflict):
        body["etag"] = exc.etag
    return JSONResponse(body, status_code=exc.status)


def profile_routes(app: FastAPI, store: ProfileStore) -> None:
    @app.get("/api/profiles/{kind}")
    def names(kind: str) -> Any:
        try:
            return {"kind": kind, "profiles": store.names(kind), "folder": str(store.root)}
        except StoreError as exc:
            return _answer(exc)

    @app.get("/api/profiles/{kind}/{name:path}")
    def read(kind: str, name: str) -> Any:
        try:
            doc = store.get(kind, name)
        except StoreError as exc:
            return _answer(exc)
        return JSONResponse(doc, headers={"ETag": doc["etag"]})

    @app.put("/api/profiles/{kind}/{name:path}")
    def write(kind: str, name: str, body: ProfileBody, request: Request) -> Any:
        if (body.text is None) == (body.data is None):
            return JSONResponse({"error": "give text (TOML) or data (a JSON object), one of them"}, 400)
        try:
            text = body.text if body.text is not None else tomli_w.dumps(body.data or {})
        except (TypeError, ValueError) as exc:
            return JSONResponse({"error": f"data cannot be written as TOML: {exc}"}, 400)
        try:
            done = store.put(kind, name, text, request.headers.get("if-match"))
        except StoreError as exc:
            return _answer(exc)
        return JSONResponse({"ok": True, **done}, headers={"ETag": done["etag"]})

    @app.delete("/api/profiles/{kind}/{name:path}")
    def remove(kind: str, name: str, request: Request) -> Any:
        try:
            store.delete(kind, name, request.headers.get("if-match"))
        except StoreError as exc:
            return _answer(exc)
        return {"ok": True, "kind": kind, "name": name}
