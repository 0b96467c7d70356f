"""Virtual gear inspection: the gear a run's recorded actual positions cut.

``inspect_record(PATH)`` reads a run record (:mod:`hobsync.controller.record.format`),
envelopes the hob's recorded motion (:mod:`.envelope`), measures the cut gear like a
gear-measuring machine (:mod:`.measure`) and grades it by ISO 1328-1:2013
(:mod:`.iso1328`); :mod:`.consistency` refuses a record whose meta contradicts its
motion.  :mod:`.report` prints it and draws the charts; ``hobsync inspect`` is
:mod:`hobsync.controller.cli.inspect`.  docs/inspection.md describes the method and its accuracy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.errors import Problem, ProfileError
from hobsync.controller.kinematics.helicoid import Gear, Hob

from . import consistency, iso1328
from .envelope import EnvelopeParams, Trajectory
from .measure import InspectionError, InspectionParams, Measurement, measure_gear

__all__ = [
    "EnvelopeParams",
    "Inspection",
    "InspectionParams",
    "Measurement",
    "grade",
    "inspect_arrays",
    "inspect_record",
]

#: the quantities that set the overall flank tolerance class
GRADED = ("f_pt", "F_p", "F_a", "F_b")

#: what the class is graded from, and what the model leaves out (the report and JSON say so)
MODEL = {
    "kind": "kinematic",
    "graded_from": "the recorded actual motion of a perfect hob: a continuous involute-helicoid thread "
    "with a sharp tip corner",
    "not_modelled": [
        "hob gashes: the generating flats of a finite number of gashes (about 2 um on real gears)",
        "hob form and pitch errors",
        "the hob's tip radius and protuberance",
        "the blank's own errors",
        "deflection of machine, arbor and part",
        "thermal effects",
    ],
    "note": "a real gear from the same motion grades coarser: the class is a bound on the motion's share",
}

#: the job keys of flank modifications; any non-zero one has C_beta and the twist measured
MODIFICATION_KEYS = ("crowning_um", "taper_deg", "diagonal_shift_per_feed")


@dataclass
class Inspection:
    """A measured gear and its ISO 1328-1:2013 classes."""

    source: str
    measurement: Measurement
    classes: dict[str, int]  #: per quantity (worst flank), see iso1328.TOLERANCE_OF
    overall_class: int  #: the coarsest class of f_pt, F_p, F_alpha, F_beta
    tolerances_um: dict[str, float]  #: the tolerances of the overall class (rounded, clause 5.2.3)
    iso_range_notes: list[str]

    def to_dict(self) -> dict[str, Any]:
        m = self.measurement
        return {
            "source": self.source,
            "model": MODEL,
            "summary": m.summary(),
            "nominal": m.nominal,
            "iso1328_2013": {
                "classes": self.classes,
                "overall_class": self.overall_class,
                "graded_by": list(GRADED),
                "tolerances_of_overall_class_um": self.tolerances_um,
                "rounding": iso1328.ROUNDING_RULE,
                "out_of_range": self.iso_range_notes,
            },
            "face_sections": m.face_sections,
            "feed_marks": m.feed_marks,
            "modifications": m.modifications,
            "settings": m.settings,
            "accounting": m.accounting,
        }


def grade(m: Measurement, gear: Gear) -> tuple[dict[str, int], int, dict[str, float], list[str]]:
    """ISO 1328-1:2013 classes of a measurement for ``gear``'s size, graded against the
    tolerances rounded as clause 5.2.3 says (:func:`.iso1328.class_of`)."""
    mn, d, b = gear.normal_module_mm, 2 * gear.pitch_radius_mm, gear.face_width_mm
    worst = m.summary()["worst"]
    worst["F_r"] = m.runout_um
    classes = {
        q: iso1328.class_of(q, float(v), mn, d, b) for q, v in worst.items() if q in iso1328.TOLERANCE_OF
    }
    overall = max(classes[q] for q in GRADED)
    a = min(overall, iso1328.CLASS_MAX)
    tols = {
        iso1328.TOLERANCE_OF[q]: iso1328.tolerance_rounded_um(iso1328.TOLERANCE_OF[q], a, mn, d, b)
        for q in classes
    }
    notes = iso1328.out_of_range(gear.teeth, mn, d, b, gear.helix_angle_deg)
    return classes, overall, tols, notes


def inspect_arrays(
    arrays: dict[str, np.ndarray],
    meta: dict[str, Any],
    params: InspectionParams | None = None,
    *,
    source: str = "(arrays)",
    gear: Gear | None = None,
    hob: Hob | None = None,
) -> Inspection:
    """Inspect record arrays and meta data (as :func:`read_record` returns them)."""
    params = params or InspectionParams()
    from hobsync.controller.record.format import gear_and_hob

    if gear is None or hob is None:
        gear, hob = gear_and_hob(meta, source)
    act = Trajectory.from_arrays(arrays, "act", float(meta["swivel_deg"]))
    if act.t_s.size < 2:
        rule = f"{act.t_s.size} cycles with every actual position known: nothing to envelope"
        raise ProfileError([Problem(source, "arrays.act_*", rule)])
    cmd = None
    has_cmd = all(f"cmd_{a}" in arrays for a in "BCXYZ")
    if params.compare_commanded and has_cmd:
        same = all(np.array_equal(arrays[f"cmd_{a}"], arrays[f"act_{a}"], equal_nan=True) for a in "BCXYZ")
        if not same:
            cmd = Trajectory.from_arrays(arrays, "cmd", float(meta["swivel_deg"]))
            if cmd.t_s.size < 2:
                rule = f"{cmd.t_s.size} cycles with every commanded position known: no tooth phase"
                raise ProfileError([Problem(source, "arrays.cmd_*", rule)])
    job = meta.get("job", {}) if isinstance(meta.get("job"), dict) else {}
    face_z0 = float(job.get("face_z0_mm", 0.0) or 0.0)
    blank = job.get("blank_diameter_mm")
    tip = float(blank) / 2.0 if isinstance(blank, int | float) and math.isfinite(blank) else None
    modified = {
        k: float(v)
        for k in MODIFICATION_KEYS
        if isinstance(v := job.get(k), int | float) and math.isfinite(v) and v != 0
    }
    try:
        m = measure_gear(
            act, gear, hob, params, face_z0_mm=face_z0, tip_radius_mm=tip, commanded=cmd, modified=modified
        )
    except InspectionError as exc:
        raise ProfileError([Problem(source, "arrays.act_*", str(exc))]) from exc
    if cmd is None and params.compare_commanded:
        m.phase_um = 0.0 if has_cmd else None
    classes, overall, tols, notes = grade(m, gear)
    return Inspection(source, m, classes, overall, tols, notes)


def inspect_record(path: str | Path, params: InspectionParams | None = None) -> Inspection:
    """Read, validate and inspect the record at ``path`` (bad input: ProfileError).

    Besides the record format, the meta must describe a gear the measurement can
    evaluate and must not contradict the motion (:mod:`.consistency`): its cycle against
    the time steps (before the envelope), its tooth count, hand and helix angle against
    the measured ones (after).  :func:`inspect_arrays` grades whatever it is given."""
    from hobsync.controller.record.format import gear_and_hob, read_record, record_files

    source = str(record_files(path)[0])
    arrays, meta = read_record(path)
    gear, hob = gear_and_hob(meta, source)
    problems = consistency.before_measuring(source, arrays, meta, gear, hob)
    if problems:
        raise ProfileError(problems)
    ins = inspect_arrays(arrays, meta, params, source=source, gear=gear, hob=hob)
    problems = consistency.against_motion(source, ins.measurement, gear)
    if problems:
        raise ProfileError(problems)
    return ins
