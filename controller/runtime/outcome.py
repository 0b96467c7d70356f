"""What a run leaves for its record: the meta data (profiles as plain values, the run
options, the plan's positions that the stop invariants are read against)."""

from __future__ import annotations

import dataclasses
import enum
from fractions import Fraction
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.config.plan import JobPlan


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
