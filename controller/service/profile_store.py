"""The local profile folder the service reads and writes (``hobsync serve --profiles DIR``).

Layout: ``DIR/gears``, ``DIR/hobs``, ``DIR/machines``, ``DIR/jobs``, one ``NAME.toml`` each,
as the built-in ``profiles/`` folder.  The rules:

* **Names** are ``[A-Za-z0-9][A-Za-z0-9._-]*`` (at most 64 characters, no ``.toml``): a
  path (``../x``, ``a/b``) is refused (:class:`BadName`, HTTP 400), so nothing is read or
  written outside the folder.
* **Built-ins are read-only**: a write or delete of a built-in name is refused
  (:class:`ReadOnly`, HTTP 403).  Save a copy under another name (it may ``extends`` the
  built-in).
* **A write is validated first**, under its final name in a scratch copy of the folder (so
  ``extends`` chains, relative references and reference cycles are seen as they will be):
  every problem, file and ``table.key`` and rule, and nothing is written
  (:class:`Invalid`, HTTP 422).
* **Writes are atomic**: a temporary file in the same folder, flushed, then renamed over the
  old one (``os.replace``).  A reader sees the old file or the new one, never half of one.
* **No edit is lost**: every answer carries the file's ETag (a hash of its bytes).
  Replacing or deleting an existing profile needs ``If-Match: ETAG``; a stale or missing one
  is refused (:class:`Conflict`, HTTP 409) with the present ETag.  Creating one that exists
  already is a conflict too.
* A profile that another local profile references (``extends``, ``gear = ...``) is not
  deleted (409, naming them).
* A folder that cannot be written (permissions, a full disk, a file in its place) is said
  (:class:`Unwritable`, HTTP 507, the path and the reason); nothing is left half-written.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any

from hobsync.controller.config.collector import read_toml
from hobsync.controller.config.loader import Loader, builtin_dir
from hobsync.controller.config.profiles import load_gear, load_hob, load_job, load_machine
from hobsync.controller.errors import HobsyncError, Problem, ProfileError

KINDS = {"gear": "gears", "hob": "hobs", "machine": "machines", "job": "jobs"}
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
LOADERS = {"gear": load_gear, "hob": load_hob, "machine": load_machine, "job": load_job}


class StoreError(HobsyncError):
    status = 400


class BadName(StoreError):
    status = 400


class NotFound(StoreError):
    status = 404


class ReadOnly(StoreError):
    status = 403


class Conflict(StoreError):
    status = 409

    def __init__(self, message: str, etag: str | None):
        super().__init__(message)
        self.etag = etag


class Unwritable(StoreError):
    """The folder cannot be written (permissions, a full disk): said, nothing half-written."""

    status = 507


class Invalid(StoreError):
    status = 422

    def __init__(self, problems: list[Problem]):
        super().__init__(f"{len(problems)} problems")
        self.problems = problems


def etag_of(data: bytes) -> str:
    return '"' + hashlib.sha256(data).hexdigest()[:32] + '"'


class ProfileStore:
    """The local profile folder (see the module docstring)."""

    def __init__(self, root: Path):
        self.root = Path(root).resolve()
        self._lock = threading.Lock()  #: check, validate and rename as one step

    # -- names -------------------------------------------------------------------------
    def _folder(self, kind: str) -> str:
        if kind not in KINDS:
            raise NotFound(f"no profile kind {kind!r} (kinds: {', '.join(KINDS)})")
        return KINDS[kind]

    def path(self, kind: str, name: str) -> Path:
        folder = self._folder(kind)
        if not NAME.fullmatch(name) or name.endswith(".toml") or ".." in name:
            raise BadName(
                f"profile name {name!r}: letters, digits, '.', '_', '-' only (no path, no .toml), "
                "at most 64 characters"
            )
        return self.root / folder / f"{name}.toml"

    def _builtin(self, kind: str, name: str) -> Path | None:
        p = builtin_dir(self._folder(kind)) / f"{name}.toml"
        return p if p.is_file() else None

    # -- reading -----------------------------------------------------------------------
    def get(self, kind: str, name: str) -> dict[str, Any]:
        local = self.path(kind, name)
        path, source = (local, "local") if local.is_file() else (self._builtin(kind, name), "built-in")
        if path is None:
            raise NotFound(f"no {kind} profile {name!r}")
        data = path.read_bytes()
        text = data.decode("utf-8", errors="replace")
        try:
            doc: Any = read_toml(path)
        except ProfileError:
            doc = None
        inherited = None
        if isinstance(doc, dict) and isinstance(doc.get(kind), dict) and "extends" in doc[kind]:
            # the values the profile takes from its extends chain (an HMI shows them as
            # defaults); None when the chain does not resolve (a save says why)
            inherited = Loader().read(path, self._folder(kind), kind)
        return {
            "kind": kind,
            "name": name,
            "source": source,
            "text": text,
            "data": doc,
            "inherited": inherited,
            "etag": etag_of(data),
        }

    def names(self, kind: str) -> list[dict[str, str]]:
        folder = self._folder(kind)
        out = [{"name": p.stem, "source": "built-in"} for p in sorted(builtin_dir(folder).glob("*.toml"))]
        local = self.root / folder
        if local.is_dir():
            out += [{"name": p.stem, "source": "local"} for p in sorted(local.glob("*.toml"))]
        return out

    # -- writing -----------------------------------------------------------------------
    def put(self, kind: str, name: str, text: str, if_match: str | None) -> dict[str, Any]:
        """Validate ``text`` as the ``kind`` profile ``name`` and write it atomically."""
        target = self.path(kind, name)
        if self._builtin(kind, name) is not None:
            raise ReadOnly(f"{kind} {name!r} is built-in and read-only: save it under another name")
        data = text.encode("utf-8")
        try:
            with self._lock:
                return self._write(kind, name, target, data, if_match)
        except OSError as exc:
            raise Unwritable(f"cannot write {target}: {exc.strerror or exc}") from exc

    def _write(self, kind: str, name: str, target: Path, data: bytes, if_match: str | None) -> dict[str, Any]:
        """(lock held) The version check, the validation, the atomic write."""
        self._check_version(target, if_match, creating_ok=True)
        self._validate(kind, target, data)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        return {"kind": kind, "name": name, "source": "local", "etag": etag_of(data)}

    def delete(self, kind: str, name: str, if_match: str | None) -> None:
        target = self.path(kind, name)
        if self._builtin(kind, name) is not None and not target.is_file():
            raise ReadOnly(f"{kind} {name!r} is built-in and read-only")
        with self._lock:
            if not target.is_file():
                raise NotFound(f"no local {kind} profile {name!r}")
            self._check_version(target, if_match, creating_ok=False)
            users = self._referenced_by(target)
            if users:
                raise Conflict(f"{kind} {name!r} is used by {', '.join(users)}", etag_of(target.read_bytes()))
            try:
                target.unlink()
            except OSError as exc:
                raise Unwritable(f"cannot delete {target}: {exc.strerror or exc}") from exc

    def _check_version(self, target: Path, if_match: str | None, *, creating_ok: bool) -> None:
        if not target.is_file():
            if if_match not in (None, "*") or not creating_ok:
                raise Conflict(f"{target.stem!r} does not exist (any more)", None)
            return
        now = etag_of(target.read_bytes())
        if if_match is None:
            raise Conflict(f"{target.stem!r} exists: give If-Match with the ETag you read", now)
        if if_match != now:
            raise Conflict(f"{target.stem!r} changed since it was read (ETag {now})", now)

    def _validate(self, kind: str, target: Path, data: bytes) -> None:
        """Load the new text under its final name in a scratch copy of the folder."""
        with tempfile.TemporaryDirectory(prefix="hobsync-profile-check-") as scratch:
            copy = Path(scratch) / "p"
            if self.root.is_dir():
                shutil.copytree(self.root, copy, ignore=shutil.ignore_patterns(".*"))
            trial = copy / target.relative_to(self.root)
            trial.parent.mkdir(parents=True, exist_ok=True)
            trial.write_bytes(data)
            try:
                LOADERS[kind](trial)
            except ProfileError as exc:
                raise Invalid([_mapped(p, str(copy), str(self.root)) for p in exc.problems]) from exc

    def _referenced_by(self, target: Path) -> list[str]:
        """Local profiles whose text names ``target`` (its file name or its bare name)."""
        name = target.stem
        pattern = re.compile(rf'["\'](?:[^"\']*/)?{re.escape(name)}(?:\.toml)?["\']')
        users = []
        for folder in KINDS.values():
            for p in sorted((self.root / folder).glob("*.toml")):
                if p != target and pattern.search(p.read_text(encoding="utf-8", errors="replace")):
                    users.append(f"{p.parent.name}/{p.stem}")
        return users


def _mapped(p: Problem, scratch: str, root: str) -> Problem:
    """A problem found in the scratch copy, naming the real file."""
    return Problem(p.file.replace(scratch, root), p.key, p.rule)
