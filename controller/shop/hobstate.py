"""The hob state kept between runs: one JSON file per hob in a state folder.

Folder: ``--state-dir DIR``, else ``$HOBSYNC_STATE_DIR``, else ``$XDG_STATE_HOME/hobsync``,
else ``~/.local/state/hobsync``.  File: ``<hob profile's file name without .toml>.json``.

The state: the shift position Y at the end of the last part (mm, None before the first),
the parts cut at that Y position (for ``every_n_parts``), the parts and the cutting path
(m) since the last sharpening, the resharpened outside diameter and the sharpening
history.  The cutting path of one pass is the path of the hob's outside circle in the
pass, ``pi d_a0 N_hob / 1000`` m with ``N_hob = (pass length / feed per table rev) x
teeth / starts`` hob revolutions: ``v_c t_cut`` at 100 % overrides, and independent of the
overrides (d_a0 is the hob profile's, as in the job's plan).

Writes are atomic: a temporary file in the same folder, flushed and fsynced, then
``os.replace``; a crash mid-write leaves the old state.  A file that does not read back as a
valid state is refused (ProfileError naming the file and the key, exit 2), never reset.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hobsync.controller.errors import Problem, ProfileError

ENV_STATE_DIR = "HOBSYNC_STATE_DIR"
FORMAT = 1  #: the state file's format version


def state_dir(explicit: str | Path | None = None) -> Path:
    """The state folder (module docstring)."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get(ENV_STATE_DIR)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_STATE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".local" / "state") / "hobsync"


def hob_name(hob_file: str | Path) -> str:
    """The state's name of a hob: its profile's file name without ``.toml``."""
    return Path(hob_file).stem


@dataclass
class HobState:
    """One hob's state (module docstring)."""

    hob: str
    shift_mm: float | None = None  #: Y at the end of the last part, mm
    parts_on_position: int = 0  #: parts cut at the last start Y (every_n_parts)
    parts_since_sharpening: int = 0
    cut_path_m: float = 0.0  #: cutting path since the last sharpening, m
    outside_diameter_mm: float | None = None  #: after the last sharpening (None: as the profile)
    sharpenings: list[dict[str, Any]] = field(default_factory=list)  #: {"date", "outside_diameter_mm"}

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "hob": self.hob,
            "shift_mm": self.shift_mm,
            "parts_on_position": self.parts_on_position,
            "parts_since_sharpening": self.parts_since_sharpening,
            "cut_path_m": self.cut_path_m,
            "outside_diameter_mm": self.outside_diameter_mm,
            "sharpenings": [dict(s) for s in self.sharpenings],
        }

    def sharpened(self, od_mm: float, date: str | None = None) -> None:
        """A sharpening: recorded, the parts and the path reset, the new diameter kept."""
        when = date or _dt.date.today().isoformat()
        self.sharpenings.append({"date": when, "outside_diameter_mm": od_mm})
        self.outside_diameter_mm = od_mm
        self.parts_since_sharpening = 0
        self.cut_path_m = 0.0


def state_file(folder: Path, hob: str) -> Path:
    return folder / f"{hob}.json"


def _bad(path: Path, key: str, rule: str) -> ProfileError:
    return ProfileError([Problem(str(path), key, rule)])


def _number(path: Path, data: dict[str, Any], key: str, *, none_ok: bool, positive: bool = False) -> Any:
    v = data.get(key)
    if v is None and none_ok:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _bad(path, key, f"must be a finite number{' or null' if none_ok else ''}, got {v!r}")
    if (positive and v <= 0) or (v < 0 and key != "shift_mm"):
        raise _bad(path, key, f"must be {'> 0' if positive else '>= 0'}, got {v!r}")
    return float(v)


def _count(path: Path, data: dict[str, Any], key: str) -> int:
    v = data.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise _bad(path, key, f"must be a whole number >= 0, got {v!r}")
    return v


def parse_state(path: Path, text: str, hob: str) -> HobState:
    """A state file's text as a :class:`HobState`; ProfileError naming the file and key."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _bad(path, "(file)", f"not valid JSON: {exc.msg} at line {exc.lineno}") from None
    if not isinstance(data, dict):
        raise _bad(path, "(file)", "must be a JSON object")
    known = set(HobState(hob).to_json())
    unknown = sorted(set(data) - known)
    if unknown:
        raise _bad(path, unknown[0], f"unknown key (known: {', '.join(sorted(known))})")
    missing = sorted(known - set(data))
    if missing:
        raise _bad(path, missing[0], "missing key")
    if data["format"] != FORMAT:
        raise _bad(path, "format", f"must be {FORMAT}, got {data['format']!r}")
    if data["hob"] != hob:
        raise _bad(path, "hob", f"must be {hob!r} (the file's name), got {data['hob']!r}")
    history = data["sharpenings"]
    if not isinstance(history, list):
        raise _bad(path, "sharpenings", "must be a list")
    for i, s in enumerate(history):
        keys_ok = isinstance(s, dict) and set(s) == {"date", "outside_diameter_mm"}
        if not keys_ok or not isinstance(s["date"], str):
            raise _bad(path, f"sharpenings[{i}]", 'must be {"date": "YYYY-MM-DD", "outside_diameter_mm": MM}')
        _number(path, s, "outside_diameter_mm", none_ok=False, positive=True)
    return HobState(
        hob,
        _number(path, data, "shift_mm", none_ok=True),
        _count(path, data, "parts_on_position"),
        _count(path, data, "parts_since_sharpening"),
        _number(path, data, "cut_path_m", none_ok=False),
        _number(path, data, "outside_diameter_mm", none_ok=True, positive=True),
        [dict(s) for s in history],
    )


def load_state(folder: Path, hob: str) -> HobState:
    """The hob's state (a fresh one when it has no file yet)."""
    path = state_file(folder, hob)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return HobState(hob)
    except OSError as exc:
        raise _bad(path, "(file)", f"cannot be read: {exc.strerror}") from None
    return parse_state(path, text, hob)


def save_state(folder: Path, state: HobState) -> Path:
    """Write the state atomically (module docstring); returns the file."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _bad(folder, "(folder)", f"cannot be created: {exc.strerror}") from None
    path = state_file(folder, state.hob)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{state.hob}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(state.to_json(), f, indent=2)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def pass_path_m(
    outside_diameter_mm: float, pass_length_mm: float, feed_mm_per_rev: float, ratio: float
) -> float:
    """The cutting path of one axial pass, m (module docstring); ``ratio`` = teeth / starts."""
    return math.pi * outside_diameter_mm * (pass_length_mm / feed_mm_per_rev) * ratio / 1000.0
