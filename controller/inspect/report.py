"""The printed inspection report and the gear-measuring-machine style charts (``--plot``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import iso1328

if TYPE_CHECKING:
    from . import Inspection

#: teeth drawn in the profile and helix charts (evenly spaced round the gear)
CHART_TEETH = 4

ROWS = (
    ("f_pt", "single pitch f_pt"),
    ("F_p", "cumulative pitch F_p"),
    ("F_a", "total profile F_alpha"),
    ("f_Ha", "profile slope f_H_alpha"),
    ("f_fa", "profile form f_f_alpha"),
    ("F_b", "total helix F_beta"),
    ("f_Hb", "helix slope f_H_beta"),
    ("f_fb", "helix form f_f_beta"),
)


def _mm(v: float | None, nd: int = 4) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def summary_lines(ins: Inspection) -> list[str]:
    """A few plain lines: what ``hobsync run`` prints at the end of a job."""
    s = ins.measurement.summary()
    w = s["worst"]
    lead = "spur" if s["lead_mm"] is None else f"{s['hand']} hand, beta {abs(s['helix_angle_deg']):.4f} deg"
    return [
        f"cut gear: {s['teeth']} teeth, {lead}, s_n {s['thickness_mm']['mean']:.4f} mm, "
        f"W_{s['span_teeth']} {s['span_mm']['mean']:.4f} mm",
        f"f_pt {w['f_pt']:.2f}  F_p {w['F_p']:.2f}  F_alpha {w['F_a']:.2f}  F_beta {w['F_b']:.2f} um  "
        f"-> ISO 1328-1:2013 class {_class_text(ins.overall_class)} (kinematic: a perfect hob's motion)",
    ]


def model_line(ins: Inspection) -> str:
    """The one line that says what the class is graded from and what is not modelled."""
    from . import MODEL

    return f"class is {MODEL['kind']}: graded from {MODEL['graded_from']}; not modelled: " + "; ".join(
        MODEL["not_modelled"]
    )


def _class_text(a: int) -> str:
    return f"> {iso1328.CLASS_MAX}" if a > iso1328.CLASS_MAX else str(a)


def print_report(ins: Inspection, console: Any | None = None) -> None:
    """The full report on a rich console."""
    from rich.console import Console
    from rich.table import Table

    con = console or Console(highlight=False)
    m = ins.measurement
    s = m.summary()
    n = m.nominal
    t = Table(title=f"Inspection of {ins.source}")
    t.add_column("quantity")
    t.add_column("cut gear", justify="right")
    t.add_column("nominal", justify="right")
    lead = "-" if s["lead_mm"] is None else f"{s['lead_mm']:.3f}"
    th = s["thickness_mm"]
    sp = s["span_mm"]
    rows = [
        ("number of teeth", f"{s['teeth']} ({s['teeth_exact']:.6f})", str(n["teeth"])),
        ("helix hand", s["hand"], n["hand"]),
        ("helix angle at d, deg", f"{s['helix_angle_deg']:+.4f}", f"{n['helix_angle_deg']:+.4f}"),
        ("lead, mm", lead, _mm(n["lead_mm"], 3)),
        (
            "normal tooth thickness at d, mm",
            f"{th['mean']:.4f} [{th['min']:.4f} .. {th['max']:.4f}]",
            f"{n['thickness_mm']:.4f}",
        ),
        (
            f"span W_{s['span_teeth']}, mm",
            f"{sp['mean']:.4f} [{sp['min']:.4f} .. {sp['max']:.4f}]",
            f"{n['span_mm']:.4f}",
        ),
        ("root diameter, mm", f"{s['root_diameter_mm']:.4f}", f"{n['root_diameter_mm']:.4f}"),
        ("runout F_r (ball) at mid-face, incl. feed marks, um", f"{s['runout_um']:.2f}", "-"),
        (
            "tooth phase vs commanded motion, um at d",
            "-" if s["phase_vs_command_um"] is None else f"{s['phase_vs_command_um']:+.3f}",
            "0",
        ),
    ]
    for r in rows:
        t.add_row(*r)
    con.print(t)
    if any(v <= 0 for v in m.thickness_mm):
        con.print("[bold red]teeth are cut away: the flanks of neighbouring spaces cross[/]")
    d = Table(title="Flank deviations, um (worst tooth) and ISO 1328-1:2013 classes")
    for col in ("deviation", "right", "left", "class", "tolerance at class"):
        d.add_column(col, justify="right" if col != "deviation" else "left")
    a = min(ins.overall_class, iso1328.CLASS_MAX)
    for key, label in ROWS:
        tol = ins.tolerances_um[iso1328.TOLERANCE_OF[key]]
        d.add_row(
            label,
            f"{s['flanks']['right'][key]:+.2f}"
            if key.startswith("f_H")
            else f"{s['flanks']['right'][key]:.2f}",
            f"{s['flanks']['left'][key]:+.2f}"
            if key.startswith("f_H")
            else f"{s['flanks']['left'][key]:.2f}",
            _class_text(ins.classes[key]),
            f"{tol:.2f}",
        )
    d.add_row(
        "runout F_r",
        f"{s['runout_um']:.2f}",
        "",
        _class_text(ins.classes["F_r"]),
        f"{ins.tolerances_um['F_rT']:.2f}",
    )
    con.print(d)
    con.print(
        f"ISO 1328-1:2013 flank tolerance class (f_pt, F_p, F_alpha, F_beta): "
        f"[bold]{_class_text(ins.overall_class)}[/]  (tolerances shown for class {a})"
    )
    con.print(f"rounding: {iso1328.ROUNDING_RULE}")
    con.print(model_line(ins), soft_wrap=True)
    for note in ins.iso_range_notes:
        con.print(f"note: outside ISO 1328-1:2013's range of application: {note}")
    _print_sections(con, ins)
    _print_settings(con, ins)


def _print_settings(con: Any, ins: Inspection) -> None:
    """Where and how finely the gear was measured, and what it took."""
    m = ins.measurement
    st, ac = m.settings, m.accounting
    con.print(
        f"measured on {ac['rings']} rings: {st['profile_points']} profile points over d = "
        f"{st['profile_range_diameter_mm'][0]:.3f}..{st['profile_range_diameter_mm'][1]:.3f} mm at mid-face, "
        f"{st['helix_points']} helix points over z = "
        f"{st['helix_range_z_mm'][0]:.2f}..{st['helix_range_z_mm'][1]:.2f} mm"
        + (
            ""
            if st["helix_points_per_feed_mark"] is None
            else f" ({st['helix_points_per_feed_mark']:.1f} per feed mark; {st['helix_points_rule']})"
        )
        + f", {len(st['face_sections_z_mm'])} face sections; "
        f"{ac['passages']} thread passages, {ac['flank_crossings']} flank crossings, {ac['seconds']:.1f} s"
    )


def _print_sections(con: Any, ins: Inspection) -> None:
    """Pitch and runout per face section, the feed-mark depth, C_beta and twist."""
    from rich.table import Table

    m = ins.measurement
    fs, fm, mods = m.face_sections, m.feed_marks, m.modifications
    t = Table(title="Pitch and runout at the face sections, um")
    for col in ("z, mm", "f_pt", "F_p", "F_r"):
        t.add_column(col, justify="right")
    for r in fs["sections"]:
        t.add_row(f"{r['z_mm']:.3f}", f"{r['f_pt_um']:.2f}", f"{r['F_p_um']:.2f}", f"{r['F_r_um']:.2f}")
    w = fs["worst"]
    t.add_row("worst", f"{w['f_pt_um']:.2f}", f"{w['F_p_um']:.2f}", f"{w['F_r_um']:.2f}")
    con.print(t)
    con.print(f"note: {fs['note']}", soft_wrap=True)
    con.print(
        f"feed-mark depth at {fm['feed_mm_per_rev']:.3f} mm/rev: theory {fm['theory_um']:.2f} um "
        f"({fm['formula']}, rho = {fm['hob_radius_at_reference_circle_mm']:.3f} mm), "
        + (
            "not measurable (fewer than 2 helix points per mark or fewer than 2 marks)"
            if fm["measured_um"] is None
            else f"measured {fm['measured_um']:.2f} um ({fm['measured_as']})"
        ),
        soft_wrap=True,
    )
    if not mods.get("measured"):
        con.print(f"C_beta, twist: {mods['why_not']}", soft_wrap=True)
        return
    parts = [
        f"C_beta {f} {v['mean']:+.2f} um [{v['min']:+.2f} .. {v['max']:+.2f}]"
        for f, v in mods["C_beta_um"].items()
    ]
    parts += [
        f"twist S_alpha {f} {v['mean']:+.2f} um [{v['min']:+.2f} .. {v['max']:+.2f}]"
        for f, v in mods.get("S_alpha_um", {}).items()
    ]
    con.print("; ".join(parts), soft_wrap=True)


def plot(ins: Inspection, path: str | Path) -> Path:
    """Profile and helix charts of a few teeth on both flanks, and pitch bars (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = ins.measurement
    n = m.teeth
    teeth = sorted({round(i * n / CHART_TEETH) % n for i in range(CHART_TEETH)})
    fig = plt.figure(figsize=(13, 9))
    grid = fig.add_gridspec(3, 2 * len(teeth), height_ratios=[1.2, 1.2, 1.0])
    scale = max(
        2.0,
        float(np.max(np.abs(np.r_[[m.flanks[f].profile_um[teeth].ravel() for f in ("left", "right")]])))
        * 1.2,
        float(np.max(np.abs(np.r_[[m.flanks[f].helix_um[teeth].ravel() for f in ("left", "right")]]))) * 1.2,
    )
    for col, (flank, tooth) in enumerate((f, t) for t in teeth for f in ("left", "right")):
        fd = m.flanks[flank]
        ax = fig.add_subplot(grid[0, col])
        ax.plot(fd.profile_um[tooth] - fd.profile_um[tooth].mean(), m.roll_mm, lw=1.2)
        ax.axvline(0.0, color="0.6", lw=0.6)
        ax.set_xlim(-scale, scale)
        ax.set_title(f"tooth {tooth + 1} {flank}\nF_a {fd.F_a[tooth]:.2f}", fontsize=8)
        ax.tick_params(labelsize=7)
        if col == 0:
            ax.set_ylabel("profile: roll length, mm")
        ax2 = fig.add_subplot(grid[1, col])
        ax2.plot(fd.helix_um[tooth] - fd.helix_um[tooth].mean(), m.helix_z_mm, lw=1.2, color="tab:green")
        ax2.axvline(0.0, color="0.6", lw=0.6)
        ax2.set_xlim(-scale, scale)
        ax2.set_title(f"F_b {fd.F_b[tooth]:.2f}", fontsize=8)
        ax2.tick_params(labelsize=7)
        ax2.set_xlabel("um (+ material)", fontsize=7)
        if col == 0:
            ax2.set_ylabel("helix: z, mm")
    ax3 = fig.add_subplot(grid[2, :])
    idx = np.arange(1, n + 1)
    width = 0.4
    for off, flank, color in ((-width / 2, "left", "tab:blue"), (width / 2, "right", "tab:orange")):
        fd = m.flanks[flank]
        ax3.bar(idx + off, fd.single_pitch_um, width, color=color, label=f"f_pi {flank}")
        ax3.plot(idx, fd.pitch_um, color=color, lw=1.0, marker=".", label=f"F_pi {flank} (cumulative)")
    ax3.axhline(0.0, color="0.5", lw=0.6)
    ax3.set_xlabel("tooth")
    ax3.set_ylabel("pitch deviation, um")
    ax3.legend(fontsize=7, ncol=4)
    s = m.summary()
    fig.suptitle(
        f"{ins.source}: {n} teeth, {s['hand']} {abs(s['helix_angle_deg']):.3f} deg; "
        f"ISO 1328-1:2013 class {_class_text(ins.overall_class)}"
        + ("" if math.isnan(s["runout_um"]) else f"; F_r {s['runout_um']:.2f} um"),
        fontsize=10,
    )
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
