"""The run recorder: every cycle's commands and actuals, the sync error, states and events.

A record ``NAME`` is two files (the format of :mod:`hobsync.controller.record.format`)::

    NAME.npz            one entry per executed cycle of every column of
                        :data:`~hobsync.controller.record.format.COLUMNS`, and the meta
    NAME.events.jsonl   one JSON object per event: t_s, cycle, kind, axis, message, code

Nothing is lost when a run ends in a fault or a Ctrl-C:

* cycle rows are buffered in memory and appended as raw float64 to ``NAME.npz.part``;
  the buffer is written out on **every event** and every :data:`CHUNK_ROWS` rows;
* every event line is written and flushed at once;
* :meth:`Recorder.close` turns the ``.part`` file into ``NAME.npz`` through a temporary
  file and an atomic ``os.replace``, then removes the ``.part``; a ``.part`` left by a
  killed process is turned into a record by :func:`recover`.

A run that ends before its first cycle (a drive that never booted, a bus that does not
open) still leaves a valid record: 0 cycles, the events saying why, and
``meta.result.aborted_before_start = true``.  :func:`load` (``hobsync replay``) reads it;
readers that need motion (``hobsync inspect``) refuse it with a clear message.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .format import COLUMNS, json_safe, read_events, read_record, record_files, write_record

CHUNK_ROWS = 4096  #: rows buffered in memory before they are appended to the .part file


class Recorder:
    """Writes one record; see the module docstring.  Use :meth:`row` every cycle,
    :meth:`event` for every event and :meth:`close` once at the end (also on errors)."""

    def __init__(self, path: str | Path, meta: dict[str, Any], columns: Sequence[str] = COLUMNS):
        self.npz_path, self.events_path = record_files(path)
        self.part_path = self.npz_path.with_name(self.npz_path.name + ".part")
        self.npz_path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self.meta: dict[str, Any] = dict(meta)
        self.meta["columns"] = list(self.columns)
        self._ncol = len(self.columns)
        self._buf = np.zeros((CHUNK_ROWS, self._ncol))
        self._n_buf = 0
        self.rows = 0  #: rows recorded so far
        self.events = 0  #: events recorded so far
        self._part = open(self.part_path, "wb")  # noqa: SIM115 - closed in close()
        self._events = open(self.events_path, "w", encoding="utf-8")  # noqa: SIM115
        self._write_meta_sidecar()
        self.closed = False

    # -- per cycle -------------------------------------------------------------------
    def row(self, values: Sequence[float]) -> None:
        """Append one cycle's values, in the order of :attr:`columns`."""
        self._buf[self._n_buf] = values
        self._n_buf += 1
        self.rows += 1
        if self._n_buf == CHUNK_ROWS:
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
        self._events.write(json.dumps(entry, sort_keys=False) + "\n")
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
        if self._n_buf:
            self._part.write(self._buf[: self._n_buf].tobytes())
            self._n_buf = 0
        self._part.flush()

    def _write_meta_sidecar(self) -> None:
        """The meta data next to the ``.part`` file, so that :func:`recover` can use it."""
        tmp = self.part_path.with_name(self.part_path.name + ".meta.json")
        tmp.write_text(json.dumps(json_safe(self.meta)), encoding="utf-8")


def _part_to_npz(part: Path, npz: Path, meta: dict[str, Any]) -> None:
    columns = list(meta["columns"])
    raw = np.fromfile(part, dtype=np.float64)
    n = raw.size // len(columns)
    table = raw[: n * len(columns)].reshape(n, len(columns))
    arrays = {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(columns)}
    _write_npz(npz, arrays, meta)
    part.unlink(missing_ok=True)
    part.with_name(part.name + ".meta.json").unlink(missing_ok=True)


def _write_npz(npz: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Through :func:`~hobsync.controller.record.format.write_record` (temporary file and
    atomic rename)."""
    write_record(npz, arrays, json_safe(meta))


def recover(path: str | Path) -> Path:
    """Turn a ``NAME.npz.part`` left by a killed run into ``NAME.npz``."""
    npz, _ = record_files(path)
    part = npz.with_name(npz.name + ".part")
    meta_file = part.with_name(part.name + ".meta.json")
    meta = json.loads(meta_file.read_text(encoding="utf-8"))
    meta["recovered"] = True
    _part_to_npz(part, npz, meta)
    return npz


def load(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any], list[dict[str, Any]]]:
    """Read and validate a record (:func:`~hobsync.controller.record.format.read_record`):
    (arrays, meta, events).  A record of fewer than 2 cycles (a run aborted before or in
    its first cycle, ``meta.result.aborted_before_start``) is valid here: its events tell
    what happened."""
    arrays, meta = read_record(path, allow_short=True)
    return arrays, meta, read_events(path)
