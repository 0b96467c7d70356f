"""What :func:`~hobsync.controller.inspect.inspect_record` checks besides the record
format: that the meta describes a gear the measurement can evaluate (before the
envelope), and that the meta does not contradict the motion it records (cheap checks
before, and the measured tooth count, hand and helix angle after).  Each problem names
both sides: ``meta.gear.teeth: 31, but the motion cuts 30 teeth (...)``.

The tolerances (docs/inspection.md, section 4):

* tooth count: exactly the meta's ``gear.teeth``;
* hand: the meta's ``gear.hand``, for a helical gear whose measured helix is at least
  :data:`HAND_MIN_DEG` (a smaller one is not clearly of either hand);
* helix angle: within :data:`HELIX_TOL_DEG` of the meta's ``gear.helix_angle_deg`` (at
  the reference circle; spur = 0);
* cycle: the median step of ``t_s`` within :data:`CYCLE_TOL` of ``meta.cycle_s``, and no
  step shorter than ``(1 - CYCLE_TOL) cycle_s`` (the engine schedules whole cycles; a
  skipped cycle is a step of two);
* the measured tip (``meta.job.blank_diameter_mm``, else the gear's tip diameter): above
  the base circle (an involute to measure) and at most :data:`TIP_MARGIN_MODULES` module
  above the gear's tip radius (the profile range ends at the blank).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hobsync.controller.errors import Problem
from hobsync.controller.kinematics.helicoid import Gear, Hob

from .envelope import HobModel
from .measure import Measurement

#: the measured helix angle may differ from the meta's by this much, deg
HELIX_TOL_DEG = 1.0
#: a measured helix angle at least this large has a hand, deg
HAND_MIN_DEG = 0.5
#: the time step of t_s may differ from meta.cycle_s by this fraction
CYCLE_TOL = 0.01
#: the blank (the measured tip) may stand this many modules radially above the gear's tip
TIP_MARGIN_MODULES = 1.0


def _nominal_gear(gear: Gear) -> None:
    """Evaluate what the measurement takes from the gear (raises on a degenerate one)."""
    k = gear.span_teeth()
    for v in (gear.span_mm(k), gear.normal_tooth_thickness_mm, gear.base_radius_mm, gear.root_radius_mm):
        if not math.isfinite(v):
            raise ValueError("a nominal dimension is not finite")
    if not gear.is_spur and not math.isfinite(gear.lead_mm):
        raise ValueError("the lead is not finite")


def _geometry_problems(source: str, gear: Gear, hob: Hob, meta: dict[str, Any]) -> list[Problem]:
    """The gear and hob of the meta as the measurement needs them."""
    problems = []
    for key, evaluate in (
        ("meta.gear", lambda: _nominal_gear(gear)),
        ("meta.hob", lambda: HobModel.from_hob(hob)),
    ):
        try:
            evaluate()
        except (ArithmeticError, ValueError) as exc:
            problems.append(Problem(source, key, f"its nominal geometry cannot be computed ({exc})"))
    if problems:
        return problems
    job = meta.get("job") if isinstance(meta.get("job"), dict) else {}
    blank = job.get("blank_diameter_mm")
    key, tip_d = (
        ("meta.job.blank_diameter_mm", float(blank))
        if blank is not None
        else ("meta.gear.tip_diameter_mm", 2 * gear.tip_radius_mm)
    )
    base_d = 2 * gear.base_radius_mm
    most_d = 2 * gear.tip_radius_mm + 2 * TIP_MARGIN_MODULES * gear.normal_module_mm
    if not tip_d > base_d:
        rule = (
            f"{tip_d:.4f} mm is not above the base diameter {base_d:.4f} mm of the meta's gear "
            f"({gear.teeth} teeth): no involute to measure"
        )
        problems.append(Problem(source, key, rule))
    elif tip_d > most_d:
        rule = (
            f"{tip_d:.4f} mm is more than {TIP_MARGIN_MODULES:g} module above the tip radius of the "
            f"meta's gear (diameter {2 * gear.tip_radius_mm:.4f} mm): the hob does not reach the top"
        )
        problems.append(Problem(source, key, rule))
    return problems


def _cycle_problems(source: str, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> list[Problem]:
    cycle_s = float(meta["cycle_s"])
    dt = np.diff(arrays["t_s"])
    if dt.size == 0:
        return []
    median = float(np.median(dt))
    if abs(median - cycle_s) > CYCLE_TOL * cycle_s:
        return [Problem(source, "meta.cycle_s", f"{cycle_s:g} s, but the time step of t_s is {median:.6g} s")]
    short = int(np.argmin(dt))
    if dt[short] < (1.0 - CYCLE_TOL) * cycle_s:
        rule = f"{cycle_s:g} s, but t_s steps by {dt[short]:.6g} s at row {short + 1}"
        return [Problem(source, "meta.cycle_s", rule)]
    return []


def before_measuring(
    source: str, arrays: dict[str, np.ndarray], meta: dict[str, Any], gear: Gear, hob: Hob
) -> list[Problem]:
    """Problems found before the envelope: a gear the measurement cannot evaluate, a cycle
    that contradicts the time steps."""
    return _geometry_problems(source, gear, hob, meta) + _cycle_problems(source, arrays, meta)


def against_motion(source: str, m: Measurement, gear: Gear) -> list[Problem]:
    """The meta's tooth count, hand and helix angle against the measured ones."""
    problems = []
    if m.teeth != gear.teeth:
        problems.append(
            Problem(
                source,
                "meta.gear.teeth",
                f"{gear.teeth}, but the motion cuts {m.teeth} teeth "
                f"(tooth spaces per table turn {m.teeth_exact:.4f})",
            )
        )
    beta = m.helix_angle_deg
    if not gear.is_spur and abs(beta) >= HAND_MIN_DEG and m.hand != gear.hand.value:
        problems.append(
            Problem(
                source,
                "meta.gear.hand",
                f"{gear.hand.value}, but the motion cuts a {m.hand}-hand helix ({beta:+.4f} deg)",
            )
        )
    if m.teeth == gear.teeth and abs(abs(beta) - gear.helix_angle_deg) > HELIX_TOL_DEG:
        problems.append(
            Problem(
                source,
                "meta.gear.helix_angle_deg",
                f"{gear.helix_angle_deg:g}, but the motion cuts a helix of {abs(beta):.4f} deg at the "
                f"reference circle (tolerance {HELIX_TOL_DEG:g} deg)",
            )
        )
    return problems
