"""What a run leaves: the meta data of its records (profiles as plain values, the run
options, the plan's positions that the stop invariants are read against) and its
:class:`RunResult`."""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.config.plan import JobPlan
from hobsync.controller.record.summary import summarize

from .engine import EngineStats
from .monitors import Alarm


@dataclass
class RunResult:
    """What a run ended with."""

    record: Path | None
    time_s: float
    cycles: int
    sync: dict[str, float]  #: in steady cutting: rms/p99/max in µm and arcsec
    sync_all: dict[str, float]  #: every coupled cycle
    alarms: list[Alarm]
    stop_reason: str | None
    completed: bool  #: the job ran to its end without a stop
    engine: EngineStats
    max_stop_error_um: float
    x_retracted: bool
    phase_deg: float | None  #: the tooth-gap phase obtained (store it for a re-cut)
    events: int
    phase_measured_deg: float | None = None  #: the phase the tooth-gap sensor measured
    infeed_correction_mm: float = 0.0  #: dX applied to the last cut (+ = out)
    homed: tuple[str, ...] = ()  #: axes referenced by their drive's homing mode
    records: tuple[Path, ...] = ()  #: every part's record
    part_times_s: tuple[float, ...] = ()  #: cycle time of every finished part


def run_result(runner: Any) -> RunResult:
    """The result of ``runner`` (a :class:`~hobsync.controller.runtime.runner.JobRunner`) now."""
    ctx, sup = runner.ctx, runner._supervisor
    r_p = runner.job.gear.pitch_radius_mm
    eng = runner._engine.stats if runner._engine else EngineStats()
    paths = runner.records.paths
    return RunResult(
        paths[-1] if paths else None,
        ctx.t if ctx else 0.0,
        eng.cycles,
        summarize(sup.sync_cut_um if sup else [], r_p),
        summarize(sup.sync_all_um if sup else [], r_p),
        list(runner.alarms),
        runner.stop_reason,
        runner.completed,
        eng,
        ctx.monitors.max_stop_error_um if ctx else 0.0,
        ctx.x_retracted if ctx else True,
        ctx.phase_obtained_deg if ctx else None,
        runner.events,
        ctx.phase_measured_deg if ctx else None,
        runner.infeed_correction_mm,
        tuple(ctx.homed) if ctx else (),
        tuple(paths),
        tuple(ctx.part_times_s) if ctx else (),
    )


def run_meta(
    job: Job,
    plan: JobPlan,
    opt: Any,
    infeed_correction_mm: float,
    span_correction_mm: float | None,
    cycle_s: float,
) -> dict[str, Any]:
    """The meta data of a run's record (:mod:`hobsync.controller.record.format`): the
    profiles as plain values, the run options, and the plan's positions a reader needs to
    check the stop invariants (``x_touch_mm``, ``x_clear_mm``)."""
    gear = _plain(job.gear)
    gear["tip_diameter_mm"] = 2 * job.gear.tip_radius_mm
    gear["root_diameter_mm"] = 2 * job.gear.root_radius_mm
    plain_job = _plain(job)
    plain_job.pop("gear"), plain_job.pop("hob"), plain_job.pop("machine")
    sensor = opt.tooth_gap_sensor
    return {
        "gear": gear,
        "hob": _plain(job.hob),
        "job": plain_job,
        "machine": _plain(job.machine),
        "cycle_s": cycle_s,
        "swivel_deg": plan.swivel_deg,
        "dry_run": opt.dry_run,
        "k_b": str(plan.rel.k_b),
        "coupling": opt.coupling or job.machine.coupling,
        "infeed_correction_mm": infeed_correction_mm,
        "measured_span_mm": opt.measured_span_mm,
        "span_correction_mm": span_correction_mm,
        "tooth_gap_sensor": type(sensor).__name__ if sensor is not None else None,
        "realtime": opt.realtime,
        "x_touch_mm": plan.x_touch,
        "x_clear_mm": plan.x_clear,
        "faults": [f.spec for f in opt.faults],
    }


def _plain(obj: Any) -> Any:
    """Dataclasses, enums and fractions as plain JSON-able values (record meta)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, Fraction):
        return float(obj)
    return obj
