"""The closed quality loop: a part's measured span W_k or over-balls dimension M_dK corrects
the last cut of the next part (:meth:`MachineController.measured`, ``POST /api/measurement``).

* **When.**  While the ``load_part`` prompt waits (state ``awaiting``): part N is cut and out of
  the machine, part N + 1 not yet begun.  At any other time, or in a dry run (nothing was cut),
  the command is refused and nothing changes.
* **How much.**  dX = :func:`~hobsync.controller.config.plan.measured_correction_mm`: the
  measured value against the drawing's target (the gear's ``span_target_mm`` or
  ``over_balls_target_mm``, the middle of its tolerance), or, without one, against the
  zero-backlash nominal span over the sheet's k.  The part was cut with the present
  correction, so the new total is the present total + dX (thickness is linear in X).
* **Bounded.**  |dX| of one measurement at most :data:`~hobsync.controller.config.plan.MAX_TARGET_DX_MODULES`
  x m_n; the new total must pass the job's machine rules (X travel).  Beyond either, the
  command is refused (:class:`~.state.BadCommand`) and nothing moves or changes.
* **Logged.**  An event ``measured`` with the measured value, dX, the new total and the next
  last cut's depth; the next part's ``cut`` event shows that depth.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from hobsync.controller.config.plan import MAX_TARGET_DX_MODULES, measured_correction_mm
from hobsync.controller.config.rules import job_problems
from hobsync.controller.errors import HobsyncError
from hobsync.controller.runtime.runner import JobRunner

from .state import BadCommand, CommandRefused, State, finite_number


def correction(r: JobRunner, span_mm: float | None, over_balls_mm: float | None) -> dict[str, Any]:
    """The correction a measured part asks for, checked (BadCommand: out of bounds)."""
    given = {k: v for k, v in (("span_mm", span_mm), ("over_balls_mm", over_balls_mm)) if v is not None}
    if len(given) != 1:
        raise BadCommand("measured: give one of span_mm and over_balls_mm")
    ((key, value),) = given.items()
    if not finite_number(value) or value <= 0:
        raise BadCommand(f"measured: {key} {value!r} must be a finite number > 0 (mm)")
    job = r.job
    try:
        dx = measured_correction_mm(job, span_mm=span_mm, over_balls_mm=over_balls_mm)
    except (ValueError, HobsyncError) as exc:
        raise BadCommand(f"measured: {exc}") from None
    limit = MAX_TARGET_DX_MODULES * job.gear.normal_module_mm
    if not abs(dx) <= limit:
        raise BadCommand(
            f"measured: {key} {value:g} mm asks dX {dx:+.4f} mm of the last cut, more than the limit "
            f"{MAX_TARGET_DX_MODULES:g} m_n = {limit:.4f} mm: nothing changed (measure again)"
        )
    total = r.infeed_correction_mm + dx
    problems = job_problems(job, infeed_correction_mm=total, sensor=r.opt.tooth_gap_sensor)
    if problems:
        raise BadCommand("measured: " + "; ".join(f"{p.key}: {p.rule}" for p in problems))
    return {key: value, "dx_mm": dx, "infeed_correction_mm": total}


def check_prompt(r: JobRunner) -> None:
    """CommandRefused unless the ``load_part`` prompt waits and the run cuts."""
    p = r.ctx.prompt if r.ctx is not None else None
    if p is None or p.kind != "load_part":
        now = p.kind if p else "none"
        raise CommandRefused("measured", State.AWAITING, f"a part is measured at load_part ({now})")
    if r.plan.dry_run:
        raise CommandRefused("measured", State.AWAITING, "a dry run cuts nothing to measure")


def apply(r: JobRunner, corr: dict[str, Any]) -> None:
    """In the cycle: the new total correction goes into the plan the next part's cuts read."""
    assert r.ctx is not None
    r.infeed_correction_mm = corr["infeed_correction_mm"]
    r.plan = dataclasses.replace(r.plan, infeed_correction_mm=r.infeed_correction_mm)
    r.ctx.plan = r.plan
    tracker = getattr(r, "hob_tracker", None)  # the hob state's copy of the plan (docs/shop.md)
    if tracker is not None:
        tracker.plan = r.plan
    last = len(r.job.cuts) - 1
    what = "span" if "span_mm" in corr else "M_dK"
    value = corr.get("span_mm", corr.get("over_balls_mm"))
    message = (
        f"measured {what} {value:g} mm on part {r.ctx.part}: the next part's last cut moves X "
        f"{corr['dx_mm']:+.4f} mm (total {r.infeed_correction_mm:+.4f} mm): "
        f"depth {r.plan.depth_mm(last):g} mm"
    )
    #: measured_part is 1-based: the part before the one about to begin
    fields = {"measured_part": r.ctx.part, "depth_mm": r.plan.depth_mm(last), **corr}
    r.ctx.event("measured", message, **fields)
    if r.ctx.recorder is None:  # between parts: the next part's record gets it too
        _log_in_next_record(r, message, fields)


def _log_in_next_record(r: JobRunner, message: str, fields: dict[str, Any]) -> None:
    ctx = r.ctx
    assert ctx is not None
    hook = ctx.part_hook

    def begin(kind: str, part: int) -> None:
        if hook is not None:
            hook(kind, part)
        if kind == "begin":
            ctx.part_hook = hook
            if ctx.recorder is not None:
                t_s, n = (ctx.cycle.t_s, ctx.cycle.n) if ctx.cycle else (0.0, 0)
                ctx.recorder.event(t_s, n, "measured", message, **fields)

    ctx.part_hook = begin
