"""The run recorder: every cycle's commands and actuals, the sync error, states and events.

A record ``NAME`` is two files (the format of :mod:`hobsync.controller.record.format`)::

    NAME.npz            one entry per executed cycle of every column of
                        :data:`~hobsync.controller.record.format.COLUMNS`, and the meta
    NAME.events.jsonl   one JSON object per event: t_s, cycle, kind, axis, message, code

Nothing is lost when a run ends in a fault or a Ctrl-C:

* cycle rows are buffered in memory and appended as raw float64 to ``NAME.npz.part``;
  the buffer is written out on **every event** and at least every ``flush_rows`` rows
  (the runtime passes ``max(1, round(0.1 / cycle_s))``: at least every 0.1 s of machine
  time), with one unbuffered ``write`` and no fsync, so a killed process loses at most
  ``flush_rows`` rows;
* every event line is written and flushed at once;
* :meth:`Recorder.close` turns the ``.part`` file into ``NAME.npz`` through a temporary
  file and an atomic ``os.replace``, then removes the ``.part``; a ``.part`` left by a
  killed process is turned into a record by :func:`recover` (``hobsync replay`` and
  ``hobsync inspect`` call it themselves when ``NAME.npz`` is missing): the whole rows
  are kept, a partial last row is dropped and counted in ``meta.recovered_dropped_bytes``.

A run that ends before its first cycle (a drive that never booted, a bus that does not
open) still leaves a valid record: 0 cycles, the events saying why, and
``meta.result.aborted_before_start = true``.  :func:`load` (``hobsync replay``) reads it;
readers that need motion (``hobsync inspect``) refuse it with a clear message.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.errors import Problem, ProfileError

from .format import COLUMNS, json_safe, read_events, read_record, record_files, write_record
from .reading import MAX_META_BYTES, MAX_RECORD_BYTES, parse_json, read_text

CHUNK_ROWS = 4096  #: rows buffered in memory (the largest flush_rows)
ROW_BYTES = 8  #: one float64 value of a row in the .part file


class Recorder:
    """Writes one record; see the module docstring.  Use :meth:`row` every cycle,
    :meth:`event` for every event and :meth:`close` once at the end (also on errors)."""

    def __init__(
        self,
        path: str | Path,
        meta: dict[str, Any],
        columns: Sequence[str] = COLUMNS,
        *,
        flush_rows: int = CHUNK_ROWS,
    ):
        """``flush_rows``: the buffered rows are appended to the ``.part`` at least this
        often (an int >= 1; above :data:`CHUNK_ROWS` it is :data:`CHUNK_ROWS`)."""
        if not isinstance(flush_rows, int) or isinstance(flush_rows, bool) or flush_rows < 1:
            raise ValueError(f"flush_rows must be an int >= 1, got {flush_rows!r}")
        self.npz_path, self.events_path = record_files(path)
        self.part_path = self.npz_path.with_name(self.npz_path.name + ".part")
        self.npz_path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self.meta: dict[str, Any] = dict(meta)
        self.meta["columns"] = list(self.columns)
        self._ncol = len(self.columns)
        self.flush_rows = min(flush_rows, CHUNK_ROWS)
        self._buf = np.zeros((CHUNK_ROWS, self._ncol))
        self._n_buf = 0
        self.rows = 0  #: rows recorded so far
        self.events = 0  #: events recorded so far
        # unbuffered: each flush is one write() straight to the OS, which a killed process keeps
        self._part = open(self.part_path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._events = open(self.events_path, "w", encoding="utf-8")  # noqa: SIM115
        self._write_meta_sidecar()
        self.closed = False

    # -- per cycle -------------------------------------------------------------------
    def row(self, values: Sequence[float]) -> None:
        """Append one cycle's values, in the order of :attr:`columns`."""
        self._buf[self._n_buf] = values
        self._n_buf += 1
        self.rows += 1
        if self._n_buf >= self.flush_rows:
            self._flush_rows()

    def event(
        self,
        t_s: float,
        cycle: int,
        kind: str,
        message: str,
        *,
        axis: str | None = None,
        code: int | None = None,
        **fields: Any,
    ) -> None:
        """Record an event; the cycle rows so far and the event line are flushed at once."""
        entry: dict[str, Any] = {"t_s": round(t_s, 9), "cycle": cycle, "kind": kind, "message": message}
        if axis is not None:
            entry["axis"] = axis
        if code is not None:
            entry["code"] = code
        for k, v in fields.items():
            entry[k] = json_safe(v)
        self._flush_rows()
        # json_safe: a NaN time or a numpy number still makes a line the readers accept
        self._events.write(json.dumps(json_safe(entry), sort_keys=False, allow_nan=False) + "\n")
        self._events.flush()
        self.events += 1

    # -- end -------------------------------------------------------------------------
    def close(self, meta_update: dict[str, Any] | None = None) -> Path:
        """Write ``NAME.npz`` atomically and remove the ``.part`` file.  Idempotent."""
        if self.closed:
            return self.npz_path
        if meta_update:
            self.meta.update(meta_update)
        self._flush_rows()
        self._part.close()
        self._events.flush()
        os.fsync(self._events.fileno())
        self._events.close()
        self._write_meta_sidecar()
        _part_to_npz(self.part_path, self.npz_path, self.meta)
        self.closed = True
        return self.npz_path

    # -- helpers ---------------------------------------------------------------------
    def _flush_rows(self) -> None:
        """The buffered rows to the OS: one write (a raw file may take less at a time)."""
        if self._n_buf:
            data = memoryview(self._buf[: self._n_buf]).cast("B")
            while data:
                data = data[self._part.write(data) :]
            self._n_buf = 0

    def _write_meta_sidecar(self) -> None:
        """The meta data next to the ``.part`` file, so that :func:`recover` can use it."""
        tmp = self.part_path.with_name(self.part_path.name + ".meta.json")
        tmp.write_text(json.dumps(json_safe(self.meta)), encoding="utf-8")


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_part` made of a killed run's ``.part``."""

    npz: Path
    part: Path
    cycles: int  #: whole rows kept
    dropped_bytes: int  #: the bytes of a partial last row, dropped

    def message(self) -> str:
        """The line ``hobsync replay`` and ``hobsync inspect`` print."""
        dropped = f", {self.dropped_bytes} bytes of a partial row dropped" if self.dropped_bytes else ""
        return f"recovered {self.npz} from {self.part} ({self.cycles} cycles{dropped})"


def _part_to_npz(part: Path, npz: Path, meta: dict[str, Any]) -> int:
    """The whole rows of ``part`` as ``npz`` (a partial last row is left out); the number
    of rows.  Removes the ``.part`` and its sidecar once the ``.npz`` is written."""
    columns = list(meta["columns"])
    n = part.stat().st_size // (ROW_BYTES * len(columns))
    raw = np.fromfile(part, dtype=np.float64, count=n * len(columns))
    table = raw.reshape(n, len(columns))
    arrays = {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(columns)}
    write_record(npz, arrays, json_safe(meta))
    part.unlink(missing_ok=True)
    part.with_name(part.name + ".meta.json").unlink(missing_ok=True)
    return n


def pending_part(path: str | Path) -> Path | None:
    """The ``NAME.npz.part`` a killed run left, when there is no ``NAME.npz``."""
    npz, _ = record_files(path)
    part = npz.with_name(npz.name + ".part")
    return part if part.is_file() and not npz.exists() else None


def _sidecar_meta(sidecar: Path) -> dict[str, Any]:
    """The meta a :class:`Recorder` left next to its ``.part``, checked as far as
    :func:`recover_part` needs it (the record it makes is checked by :func:`read_record`)."""
    disp = str(sidecar)
    if not sidecar.is_file():
        rule = "missing: the meta of the killed run's .part is needed to recover it"
        raise ProfileError([Problem(disp, "(file)", rule)])
    try:
        meta = parse_json(read_text(sidecar, MAX_META_BYTES))
    except ValueError as exc:
        raise ProfileError([Problem(disp, "(file)", str(exc))]) from exc
    if not isinstance(meta, dict):
        raise ProfileError([Problem(disp, "(file)", "must hold a JSON object")])
    cols = meta.get("columns")
    if not (
        isinstance(cols, list)
        and cols
        and all(isinstance(c, str) and c and c != "meta_json" for c in cols)
        and len(set(cols)) == len(cols)
    ):
        rule = "must be a non-empty list of distinct column names (the layout of the .part rows)"
        raise ProfileError([Problem(disp, "meta.columns", rule)])
    return meta


def recover_part(path: str | Path) -> Recovery:
    """Turn the ``NAME.npz.part`` a killed run left into ``NAME.npz``: its whole rows, the
    meta of its sidecar with ``recovered = true`` and ``recovered_dropped_bytes`` (a
    partial last row) and no ``result`` (the run's outcome is unknown)."""
    npz, _ = record_files(path)
    part = npz.with_name(npz.name + ".part")
    if not part.is_file():
        raise ProfileError([Problem(str(part), "(file)", "no such file: nothing to recover")])
    meta = _sidecar_meta(part.with_name(part.name + ".meta.json"))
    size = part.stat().st_size
    if size > MAX_RECORD_BYTES:
        rule = f"{size} bytes: more than a record allows ({MAX_RECORD_BYTES})"
        raise ProfileError([Problem(str(part), "(file)", rule)])
    meta.pop("result", None)
    meta["recovered"] = True
    meta["recovered_dropped_bytes"] = dropped = size % (ROW_BYTES * len(meta["columns"]))
    return Recovery(npz, part, _part_to_npz(part, npz, meta), dropped)


def recover(path: str | Path) -> Path:
    """Turn a ``NAME.npz.part`` left by a killed run into ``NAME.npz``
    (:func:`recover_part`); returns the ``.npz``."""
    return recover_part(path).npz


def load(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any], list[dict[str, Any]]]:
    """Read and validate a record (:func:`~hobsync.controller.record.format.read_record`):
    (arrays, meta, events).  A record of fewer than 2 cycles (a run aborted before or in
    its first cycle, ``meta.result.aborted_before_start``) is valid here: its events tell
    what happened."""
    arrays, meta = read_record(path, allow_short=True)
    return arrays, meta, read_events(path)
