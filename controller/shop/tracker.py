"""The hob state in a run: where the first part starts, what each part adds, the life limit.

The runtime (:mod:`hobsync.controller.runtime.sequence`) asks it before every part and tells
it after every part; it reads and writes the state file (:mod:`.hobstate`) and knows no
runtime.  Written after each finished part (the end Y, the parts at that position, one more
part and the part's cutting path); a part that was stopped is not counted and its Y is not
written (the next run starts that position again).  A dry run cuts nothing: it neither
reads the start Y from the state nor writes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hobsync.controller.config.plan import JobPlan

from .hobstate import HobState, hob_name, load_state, pass_path_m, save_state


class HobTracker:
    """One run's view of its hob's state."""

    def __init__(self, folder: Path, plan: JobPlan):
        self.folder = folder
        self.plan = plan
        self.state: HobState = load_state(folder, hob_name(plan.job.hob_file))
        life = plan.job.extra.get("hob_life") or {}
        self.life_parts: int | None = life.get("life_parts")
        self.life_m: float | None = life.get("life_m")

    def first_part(self, plan: JobPlan) -> tuple[float, int, bool]:
        """(Y, parts already at that Y, wrapped) of the run's first part: the step after the
        state's last part, as if this run went on from it; without a state the job's
        ``hob_shift_mm``."""
        s = self.state
        if s.shift_mm is None or plan.shift is None:
            y, wrapped = plan.bounded_y(plan.job.hob_shift_mm)
            return y, 0, wrapped
        return plan.next_part_y(s.shift_mm, s.parts_on_position)

    def part_path_m(self) -> float:
        """The cutting path of one part's passes, m (:func:`.hobstate.pass_path_m`)."""
        p, j = self.plan, self.plan.job
        ratio = j.gear.teeth / j.hob.starts
        d_a0 = j.hob.outside_diameter_mm
        return sum(pass_path_m(d_a0, p.pass_length_mm, c.feed_mm_per_rev, ratio) for c in j.cuts)

    def part_done(self, y_end_mm: float | None, on_position: int) -> Path:
        """A finished part: written at once (atomically)."""
        s = self.state
        if y_end_mm is not None:
            s.shift_mm = y_end_mm
            s.parts_on_position = on_position
        s.parts_since_sharpening += 1
        s.cut_path_m += self.part_path_m()
        return save_state(self.folder, s)

    def life_reached(self) -> dict[str, Any] | None:
        """The life limit reached (parts or path since sharpening at or above its limit):
        what to tell the operator, else None."""
        s = self.state
        over = []
        if self.life_parts is not None and s.parts_since_sharpening >= self.life_parts:
            over.append(f"{s.parts_since_sharpening} parts (limit {self.life_parts})")
        if self.life_m is not None and s.cut_path_m >= self.life_m:
            over.append(f"{s.cut_path_m:.1f} m cut (limit {self.life_m:g} m)")
        if not over:
            return None
        return {
            "text": f"hob {s.hob} reached its life since sharpening: "
            + ", ".join(over)
            + "; sharpen or change it (hobsync hob sharpened), then confirm",
            "parts_since_sharpening": s.parts_since_sharpening,
            "cut_path_m": round(s.cut_path_m, 3),
            "life_parts": self.life_parts,
            "life_m": self.life_m,
        }
