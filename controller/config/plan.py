"""Where a validated job puts the machine's axes: the job's plan in machine units.

Pure arithmetic on the validated profiles (no I/O, no clock).  The runtime's sequence
moves the axes to these positions, the job-vs-machine rules
(:mod:`hobsync.controller.config.rules`) check them against the machine before anything
moves, and the setup sheet can print them.

Geometry (machine frame of docs/sign-conventions.md, X = centre distance):

* ``X_touch = blank_diameter/2 + hob.outside_diameter/2`` (hob tip on the blank's tip);
  ``X(depth) = X_touch - depth``; clearance position ``X_touch + clearance_mm``.
* The face runs from ``Z = 0`` (table side) to ``Z = b``; a pass runs over
  ``b + 2 L``, ``L = sqrt(h (d_a0 - h)) / cos(A) + 1 mm`` (the hob's contact half-length
  at the deepest cut ``h``, swivel ``A``).
* Crowning ``X += -(C_b / tan(alpha_n)) (2 (z - b/2) / b)^2`` and taper
  ``X += (z - b/2) tan(taper)``, with ``z`` clamped to the face; diagonal
  ``Y = Y_start + k (Z - Z_start)``, so Y walks on by ``k (Z_end - Z_start)`` each pass.
* Hob direction: :func:`~hobsync.controller.kinematics.hobbing.hob_rotation_sign`.
* Feed: ``v_Z = feed_mm_per_rev x table rev/s``, table rev/s = hob rpm x starts / teeth / 60.
* The hob's ramp is limited so that the table can follow it: at most 95 % of the table's
  speed and 50 % of its acceleration through the ratio ``|K_B|``.

A dry run keeps X ``depth + clearance`` further out: everything moves, nothing is cut.
The measure-and-correct infeed (``infeed_correction_mm``, + = X further out) applies to the
last cut only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hobsync.controller.kinematics.hobbing import HobbingRelation, hob_rotation_sign, hobbing_relation

from .model import Job

SAFETY_MM = 1.0  #: extra approach along Z beyond the hob's contact half-length
HOB_SPEED_SHARE = 0.95  #: the hob may turn the table at most at this share of its max_speed
HOB_ACCEL_SHARE = 0.5  #: ... and accelerate it at most at this share of its max_accel


@dataclass(frozen=True)
class JobPlan:
    """The positions, speeds and limits of one job on its machine."""

    job: Job
    rel: HobbingRelation
    dry_run: bool = False
    infeed_correction_mm: float = 0.0  #: dX of the last cut, mm (+ = out)

    @classmethod
    def of(cls, job: Job, *, dry_run: bool = False, infeed_correction_mm: float = 0.0) -> JobPlan:
        return cls(job, hobbing_relation(job.gear, job.hob), dry_run, infeed_correction_mm)

    # -- geometry -------------------------------------------------------------------------
    @property
    def swivel_deg(self) -> float:
        return math.degrees(self.rel.swivel_angle_rad)

    @property
    def face_mm(self) -> float:
        return self.job.gear.face_width_mm

    @property
    def max_depth_mm(self) -> float:
        return max(cut.depth_mm for cut in self.job.cuts)

    @property
    def x_touch(self) -> float:
        """X with the hob tip on the blank's tip, mm."""
        return self.job.blank_diameter_mm / 2 + self.job.hob.outside_diameter_mm / 2

    @property
    def dry_offset(self) -> float:
        """How much further out X stays in a dry run, mm."""
        return (self.max_depth_mm + self.job.clearance_mm) if self.dry_run else 0.0

    @property
    def x_clear(self) -> float:
        """The clearance position of X, mm."""
        return self.x_touch + self.job.clearance_mm + self.dry_offset

    @property
    def approach_mm(self) -> float:
        """Z travel beyond each end of the face: the hob's contact half-length + a margin."""
        depth = self.max_depth_mm
        cos_a = max(math.cos(self.rel.swivel_angle_rad), 0.5)
        d_a0 = self.job.hob.outside_diameter_mm
        return math.sqrt(max(depth * (d_a0 - depth), 0.0)) / cos_a + SAFETY_MM

    def z_ends(self, cut_index: int) -> tuple[float, float]:
        """(start, end) of the axial pass of a cut, mm."""
        top, bottom = self.face_mm + self.approach_mm, -self.approach_mm
        down = self.job.cuts[cut_index].feed_direction.sign < 0
        return (top, bottom) if down else (bottom, top)

    @property
    def pass_length_mm(self) -> float:
        return self.face_mm + 2 * self.approach_mm

    def x_depth(self, cut_index: int) -> float:
        """X at the full depth of a cut (before crowning and taper), mm."""
        depth = self.job.cuts[cut_index].depth_mm
        if cut_index == len(self.job.cuts) - 1:
            depth -= self.infeed_correction_mm
        return self.x_touch - depth + self.dry_offset

    def x_profile(self, x_depth: float, z: float) -> float:
        """X(z) on a pass: crowning and taper about mid-face, z clamped to the face."""
        j = self.job
        b = self.face_mm
        zc = min(max(z, 0.0), b) - b / 2
        x = x_depth
        if j.crowning_um:
            x -= (j.crowning_um / 1000.0) / math.tan(j.gear.alpha_n_rad) * (2 * zc / b) ** 2
        if j.taper_deg:
            x += zc * math.tan(math.radians(j.taper_deg))
        return x

    def x_range(self, cut_index: int) -> tuple[float, float]:
        """Lowest and highest X of a cut's pass (crowning and taper included), mm."""
        xd = self.x_depth(cut_index)
        zs = (0.0, self.face_mm / 2, self.face_mm)
        xs = [self.x_profile(xd, z) for z in zs]
        return min(xs), max(xs)

    def y_walk(self) -> list[float]:
        """Every Y the job sets, in order: the first part's shift, then per part the shift
        between parts and each diagonal pass's end, mm."""
        j = self.job
        y = j.hob_shift_mm
        out = [y]
        for part in range(j.parts):
            if part > 0:
                y += j.shift_between_parts_mm
                out.append(y)
            for i in range(len(j.cuts)):
                z0, z1 = self.z_ends(i)
                y += j.diagonal_shift_per_feed * (z1 - z0)
                out.append(y)
        return out

    # -- speeds -----------------------------------------------------------------------------
    def table_rpm(self, cut_index: int) -> float:
        cut = self.job.cuts[cut_index]
        return cut.hob_speed_rpm * self.job.hob.starts / self.job.gear.teeth

    def hob_velocity(self, cut_index: int) -> float:
        """Signed hob speed of a cut, deg/s."""
        cut = self.job.cuts[cut_index]
        return hob_rotation_sign(cut.method, cut.feed_direction) * cut.hob_speed_rpm * 6.0

    def feed_mm_per_s(self, cut_index: int) -> float:
        """Axial feed speed of a cut, mm/s."""
        cut = self.job.cuts[cut_index]
        return cut.feed_mm_per_rev * cut.hob_speed_rpm * self.job.hob.starts / self.job.gear.teeth / 60.0

    @property
    def k_b(self) -> float:
        """|table turns per hob turn|."""
        return abs(float(self.rel.k_b))

    @property
    def hob_vmax_deg_per_s(self) -> float:
        """The hob's speed limit in ramps: its own, and what the table can follow."""
        m = self.job.machine
        return min(
            m.axes["B"].max_speed_units_per_s, HOB_SPEED_SHARE * m.axes["C"].max_speed_units_per_s / self.k_b
        )

    @property
    def hob_amax_deg_per_s2(self) -> float:
        """The hob's acceleration limit in ramps: its own, and what the table can follow."""
        m = self.job.machine
        return min(
            m.axes["B"].max_accel_units_per_s2,
            HOB_ACCEL_SHARE * m.axes["C"].max_accel_units_per_s2 / self.k_b,
        )

    def time_left_s(self, part: int, cut_index: int, fraction: float) -> float:
        """Cutting time left from ``fraction`` of the pass of cut ``cut_index`` of part
        ``part`` (0-based) to the end of the job, s (axial passes only)."""
        total = 0.0
        length = self.pass_length_mm
        for p in range(part, self.job.parts):
            for i in range(len(self.job.cuts)):
                if p == part and i < cut_index:
                    continue
                left = length * ((1 - fraction) if (p == part and i == cut_index) else 1.0)
                total += left / self.feed_mm_per_s(i)
        return total
