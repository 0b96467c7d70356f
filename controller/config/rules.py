"""What a machine must be able to do, and what a job asks of its machine: the rules that
need more than one key, as :class:`~hobsync.controller.errors.Problem` objects.

``hobsync check`` and ``hobsync run`` both apply them before anything moves, so check
refuses exactly what run would refuse, with the same message (exit 2 for both).

**Machine rules** (:func:`machine_problems`): every bus names an installed driver whose
entry point accepts the bus spec and, with ``simulate = true``, has an embedded
simulator; every axis address is one of its protocol; every drive profile is of the
bus's protocol, offers a cyclic mode and supports the machine's cycle.

**Axis rules**: every axis resolves at least :data:`MIN_ROTARY_COUNTS_PER_REV` counts per
revolution (rotary) or :data:`MIN_LINEAR_COUNTS_PER_MM` per mm (linear); its ``max_speed``
in counts/s fits the drives' INT32 velocities; a rotary axis turns less than
:data:`MAX_ROTARY_DEG_PER_CYCLE` per cycle (the unwrapping of the positions needs it).

**Job rules** (:func:`job_problems`), in machine units, from the job's plan
(:class:`~hobsync.controller.config.plan.JobPlan`):

* the blank: above the gear's root diameter (else nothing is cut) and at most
  :data:`BLANK_OVER_TIP_MODULES` modules above its tip diameter; the deepest cut stays
  outside the work axis;
* crowning and taper change X along the face by at most a quarter of the tooth depth;
* the hob shift: every Y the job sets (first part, between parts, diagonal passes) stays
  within half the hob's length of its middle;
* every axial pass takes at most :data:`MAX_PASS_TIME_S`;

* speeds: the hob speed of every cut within ``axes.B.max_speed``, the table speed it
  gives (hob rpm x starts / teeth) within ``axes.C.max_speed``; the axial feed within
  ``axes.Z.max_speed``; each message gives the highest allowed value;
* travel of every axis over the whole job within its soft limits: X from the deepest
  point of every pass (crowning, taper and the measure-and-correct infeed included) to the
  clearance position (a dry run's offset included), Z over every pass with its approach,
  Y over the first part's shift, the shift between parts and every diagonal pass;
* a hob shift, a shift between parts or diagonal hobbing needs a Y axis;
* run options: a stored phase (``job.phase_deg``) and a tooth-gap sensor exclude each
  other, the sensor's own settings, and an infeed correction must leave the last cut
  deeper than the one before it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hobsync.controller.errors import DriverLoadError, Problem
from hobsync.drivers import registry
from hobsync.drivers.base import Mode

from .model import Job, Machine
from .plan import JobPlan

CYCLIC_MODES = frozenset({Mode.CSP, Mode.CSV, Mode.PROFILE_VELOCITY})
MIN_ROTARY_COUNTS_PER_REV = 36_000  #: counts per axis revolution (36 arcsec)
MIN_LINEAR_COUNTS_PER_MM = 1000  #: counts per mm (1 µm)
INT32_LIMIT = 1 << 31  #: drive velocities (0x60FF, 0x60B1, 0x606C) are INT32 counts/s
MAX_ROTARY_DEG_PER_CYCLE = 90.0  #: positions unwrap by the shortest difference: less than half a turn
BLANK_OVER_TIP_MODULES = 4.0  #: the blank may be this many modules above the tip diameter
MAX_PASS_TIME_S = 24 * 3600.0  #: one axial pass at most a day


def machine_problems(machine: Machine, drives: Mapping[Path, Any]) -> list[Problem]:
    """Rules across a machine's buses, axes and drive profiles (see the module docstring).
    ``drives``: resolved drive-profile path -> the validated profile (None if it failed)."""
    f = machine.file
    out: list[Problem] = axis_problems(machine)
    installed = registry.available()
    factories: dict[str, Any] = {}
    for name, bus in machine.buses.items():
        where = f"buses.{name}"
        if bus.driver not in installed:
            known = ", ".join(sorted(installed)) or "none"
            out.append(
                Problem(f, f"{where}.driver", f"no driver {bus.driver!r} is installed (known: {known})")
            )
            continue
        try:
            factory = registry.load(bus.driver)
        except DriverLoadError as exc:
            out.append(Problem(f, f"{where}.driver", str(exc)))
            continue
        factories[name] = factory
        why = factory.bus_spec_problem(bus.spec)
        if why:
            out.append(Problem(f, f"{where}.spec", why))
        if bus.simulate and not factory.simulator:
            out.append(Problem(f, f"{where}.simulate", f"driver {bus.driver!r} has no embedded simulator"))
    for letter, axis in machine.axes.items():
        factory = factories.get(axis.bus)
        if factory is None:
            continue
        why = factory.address_problem(axis.address)
        if why:
            out.append(Problem(f, f"axes.{letter}.address", why))
        profile = drives.get(Path(axis.drive).resolve())
        if profile is None:
            continue
        if profile.protocol != factory.name:
            out.append(
                Problem(
                    f,
                    f"axes.{letter}.drive",
                    f"a {profile.protocol} drive profile on bus {axis.bus!r}, "
                    f"whose driver is {factory.name!r}",
                )
            )
            continue
        if not CYCLIC_MODES & set(profile.modes):
            out.append(
                Problem(f, f"axes.{letter}.drive", "the drive profile offers no cyclic mode (csp, csv, pv)")
            )
        if profile.min_cycle_s > machine.cycle_s + 1e-12:
            out.append(
                Problem(
                    f,
                    "machine.cycle_ms",
                    f"{machine.cycle_s * 1e3:g} ms is shorter than the {profile.min_cycle_s * 1e3:g} ms "
                    f"the drive of axis {letter} supports ({Path(profile.path).name})",
                )
            )
    return out


def _speed_problems(job: Job, plan: JobPlan) -> list[Problem]:
    m = job.machine
    b, c, z = m.axes["B"], m.axes["C"], m.axes["Z"]
    ratio = job.hob.starts / job.gear.teeth
    hob_max_rpm = min(b.max_speed, c.max_speed / ratio)
    # a cut given by its cutting speed is told the highest cutting speed (same hob)
    v_c_per_rpm = math.pi * job.hob.outside_diameter_mm / 1000.0
    out: list[Problem] = []
    for i, cut in enumerate(job.cuts):
        by_v_c = cut.cutting_speed_m_per_min is not None
        key = f"cuts[{i}].{'cutting_speed_m_per_min' if by_v_c else 'hob_speed_rpm'}"
        given = (
            f"{cut.cutting_speed_m_per_min:g} m/min ({cut.hob_speed_rpm:.4g} rpm)"
            if by_v_c
            else (f"{cut.hob_speed_rpm:g} rpm")
        )
        most = f"at most {hob_max_rpm:.4g} rpm" + (
            f" = {hob_max_rpm * v_c_per_rpm:.4g} m/min" if by_v_c else ""
        )
        table_rpm = plan.table_rpm(i)
        if table_rpm > c.max_speed:
            out.append(
                Problem(
                    job.file,
                    key,
                    f"{given} turns the table at {table_rpm:.2f} rpm, above "
                    f"axes.C.max_speed {c.max_speed:g} rpm of {m.file}: {most}",
                )
            )
        if cut.hob_speed_rpm > b.max_speed:
            out.append(
                Problem(
                    job.file,
                    key,
                    f"{given} is above axes.B.max_speed {b.max_speed:g} rpm of {m.file}: {most}",
                )
            )
        vz_mm_per_min = plan.feed_mm_per_s(i) * 60.0
        if vz_mm_per_min > z.max_speed:
            most = cut.feed_mm_per_rev * z.max_speed / vz_mm_per_min
            out.append(
                Problem(
                    job.file,
                    f"cuts[{i}].feed_mm_per_rev",
                    f"{vz_mm_per_min:.1f} mm/min is above axes.Z.max_speed {z.max_speed:g} mm/min of "
                    f"{m.file}: at most {most:.4g} mm/rev at {cut.hob_speed_rpm:g} rpm",
                )
            )
    return out


def _limit_problems(machine: Machine, letter: str, lo: float, hi: float, why: str) -> list[Problem]:
    cfg = machine.axes[letter]
    out: list[Problem] = []
    if cfg.min_position is not None and lo < cfg.min_position:
        out.append(
            Problem(
                machine.file,
                f"axes.{letter}.min_position",
                f"{cfg.min_position:g} {cfg.unit}: the job needs {letter} down to {lo:.3f} {cfg.unit} "
                f"({why})",
            )
        )
    if cfg.max_position is not None and hi > cfg.max_position:
        out.append(
            Problem(
                machine.file,
                f"axes.{letter}.max_position",
                f"{cfg.max_position:g} {cfg.unit}: the job needs {letter} up to {hi:.3f} {cfg.unit} ({why})",
            )
        )
    return out


def _travel_problems(job: Job, plan: JobPlan) -> list[Problem]:
    m = job.machine
    n = len(job.cuts)
    xs = [v for i in range(n) for v in plan.x_range(i)] + [plan.x_clear]
    zs = [v for i in range(n) for v in plan.z_ends(i)]
    out = _limit_problems(m, "X", min(xs), max(xs), "from the deepest point of the passes to the clearance")
    out += _limit_problems(m, "Z", min(zs), max(zs), "the passes with their approach")
    if "Y" in m.axes:
        ys = plan.y_walk()
        out += _limit_problems(m, "Y", min(ys), max(ys), "hob shift, shift between parts and diagonal passes")
        return out
    for key, value, used in (
        ("job.hob_shift_mm", job.hob_shift_mm, job.hob_shift_mm != 0),
        (
            "job.shift_between_parts_mm",
            job.shift_between_parts_mm,
            job.shift_between_parts_mm != 0 and job.parts > 1,
        ),
    ):
        if used:
            out.append(Problem(job.file, key, f"{value:g} mm needs a Y (shift) axis, which {m.file} has not"))
    if job.diagonal_shift_per_feed:
        out.append(Problem(job.file, "diagonal.shift_per_feed", "diagonal hobbing needs a Y (shift) axis"))
    return out


def _blank_problems(job: Job, plan: JobPlan) -> list[Problem]:
    g = job.gear
    out: list[Problem] = []
    blank, root, tip = job.blank_diameter_mm, 2 * g.root_radius_mm, 2 * g.tip_radius_mm
    if blank <= root:
        out.append(
            Problem(
                job.file,
                "job.blank_diameter_mm",
                f"{blank:g} mm is not above the gear's root diameter {root:.3f} mm: "
                "the hob would cut nothing",
            )
        )
    elif blank > tip + 2 * BLANK_OVER_TIP_MODULES * g.normal_module_mm:
        most = tip + 2 * BLANK_OVER_TIP_MODULES * g.normal_module_mm
        out.append(
            Problem(
                job.file,
                "job.blank_diameter_mm",
                f"{blank:g} mm is more than {BLANK_OVER_TIP_MODULES:g} modules above the gear's tip diameter "
                f"{tip:.3f} mm: at most {most:.3f} mm",
            )
        )
    bottom = blank / 2 - plan.max_depth_mm
    if bottom <= 0:
        out.append(
            Problem(
                job.file,
                "cuts.depth_mm",
                f"the deepest cut reaches radius {bottom:.3f} mm: through the work axis",
            )
        )
    lo, hi = plan.x_excursion_mm()
    tooth_depth = g.tip_radius_mm - g.root_radius_mm
    if hi - lo > tooth_depth / 4:
        key = "crowning.amount_um" if job.crowning_um else "taper.angle_deg"
        out.append(
            Problem(
                job.file,
                key,
                f"crowning and taper move X by {hi - lo:.3f} mm along the face: more than a quarter of the "
                f"tooth depth {tooth_depth:.3f} mm",
            )
        )
    return out


def _shift_problems(job: Job, plan: JobPlan) -> list[Problem]:
    """Every Y the job sets within half the hob's length (Y = 0: the hob's middle)."""
    half = job.hob.length_mm / 2
    if abs(job.hob_shift_mm) > half:
        return [
            Problem(
                job.file,
                "job.hob_shift_mm",
                f"{job.hob_shift_mm:g} mm is beyond half the hob's length ({half:g} mm)",
            )
        ]
    walk = plan.y_walk()
    worst = max(walk, key=abs)
    if abs(worst) <= half:
        return []
    key = "diagonal.shift_per_feed" if job.diagonal_shift_per_feed else "job.shift_between_parts_mm"
    return [
        Problem(
            job.file,
            key,
            f"the hob shift reaches Y = {worst:.3f} mm over the job ({job.parts} parts, "
            f"{len(job.cuts)} cuts): beyond half the hob's length ({half:g} mm)",
        )
    ]


def _time_problems(job: Job, plan: JobPlan) -> list[Problem]:
    out: list[Problem] = []
    for i, cut in enumerate(job.cuts):
        t = plan.pass_time_s(i)
        if t > MAX_PASS_TIME_S:
            out.append(
                Problem(
                    job.file,
                    f"cuts[{i}].feed_mm_per_rev",
                    f"the pass of {plan.pass_length_mm:.1f} mm at {plan.feed_mm_per_s(i) * 60:.4g} mm/min "
                    f"({cut.feed_mm_per_rev:g} mm/rev, {cut.hob_speed_rpm:g} rpm) takes {t / 3600:.3g} h: "
                    f"at most {MAX_PASS_TIME_S / 3600:g} h",
                )
            )
    return out


def axis_problems(machine: Machine) -> list[Problem]:
    """Encoder resolution, INT32 velocities and the turn per cycle of every axis."""
    out: list[Problem] = []
    f = machine.file
    for letter, a in machine.axes.items():
        per_unit = float(a.counts_per_unit)  # per axis revolution (rotary) or per mm
        where = f"axes.{letter}.counts_per_rev"
        if a.rotary and per_unit < MIN_ROTARY_COUNTS_PER_REV:
            out.append(
                Problem(
                    f,
                    where,
                    f"{per_unit:.6g} counts per axis revolution: at least {MIN_ROTARY_COUNTS_PER_REV} "
                    f"(36 arcsec) are needed",
                )
            )
        if not a.rotary and per_unit < MIN_LINEAR_COUNTS_PER_MM:
            out.append(
                Problem(
                    f,
                    where,
                    f"{per_unit:.6g} counts per mm: at least {MIN_LINEAR_COUNTS_PER_MM} (1 µm) are needed",
                )
            )
        v_counts = a.max_speed_units_per_s * (per_unit / 360.0 if a.rotary else per_unit) * 1.1
        if v_counts >= INT32_LIMIT:
            out.append(
                Problem(
                    f,
                    where,
                    f"max_speed {a.max_speed:g} is {v_counts:.4g} counts/s (with 10 % margin): beyond "
                    "the drives' INT32 velocity range",
                )
            )
        if a.rotary and a.max_speed_units_per_s * machine.cycle_s > MAX_ROTARY_DEG_PER_CYCLE:
            out.append(
                Problem(
                    f,
                    f"axes.{letter}.max_speed",
                    f"{a.max_speed:g} rpm turns the axis {a.max_speed_units_per_s * machine.cycle_s:.1f} "
                    f"deg per {machine.cycle_s * 1e3:g} ms cycle: at most {MAX_ROTARY_DEG_PER_CYCLE:g} deg",
                )
            )
    return out


def _option_problems(job: Job, infeed_correction_mm: float, sensor: Any) -> list[Problem]:
    out: list[Problem] = []
    if sensor is not None:
        if job.phase_deg is not None:
            out.append(
                Problem(
                    job.file,
                    "job.phase_deg",
                    "a stored phase and a tooth-gap sensor exclude each other (drop one)",
                )
            )
        table_max = job.machine.axes["C"].max_speed_units_per_s
        out += [Problem("(tooth-gap sensor)", "sensor", p) for p in sensor.check(job.gear.teeth, table_max)]
    corr = infeed_correction_mm
    if not math.isfinite(corr):
        out.append(
            Problem("(arguments)", "--span-measured", f"the infeed correction {corr!r} mm is not finite")
        )
    elif corr:
        last = job.cuts[-1].depth_mm - corr
        prev = job.cuts[-2].depth_mm if len(job.cuts) > 1 else 0.0
        if last <= prev:
            out.append(
                Problem(
                    job.file,
                    f"cuts[{len(job.cuts) - 1}].depth_mm",
                    f"the correction dX = {corr:+.4f} mm makes the last cut {last:.4f} mm deep, not deeper "
                    f"than {prev:g} mm before it (the gear is already thinner than the target)",
                )
            )
    return out


def job_problems(
    job: Job, *, dry_run: bool = False, infeed_correction_mm: float = 0.0, sensor: Any = None
) -> list[Problem]:
    """Everything a job (with these run options) asks of its machine that the machine
    cannot do; empty when it can run (see the module docstring)."""
    out = _option_problems(job, infeed_correction_mm, sensor)
    if out:
        return out
    plan = JobPlan.of(job, dry_run=dry_run, infeed_correction_mm=infeed_correction_mm)
    out = _blank_problems(job, plan) + _shift_problems(job, plan)
    if out:  # the travel below is not meaningful for such a job
        return out
    return _speed_problems(job, plan) + _time_problems(job, plan) + _travel_problems(job, plan)
