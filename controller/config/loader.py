"""Finding profiles: built-in names, paths relative to the referring file, ``extends``
chains with cycle detection.  Every problem goes to one shared list."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from hobsync.controller.errors import Problem, ProfileError

from .collector import Collector, read_toml

KINDS = ("gears", "hobs", "machines", "jobs", "drives")


def builtin_dir(kind: str) -> Path:
    """The folder of the built-in profiles of ``kind`` (inside the installed package)."""
    return Path(str(resources.files("hobsync.profiles"))) / kind


def builtin_profiles() -> dict[str, list[str]]:
    """Built-in profile names by kind."""
    out: dict[str, list[str]] = {}
    for kind in KINDS:
        d = builtin_dir(kind)
        out[kind] = sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []
    return out


def display(path: Path) -> str:
    """A path as the user sees it: relative to the working folder when below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _merge(base: dict[str, Any], child: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in child.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _anchor(doc: Any, folder: Path) -> Any:
    """A document read through ``extends`` with its relative profile paths (strings ending
    in ``.toml``) made relative to its own folder: a path in a profile is relative to the
    file that writes it, also when another file extends it."""
    if isinstance(doc, dict):
        return {k: _anchor(v, folder) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_anchor(v, folder) for v in doc]
    if isinstance(doc, str) and doc.endswith(".toml") and not Path(doc).is_absolute():
        try:
            if (folder / doc).is_file():
                return str(folder / doc)
        except (OSError, ValueError):
            pass
    return doc


class Loader:
    """Resolves references, ``extends`` chains and cycles; collects every problem."""

    def __init__(self) -> None:
        self.problems: list[Problem] = []
        self._stack: list[Path] = []
        self.checked_drives: dict[Path, Any] = {}  #: drive profile -> validated profile (or None)

    def collector(self, file: str) -> Collector:
        """A :class:`Collector` for ``file`` that adds to this loader's problems."""
        return Collector(file, self.problems)

    def resolve(self, ref: str, kind: str, referrer: Path | None, where: tuple[str, str]) -> Path | None:
        """A built-in name or a path relative to ``referrer``'s folder."""
        looks_like_path = ref.endswith(".toml") or "/" in ref or "\\" in ref
        candidates: list[Path] = []
        if looks_like_path:
            base = referrer.parent if referrer is not None else Path.cwd()
            candidates.append(base / ref)
        else:
            candidates.append(builtin_dir(kind) / f"{ref}.toml")
            if referrer is not None:
                candidates.append(referrer.parent / f"{ref}.toml")
        for c in candidates:
            try:
                if c.is_file():
                    return c
            except (OSError, ValueError):  # a name the file system cannot hold: no such file
                continue
        known = ", ".join(builtin_profiles().get(kind, [])) or "none"
        self.problems.append(
            Problem(
                where[0], where[1], f"undefined reference {ref!r}: no such {kind[:-1]} (built-in: {known})"
            )
        )
        return None

    def read(self, path: Path, kind: str, table: str) -> dict[str, Any] | None:
        """Read a profile with its ``extends`` chain merged.  Returns the raw document."""
        disp = display(path)
        key = path.resolve()
        if key in self._stack:
            chain = " -> ".join(display(p) for p in [*self._stack[self._stack.index(key) :], key])
            self.problems.append(Problem(disp, f"{table}.extends", f"reference cycle: {chain}"))
            return None
        try:
            doc = read_toml(path, disp)
        except ProfileError as exc:
            self.problems.extend(exc.problems)
            return None
        main = doc.get(table)
        if isinstance(main, dict) and isinstance(main.get("extends"), str):
            self._stack.append(key)
            try:
                base_path = self.resolve(main["extends"], kind, path, (disp, f"{table}.extends"))
                base = self.read(base_path, kind, table) if base_path is not None else None
            finally:
                self._stack.pop()
            if base is None:
                return None
            doc = _merge(_anchor(base, base_path.parent), doc)
            doc[table].pop("extends", None)
        return doc
