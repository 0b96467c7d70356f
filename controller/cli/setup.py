"""``hobsync setup JOB`` or ``hobsync setup --gear G --hob H [--json]``: the setup sheet
(:mod:`hobsync.controller.kinematics.setup_sheet`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hobsync.controller.errors import UsageError

from .common import EXIT_BAD_INPUT, EXIT_OK, console, job_title


def register(sub: Any) -> None:
    s = sub.add_parser("setup", help="print the setup sheet of a job or a gear/hob pair")
    s.add_argument("job", nargs="?", help="job profile (path or built-in name)")
    s.add_argument("--gear", help="gear profile (path or built-in name)")
    s.add_argument("--hob", help="hob profile (path or built-in name)")
    s.add_argument("--method", choices=("climb", "conventional"), default="climb")
    s.add_argument("--feed", choices=("down", "up"), default="down")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("--strict", action="store_true", help="warnings (undercut, no hunting tooth, ...) exit 2")
    shop = s.add_argument_group("the shop's values for the Sec. 5 rows (else examples, marked so)")
    shop.add_argument("--span-measured", type=float, metavar="MM", help="a measured span W_k: the infeed")
    shop.add_argument("--center-distance-change", type=float, metavar="MM", help="dD: the backlash")
    shop.add_argument("--shaft-angle-error", type=float, metavar="DEG", help="a swivel set wrong by this")
    shop.add_argument("--resharpened-od", type=float, metavar="MM", help="the hob's outside diameter now")
    s.set_defaults(handler=cmd_setup)


def cmd_setup(args: argparse.Namespace) -> int:
    from hobsync.controller.config.profiles import load_gear, load_hob, load_job, resolve_path
    from hobsync.controller.kinematics.hobbing import FeedDirection, Method, hobbing_relation
    from hobsync.controller.kinematics.setup_sheet import setup_sheet

    if args.job:
        job = load_job(resolve_path(args.job, "jobs"))
        gear, hob, method, feed = job.gear, job.hob, job.method, job.feed_direction
        title = job_title(job)
    else:
        if not (args.gear and args.hob):
            raise UsageError("give JOB.toml, or both --gear and --hob")
        gear = load_gear(resolve_path(args.gear, "gears"))
        hob = load_hob(resolve_path(args.hob, "hobs"))
        hobbing_relation(gear, hob)  # KinematicsError -> exit 2 with both numbers
        method, feed = Method(args.method), FeedDirection(args.feed)
        title = f"{args.gear} + {args.hob}"
    from hobsync.controller.kinematics.checks import pair_warnings

    sheet = setup_sheet(gear, hob, method=method, feed=feed, shop=_shop_inputs(args, hob))
    warnings = pair_warnings(gear, hob)
    if args.job:  # the process data of the job on its machine
        from hobsync.controller.config.plan import JobPlan

        plan = JobPlan.of(job)
        sheet.update(plan.cutting_data())
        warnings = plan.warnings()
        sheet["drawing_target"] = _target_rows(job, plan, args.span_measured)
    sheet["warnings"] = [w.to_json() for w in warnings]
    if args.json:
        print(json.dumps(sheet, indent=2))
    else:
        _print_sheet(title, sheet)
        if "cuts" in sheet:
            _print_cutting(sheet)
        if sheet.get("drawing_target"):
            _print_target(sheet["drawing_target"])
        print_warnings(warnings)
    return EXIT_BAD_INPUT if args.strict and warnings else EXIT_OK


def _shop_inputs(args: argparse.Namespace, hob: Any) -> Any:
    """The shop's values, checked (UsageError: exit 2, naming the option)."""
    import math

    from hobsync.controller.kinematics.setup_sheet import ShopInputs

    od_lo_mm = hob.pitch_diameter_mm - 2 * hob.normal_module_mm
    checks = (
        ("--span-measured", args.span_measured, lambda v: v > 0, "must be > 0 mm"),
        (
            "--center-distance-change",
            args.center_distance_change,
            lambda v: abs(v) <= 5,
            "must be in [-5, 5] mm",
        ),
        ("--shaft-angle-error", args.shaft_angle_error, lambda v: abs(v) <= 10, "must be in [-10, 10] deg"),
        (
            "--resharpened-od",
            args.resharpened_od,
            lambda v: od_lo_mm < v <= hob.outside_diameter_mm,
            f"must be in ({od_lo_mm:g}, {hob.outside_diameter_mm:g}] mm (below the hob's outside diameter, "
            "above its root)",
        ),
    )
    for option, value, ok, rule in checks:
        if value is not None and not (math.isfinite(value) and ok(value)):
            raise UsageError(f"{option} {value:g}: {rule}")
    return ShopInputs(
        args.center_distance_change, args.span_measured, args.shaft_angle_error, args.resharpened_od
    )


def _target_rows(job: Any, plan: Any, span_measured: float | None) -> dict[str, Any] | None:
    """The drawing's target and the last cut's depth from it (docs/shop.md "Drawing targets");
    with ``--span-measured`` and a span target, the correction against the target."""
    from hobsync.controller.config.plan import drawing_target

    target = drawing_target(job)
    if target is None:
        return None
    last = len(job.cuts) - 1
    out = {
        **target.to_json(job.gear),
        "job_depth_mm": job.cuts[last].depth_mm,
        "last_cut_depth_mm": plan.depth_mm(last),
        "last_cut_x_mm": plan.x_depth(last),
    }
    if span_measured is not None and target.kind == "span":
        out["span_measured_mm"] = span_measured
        out["span_measured_dx_mm"] = target.infeed_mm(job.gear, span_measured)
    return out


def _print_target(t: dict[str, Any]) -> None:
    from rich.table import Table

    balls = t["ball_diameter_mm"]
    name = f"span W_{t['span_teeth']}" if t["kind"] == "span" else f"M_dK over balls of {balls} mm"
    tab = Table(title=f"Drawing target: {name}")
    tab.add_column("quantity")
    tab.add_column("value", justify="right")
    tab.add_column("how")
    rows = [
        ("drawing, mm", f"{t['nominal_mm']:.4f} {t['upper_mm']:+.4f}/{t['lower_mm']:+.4f}", "upper/lower"),
        ("aimed at, mm", f"{t['aim_mm']:.4f}", "middle of the tolerance"),
        ("zero-backlash, mm", f"{t['zero_backlash_mm']:.4f}", "design thickness"),
        ("last cut's X change, mm", f"{t['dx_mm']:+.4f}", "- = deeper"),
        ("last cut's depth, mm", f"{t['last_cut_depth_mm']:.4f}", f"job {t['job_depth_mm']:g} + target"),
        ("last cut's X at depth, mm", f"{t['last_cut_x_mm']:.4f}", ""),
    ]
    if "span_measured_dx_mm" in t:
        rows.append(
            (
                f"measured {t['span_measured_mm']:.4f} mm: X change",
                f"{t['span_measured_dx_mm']:+.4f}",
                "vs the aim (as run --span-measured)",
            )
        )
    for r in rows:
        tab.add_row(*r)
    console().print(tab)


def print_warnings(warnings: list[Any]) -> None:
    """The shop warnings, one line each (stderr: they are not the sheet)."""
    for w in warnings:
        print(f"warning: {w.key}: {w.message}", file=sys.stderr)


def _print_cutting(s: dict[str, Any]) -> None:
    """The cutting data, one column per cut, then the times (JobPlan.cutting_data)."""
    from rich.table import Table

    cuts = s["cuts"]
    t = Table(title="Cutting data (axial passes at 100 % overrides)")
    t.add_column("quantity")
    for i, c in enumerate(cuts):
        t.add_column(c["name"] or f"cut {i + 1}", justify="right")
    rows = [
        ("depth, mm", "depth_mm", 3),
        ("cutting speed v_c, m/min", "cutting_speed_m_per_min", 1),
        ("hob, rpm", "hob_rpm", 1),
        ("table, rpm", "table_rpm", 4),
        ("feed, mm per table rev", "feed_mm_per_rev", 3),
        ("Z feed, mm/min", "feed_mm_per_min", 2),
        ("approach = overrun, mm", "approach_mm", 3),
        ("Z start, mm", "z_start_mm", 3),
        ("Z end, mm", "z_end_mm", 3),
        ("X at depth, mm", "x_depth_mm", 3),
        ("cutting time, s", "time_s", 1),
    ]
    for label, key, nd in rows:
        t.add_row(label, *(f"{c[key]:.{nd}f}" for c in cuts))
    con = console()
    con.print(t)
    con.print(
        f"cutting time per part {s['time_per_part_s']:.1f} s; {s['parts']} part(s): "
        f"{s['time_total_s']:.1f} s (axial passes only: rapids, ramps and prompts come on top)"
    )


def _print_sheet(title: str, s: dict[str, Any]) -> None:
    from rich.table import Table

    def f(x: Any, nd: int = 4) -> str:
        if x is None:
            return "inf (spur)"
        if isinstance(x, float):
            return f"{x:.{nd}f}"
        return str(x)

    t = Table(title=f"Setup sheet: {title}", show_lines=False)
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_column("source")
    for r in [*_geometry_rows(s, f), *_shop_rows(s)]:
        t.add_row(*r)
    console().print(t)


def _geometry_rows(s: dict[str, Any], f: Any) -> list[tuple[str, str, str]]:
    g, h = s["gear"], s["hob"]
    return [
        ("table : hob ratio (exact)", s["ratio"]["exact"], "N'/N, sign per docs/sign-conventions.md"),
        (
            "(1.11) |omega'/omega| = N/N'",
            f"{abs(s['ratio']['eq_1_11']):.9f} = {s['ratio']['teeth_over_starts']:.9f}",
            "(1.11), (5.2); the sense is in the ratio's sign",
        ),
        (
            "normal base pitch gear / hob, mm",
            f"{s['normal_base_pitch_mm']:.6f} / {s['hob_normal_base_pitch_mm']:.6f}",
            "(5.3)",
        ),
        ("differential, rad per mm of Z", f"{s['differential_rad_per_mm']:.9f}", "(1.20) -1/C"),
        ("shift, rad per mm of Y", f"{s['shift_rad_per_mm']:.9f}", "(1.21) -K_B/C'"),
        ("shaft angle Sigma, deg", f(s["shaft_angle_deg"]), "(5.17)"),
        ("swivel angle A, deg", f(s["swivel_angle_deg"]), "machine A"),
        ("centre distance, mm", f(s["center_distance_mm"]), "(5.11) + x m_n"),
        ("contact case", f"{s['contact_case']} (Theorem {s['contact_theorem']})", "Table I"),
        ("contact ratio (gear/hob mesh)", f(s["contact_ratio"], 3), "(5.3)"),
        (
            "hob / table rotation",
            f"{s['hob_rotation']} / {s['table_rotation']}",
            f"{s['method']}, feed {s['feed_direction']}",
        ),
        ("gear pitch radius, mm", f(g["pitch_radius_mm"]), "(5.13)"),
        ("gear base radius, mm", f(g["base_radius_mm"]), "(1.3)"),
        ("gear lead, mm", f(g["lead_mm"], 3), "2 pi C"),
        ("gear transverse pressure angle, deg", f(g["transverse_pressure_angle_deg"]), "|phi1|"),
        (
            "gear base / pitch lead angle, deg",
            f"{g['base_lead_angle_deg']:.4f} / {g['pitch_lead_angle_deg']:.4f}",
            "(1.12), (5.15)",
        ),
        (f"span W_{g['span_teeth']}, mm", f(g["span_mm"]), "base tangent length"),
        (
            "hob lead, mm / lead angle, deg",
            f"{h['lead_mm']:.4f} / {h['lead_angle_deg']:.4f}",
            "asin(z0 m_n / d0)",
        ),
        (
            "hob base radius, mm / base lead angle, deg",
            f"{h['base_radius_mm']:.4f} / {h['base_lead_angle_deg']:.4f}",
            "(1.12)",
        ),
    ]


def _shop_rows(s: dict[str, Any]) -> list[tuple[str, str, str]]:
    sh = s["shop"]
    bl, sp, wr, rs = sh["backlash"], sh["infeed_from_span"], sh["wrong_shaft_angle"], sh["resharpened_hob"]

    def src(row: dict[str, Any], eq: str, option: str) -> str:
        return f"{eq}; example value ({option} gives yours)" if row["example"] else f"{eq}; your {option}"

    return [
        (
            f"backlash for dD = {bl['delta_center_distance_mm']:g} mm",
            f"{bl['normal_thickness_change_mm'] * 1000:.2f} um normal thickness",
            src(bl, "(5.28)", "--center-distance-change"),
        ),
        (
            f"infeed for W_{sp['span_teeth']} = {sp['span_measured_mm']:.4f} mm ({sp['span_error_mm']:+.4f})",
            f"{sp['infeed_correction_mm']:+.4f} mm X (- = deeper)",
            src(sp, "(5.28) on W_k", "--span-measured"),
        ),
        (
            f"Sigma wrong by {wr['shaft_angle_error_deg']:g} deg",
            f"{wr['normal_thickness_change_mm'] * 1000:.2f} um thickness",
            src(wr, "Sec. 5", "--shaft-angle-error"),
        ),
        (
            f"hob resharpened to d_a = {rs['new_outside_diameter_mm']:.2f} mm",
            f"lead angle {rs['lead_angle_deg']:.4f} deg, A = {rs['recommended_swivel_angle_deg']:.4f} deg, "
            f"D = {rs['recommended_center_distance_mm']:.4f} mm",
            src(rs, "ratio unchanged", "--resharpened-od"),
        ),
    ]
