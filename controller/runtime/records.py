"""The records of a job: one per part.

A job of one part writes the record ``NAME``; a job of N parts writes ``NAME-part1`` ..
``NAME-partN``, one blank each, so that every record is one gear for ``hobsync inspect``.
A part's record begins when the part does (the first one with the cycle start, so it holds
the homing too) and ends with the part: its ``result`` says whether it completed, why it
stopped, the part number and its cycle time.  Between parts (the load prompt) nothing is
recorded; the events still reach the run's event log.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.config.plan import JobPlan
from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.record.recorder import Recorder

from .context import RunContext

FLUSH_EVERY_S = 0.1  #: a record's rows reach the disk at least this often (machine time)


class PartRecords:
    """Opens and closes the records of a job's parts (see the module docstring)."""

    def __init__(self, base: Path, parts: int, meta: Callable[[], dict[str, Any]], cycle_s: float):
        self.base = base
        self.parts = parts
        self.meta = meta
        self.flush_rows = max(1, round(FLUSH_EVERY_S / cycle_s))  # a killed run loses at most 0.1 s
        self.current: Recorder | None = None
        self.part = 0  #: 0-based part of the open record
        self.paths: list[Path] = []  #: every record written (or being written)

    def path(self, part: int) -> Path:
        return self.base if self.parts == 1 else self.base.with_name(f"{self.base.name}-part{part + 1}")

    def open(self, part: int) -> Recorder:
        """Open the record of ``part`` (closing nothing: the previous one must be closed)."""
        meta = dict(self.meta())
        meta["part"] = {"part": part + 1, "parts": self.parts}
        self.current = Recorder(self.path(part), meta, flush_rows=self.flush_rows)
        self.part = part
        self.paths.append(self.current.npz_path)
        return self.current

    def close(
        self, t_s: float, cycle: int, result: dict[str, Any], *, error: BaseException | None = None
    ) -> None:
        """Close the open record with ``result`` (its last event is ``end``)."""
        rec = self.current
        if rec is None or rec.closed:
            return
        if error is not None:
            rec.event(t_s, cycle, "error", f"run ended by {error!r}")
        end = "completed" if result.get("completed") else f"stopped: {result.get('stop_reason')}"
        rec.event(t_s, cycle, "end", end)
        rec.close({"result": {**result, "part": self.part + 1, "parts": self.parts, "cycles": rec.rows}})
        self.current = None


def start_events(rec: Recorder, job: Job, plan: JobPlan, opt: Any, infeed_correction_mm: float) -> None:
    """The first events of a job's record: the start, a dry run, a measure-and-correct."""
    rec.event(0.0, 0, "start", f"job {job.name or job.file}", dry_run=opt.dry_run)
    if opt.dry_run:
        rec.event(0.0, 0, "dry_run", f"dry run: X stays {plan.dry_offset:.3f} mm further out, nothing is cut")
    if infeed_correction_mm:
        span = opt.measured_span_mm
        rec.event(
            0.0,
            0,
            "infeed_correction",
            f"measure-and-correct: the last cut's X moves {infeed_correction_mm:+.4f} mm"
            + (f" (measured span {span:g} mm)" if span is not None else ""),
            dx_mm=infeed_correction_mm,
            measured_span_mm=span,
        )


def record_row(ctx: RunContext, t_s: float, sync_error_um: float) -> list[float]:
    """One cycle's row, in the order of :data:`hobsync.controller.record.format.COLUMNS`."""
    ax = ctx.axes
    row = [t_s]
    for letter in ("B", "C", "X", "Y", "Z"):
        a = ax.get(letter)
        if a is None:
            row += [0.0, 0.0]
        elif letter not in ctx.referenced:
            row += [math.nan, math.nan]  # not referenced yet: no machine position
        else:
            row += [a.to_units(a.cmd_counts), a.act]
    row += [sync_error_um, sync_error_um / ctx.monitors.um_per_table_deg() * 3600.0]
    for letter in ("B", "C", "X", "Y", "Z"):
        a = ax.get(letter)
        row.append(a.act_vel if a is not None else 0.0)
    row += [
        PHASE_CODES[ctx.phase],
        ctx.coupling.state.value,
        1.0 if ctx.stopping else 0.0,
        float(ctx.cut_index),
        ctx.face_fraction,
        ctx.feed_scale,
        ctx.hob_override,
        float(ctx.part + 1),
    ]
    return row
