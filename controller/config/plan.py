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

A dry run keeps X further out by :attr:`JobPlan.dry_offset`: the deepest point of every
pass is then the clearance position.  Everything moves, nothing is cut.
The measure-and-correct infeed (``infeed_correction_mm``, + = X further out) applies to the
last cut only, and so does a drawing's target (:class:`DrawingTarget`, the gear's
``span_target_mm`` or ``over_balls_target_mm``): the last cut's X moves by
:meth:`DrawingTarget.offset_mm`, the infeed that turns the zero-backlash nominal W_k (M_dK)
into the target.  Assumption: the job's last ``depth_mm`` cuts the zero-backlash nominal
(X at depth = the design centre distance, as the setup sheet's rows assume).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hobsync.controller.kinematics.checks import ShopWarning, pair_warnings, shift_range, working_zone_mm
from hobsync.controller.kinematics.helicoid import Gear
from hobsync.controller.kinematics.hobbing import HobbingRelation, hob_rotation_sign, hobbing_relation
from hobsync.controller.kinematics.shop import (
    infeed_from_over_balls_mm,
    infeed_from_span_mm,
)
from hobsync.controller.kinematics.shop import over_balls_mm as over_balls_of

from .model import Job

SAFETY_MM = 1.0  #: extra approach along Z beyond the hob's contact half-length
HOB_SPEED_SHARE = 0.95  #: the hob may turn the table at most at this share of its max_speed
HOB_ACCEL_SHARE = 0.5  #: ... and accelerate it at most at this share of its max_accel

#: the largest |dX| a drawing's target or a measured part may ask of the last cut, in normal
#: modules (a wrong k or a misread drawing is refused, not cut)
MAX_TARGET_DX_MODULES = 0.25


@dataclass(frozen=True)
class DrawingTarget:
    """The drawing's tooth-thickness dimension: a span W_k over ``span_teeth`` teeth or a
    dimension M_dK over two balls of ``ball_diameter_mm``, with its deviations.  The value
    aimed at is the middle of the tolerance, nominal + (upper + lower) / 2 (an assumption:
    the shop aims at the middle)."""

    kind: str  #: "span" or "over_balls"
    nominal_mm: float
    upper_mm: float = 0.0
    lower_mm: float = 0.0
    span_teeth: int = 0  #: k (span)
    ball_diameter_mm: float = 0.0  #: D_M (over balls)

    @property
    def key(self) -> str:
        return "gear.span_target_mm" if self.kind == "span" else "gear.over_balls_target_mm"

    @property
    def aim_mm(self) -> float:
        return self.nominal_mm + (self.upper_mm + self.lower_mm) / 2.0

    def zero_backlash_mm(self, gear: Gear) -> float:
        """The same dimension of the zero-backlash design thickness, mm."""
        if self.kind == "span":
            return gear.span_mm(self.span_teeth)
        return over_balls_of(gear, self.ball_diameter_mm)

    def infeed_mm(self, gear: Gear, measured_mm: float) -> float:
        """dX (mm, + = out) that turns a part measured at ``measured_mm`` into :attr:`aim_mm`."""
        if self.kind == "span":
            return infeed_from_span_mm(gear, measured_mm, self.aim_mm)
        return infeed_from_over_balls_mm(gear, self.ball_diameter_mm, measured_mm, self.aim_mm)

    def offset_mm(self, gear: Gear) -> float:
        """dX of the last cut from the zero-backlash depth to the target (- = deeper)."""
        return self.infeed_mm(gear, self.zero_backlash_mm(gear))

    def to_json(self, gear: Gear) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "nominal_mm": self.nominal_mm,
            "upper_mm": self.upper_mm,
            "lower_mm": self.lower_mm,
            "aim_mm": self.aim_mm,
            "span_teeth": self.span_teeth or None,
            "ball_diameter_mm": self.ball_diameter_mm or None,
            "zero_backlash_mm": self.zero_backlash_mm(gear),
            "dx_mm": self.offset_mm(gear),
        }


def drawing_target(job: Job) -> DrawingTarget | None:
    """The drawing's target of a job's gear (``job.extra["drawing_target"]``), if any."""
    t = job.extra.get("drawing_target")
    return t if isinstance(t, DrawingTarget) else None


def measured_correction_mm(
    job: Job, *, span_mm: float | None = None, over_balls_mm: float | None = None
) -> float:
    """dX (mm, + = out) of the next last cut from one measured part: against the drawing's
    target when the gear has one, else against the zero-backlash nominal (span over the
    sheet's k).  A measured M_dK needs an over-balls target (it names the ball)."""
    t = drawing_target(job)
    gear = job.gear
    if (span_mm is None) == (over_balls_mm is None):
        raise ValueError("give one measured value: span_mm or over_balls_mm")
    if span_mm is not None:
        if t is not None and t.kind == "span":
            return t.infeed_mm(gear, span_mm)
        return infeed_from_span_mm(gear, span_mm)
    if t is None or t.kind != "over_balls":
        raise ValueError("a measured M_dK needs the gear's over_balls_target_mm and ball_diameter_mm")
    assert over_balls_mm is not None
    return t.infeed_mm(gear, over_balls_mm)


@dataclass(frozen=True)
class ShiftStrategy:
    """A job's declared hob shift strategy (its ``[shift]`` table; docs/shop.md, "Hob
    management").  ``step_mm``: Y per part (``per_part``; ``continuous``: spread over the
    part's axial passes, Y following Z) or per ``every_parts`` parts (``every_n_parts``);
    ``diagonal``: Y walks by the job's ``[diagonal] shift_per_feed``.  ``at_end``: at the
    end of the usable length, ``wrap`` to its start or ``stop`` with a prompt."""

    strategy: str
    step_mm: float = 0.0
    every_parts: int = 1
    at_end: str = "wrap"


@dataclass(frozen=True)
class JobPlan:
    """The positions, speeds and limits of one job on its machine."""

    job: Job
    rel: HobbingRelation
    dry_run: bool = False
    infeed_correction_mm: float = 0.0  #: dX of the last cut, mm (+ = out)
    #: the first part's Y from the hob state (None: ``job.hob_shift_mm``), mm
    y_start_mm: float | None = None

    @classmethod
    def of(
        cls,
        job: Job,
        *,
        dry_run: bool = False,
        infeed_correction_mm: float = 0.0,
        y_start_mm: float | None = None,
    ) -> JobPlan:
        return cls(job, hobbing_relation(job.gear, job.hob), dry_run, infeed_correction_mm, y_start_mm)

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
        """How much further out X stays in a dry run, mm: by construction the deepest X of
        every pass (crowning, taper and the infeed correction included) is then the
        clearance position ``X_touch + clearance``, so a dry run never enters the blank."""
        if not self.dry_run:
            return 0.0
        deepest = min(self._x_depth_wet(i) for i in range(len(self.job.cuts))) + self.x_excursion_mm()[0]
        return max(self.x_touch + self.job.clearance_mm - deepest, 0.0)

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

    def pass_time_s(self, cut_index: int) -> float:
        """Duration of a cut's axial pass at its feed, s."""
        return self.pass_length_mm / self.feed_mm_per_s(cut_index)

    @property
    def target_offset_mm(self) -> float:
        """dX of the last cut from the drawing's target, mm (0 without one; - = deeper)."""
        t = drawing_target(self.job)
        return 0.0 if t is None else t.offset_mm(self.job.gear)

    def depth_mm(self, cut_index: int) -> float:
        """The depth a cut cuts, mm: the last cut's from the drawing's target and the
        measure-and-correct infeed (the depth the events show)."""
        depth = self.job.cuts[cut_index].depth_mm
        if cut_index == len(self.job.cuts) - 1:
            depth -= self.infeed_correction_mm + self.target_offset_mm
        return depth

    def _x_depth_wet(self, cut_index: int) -> float:
        return self.x_touch - self.depth_mm(cut_index)

    def x_depth(self, cut_index: int) -> float:
        """X at the full depth of a cut (before crowning and taper), mm."""
        return self._x_depth_wet(cut_index) + self.dry_offset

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

    def x_excursion_mm(self) -> tuple[float, float]:
        """Lowest and highest change of X along the face from crowning and taper, mm (the
        extremes of a parabola plus a line lie at the face ends or the vertex)."""
        b = self.face_mm
        zs = [0.0, b / 2, b]
        j = self.job
        if j.crowning_um and j.taper_deg:
            k = (j.crowning_um / 1000.0) / math.tan(j.gear.alpha_n_rad) * 4 / b**2
            zs.append(b / 2 + math.tan(math.radians(j.taper_deg)) / (2 * k))
        xs = [self.x_profile(0.0, z) for z in zs]
        return min(xs), max(xs)

    def x_range(self, cut_index: int) -> tuple[float, float]:
        """Lowest and highest X of a cut's pass (crowning and taper included), mm."""
        xd = self.x_depth(cut_index)
        lo, hi = self.x_excursion_mm()
        return xd + lo, xd + hi

    # -- the hob shift ---------------------------------------------------------------------
    @property
    def shift(self) -> ShiftStrategy | None:
        """The job's declared shift strategy (``[shift]``), if any."""
        s = self.job.extra.get("shift")
        return s if isinstance(s, ShiftStrategy) else None

    def shift_window_mm(self) -> tuple[float, float]:
        """The Y range of the usable hob length, mm: ``Y = 0`` puts the hob's middle on the
        gear (as the rule of half the hob's length assumes); usable length = hob length less
        the working zone at the deepest cut (``kinematics.checks``), centred, so
        ``|Y| <= usable / 2`` keeps the whole working zone on the hob."""
        usable = self.job.hob.length_mm - working_zone_mm(self.job.hob, self.max_depth_mm)
        return -usable / 2, usable / 2

    def shift_per_feed(self, cut_index: int) -> float:
        """mm of Y per mm of Z during a cut's pass: the diagonal's, or the continuous
        strategy's ``step_mm`` spread evenly over the part's passes (each pass walks
        ``step / cuts`` whatever its feed direction)."""
        s = self.shift
        if s is not None and s.strategy == "continuous":
            z0, z1 = self.z_ends(cut_index)
            return s.step_mm / len(self.job.cuts) / (z1 - z0)
        return self.job.diagonal_shift_per_feed

    def part_walk_mm(self) -> float:
        """How far Y walks during one part's passes, mm (continuous or diagonal)."""
        return sum(self.shift_per_feed(i) * (z1 - z0) for i, (z0, z1) in self._passes())

    def _passes(self) -> list[tuple[int, tuple[float, float]]]:
        return [(i, self.z_ends(i)) for i in range(len(self.job.cuts))]

    def _shift_sense(self) -> float:
        s = self.shift
        walk = s.step_mm if s is not None and s.strategy != "diagonal" else self.part_walk_mm()
        return -1.0 if walk < 0 else 1.0

    def bounded_y(self, y: float) -> tuple[float, bool]:
        """A part's start Y kept inside the usable length: ``(y, False)`` when the part's
        whole walk ``[y, y + part walk]`` fits the window, else ``(start of the window,
        True)`` (the low end when Y walks up, the high end when it walks down)."""
        lo, hi = self.shift_window_mm()
        end = y + self.part_walk_mm()
        if min(y, end) >= lo - 1e-9 and max(y, end) <= hi + 1e-9:
            return y, False
        return (lo if self._shift_sense() > 0 else hi), True

    def next_part_y(self, y_end: float, on_position: int) -> tuple[float, int, bool]:
        """The strategy's step after a part that ended at ``y_end`` with ``on_position``
        parts (this one included) cut at its start Y: ``(next start Y, parts on that
        position, wrapped)``.  ``per_part`` steps every part, ``every_n_parts`` when
        ``every_parts`` parts were cut at one position; ``continuous`` and ``diagonal`` go on
        from where the passes ended.  Then :meth:`bounded_y`."""
        s = self.shift
        assert s is not None
        y = y_end
        if s.strategy == "per_part" or (s.strategy == "every_n_parts" and on_position >= s.every_parts):
            y, on_position = y_end + s.step_mm, 0
        elif s.strategy in ("continuous", "diagonal"):
            on_position = 0
        y, wrapped = self.bounded_y(y)
        return y, (0 if wrapped else on_position), wrapped

    def y_walk(self, on_position: int = 0) -> list[float]:
        """Every Y the job sets, in order: the first part's shift, then per part the shift
        between parts and each diagonal (or continuous) pass's end, mm.  With a ``[shift]``
        strategy the first part starts at :attr:`y_start_mm` (the hob state's next
        position) and every step stays in the usable length (:meth:`next_part_y`)."""
        j = self.job
        if self.shift is None:
            y = j.hob_shift_mm
            out = [y]
            for part in range(j.parts):
                if part > 0:
                    y += j.shift_between_parts_mm
                    out.append(y)
                for _i, (z0, z1) in self._passes():
                    y += j.diagonal_shift_per_feed * (z1 - z0)
                    out.append(y)
            return out
        y, _ = self.bounded_y(j.hob_shift_mm if self.y_start_mm is None else self.y_start_mm)
        out = [y]
        for part in range(j.parts):
            if part > 0:
                y, on_position, _ = self.next_part_y(y, on_position + 1)
                out.append(y)
            for i, (z0, z1) in self._passes():
                y += self.shift_per_feed(i) * (z1 - z0)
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

    def z_velocity(self, cut_index: int) -> float:
        """Signed axial feed speed of a cut's pass, mm/s (down: Z decreases)."""
        return self.job.cuts[cut_index].feed_direction.sign * self.feed_mm_per_s(cut_index)

    def table_velocity(self, cut_index: int) -> float:
        """Signed table speed during a cut's pass, deg/s: Theorem A' on the machine axes,
        ``dC/dt = K_B dB/dt + K_Y dy/dt + K_Z dz/dt`` (the differential and the diagonal
        shift included)."""
        rel = self.rel
        vz = self.z_velocity(cut_index)
        vy = self.shift_per_feed(cut_index) * vz
        rad_per_s = rel.k_y_rad_per_mm * vy + rel.k_z_rad_per_mm * vz
        return float(rel.k_b) * self.hob_velocity(cut_index) + math.degrees(rad_per_s)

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

    @property
    def stop_time_s(self) -> float:
        """The common time in which the coupled axes (B, C, Z and, diagonal, Y) can stop
        from the job's highest speeds, each within its own acceleration limit: the longest
        of their stopping times.  The drives' own stop ramps are set from it so that, stopping
        on their own, all of them reach standstill together."""
        m = self.job.machine
        cuts = range(len(self.job.cuts))
        v_b = max(abs(self.hob_velocity(i)) for i in cuts)
        v_c = max(abs(self.table_velocity(i)) for i in cuts)
        v_z = max(self.feed_mm_per_s(i) for i in cuts)
        times = [
            v_b / self.hob_amax_deg_per_s2,
            v_c / m.axes["C"].max_accel_units_per_s2,
            v_z / m.axes["Z"].max_accel_units_per_s2,
        ]
        k = max(abs(self.shift_per_feed(i)) for i in cuts)
        if "Y" in m.axes and k:
            times.append(k * v_z / m.axes["Y"].max_accel_units_per_s2)
        return max(times)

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

    # -- the cutting data of the setup sheet ------------------------------------------------
    def cutting_data(self) -> dict[str, Any]:
        """The shop's cutting data of the job on its machine (``hobsync setup JOB``, the HMI's
        jobs page): per cut the speeds, the feed, the Z and X positions and the pass time;
        then the time per part and per job.  The approach (before the face) and the overrun
        (after it) are the same length, :attr:`approach_mm`.  The times are those of the
        axial passes at 100 % overrides (what :meth:`time_left_s` counts down); rapids,
        ramps and prompts come on top."""
        j = self.job
        d_a0 = j.hob.outside_diameter_mm
        cuts = []
        for i, cut in enumerate(j.cuts):
            z0, z1 = self.z_ends(i)
            cuts.append(
                {
                    "name": cut.name,
                    "depth_mm": self.depth_mm(i),
                    "hob_rpm": cut.hob_speed_rpm,
                    "table_rpm": self.table_rpm(i),
                    "cutting_speed_m_per_min": math.pi * d_a0 * cut.hob_speed_rpm / 1000.0,
                    "feed_mm_per_rev": cut.feed_mm_per_rev,
                    "feed_mm_per_min": self.feed_mm_per_s(i) * 60.0,
                    "approach_mm": self.approach_mm,
                    "overrun_mm": self.approach_mm,
                    "z_start_mm": z0,
                    "z_end_mm": z1,
                    "x_depth_mm": self.x_depth(i),
                    "time_s": self.pass_time_s(i),
                }
            )
        return {
            "cuts": cuts,
            "pass_length_mm": self.pass_length_mm,
            "x_touch_mm": self.x_touch,
            "x_clear_mm": self.x_clear,
            "parts": j.parts,
            "time_per_part_s": sum(c["time_s"] for c in cuts),
            "time_total_s": self.time_left_s(0, 0, 0.0),
        }

    def warnings(self) -> list[ShopWarning]:
        """What a shop wants to hear of this job (:mod:`hobsync.controller.kinematics.checks`):
        the pair's hunting tooth, undercut and pointed tip, and the hob shift range."""
        found = pair_warnings(self.job.gear, self.job.hob)
        walk = shift_range(self.job.hob, self.max_depth_mm, self.y_walk())
        return found + ([walk] if walk is not None else [])

