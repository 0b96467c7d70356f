"""What a run record says: sync-error statistics, the summary table, the plots.

Used by ``hobsync run`` (after the run, from the record it wrote), ``hobsync replay`` and
the service.  Everything is computed from the record's arrays and meta alone
(:mod:`hobsync.controller.record.format`), so a summary of a replayed record equals the one
printed when it was made.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .format import COUPLING_STATES, PHASE_CODES, run_outcome


def summarize(values_um: Any, r_p_mm: float | None = None) -> dict[str, float]:
    """RMS, p99 and max of ``|e|`` in µm (and arcsec when ``r_p_mm`` is given)."""
    a = np.abs(np.asarray(values_um, dtype=float))
    if a.size == 0:
        out = {"n": 0, "rms_um": 0.0, "p99_um": 0.0, "max_um": 0.0}
    else:
        out = {
            "n": int(a.size),
            "rms_um": float(np.sqrt(np.mean(a**2))),
            "p99_um": float(np.percentile(a, 99)),
            "max_um": float(a.max()),
        }
    if r_p_mm:
        k = 1e-3 / r_p_mm * 180.0 / math.pi * 3600.0
        for key in ("rms", "p99", "max"):
            out[f"{key}_arcsec"] = out[f"{key}_um"] * k
    return out


def summarize_record(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> dict[str, Any]:
    """Sync-error figures of a record: steady cutting (axial pass, engaged, not stopping)
    and every coupled cycle; µm at the pitch circle and arcsec of the table."""
    e = arrays["sync_error_um"]
    engaged = arrays.get("coupling", np.zeros_like(e)) == COUPLING_STATES.index("engaged")
    stopping = arrays.get("stopping", np.zeros_like(e)) > 0
    cutting = (arrays.get("phase", np.zeros_like(e)) == PHASE_CODES["cut"]) & engaged & ~stopping
    coupled = arrays.get("coupling", np.zeros_like(e)) != COUPLING_STATES.index("disengaged")
    r_p = _pitch_radius_mm(meta)
    t = arrays["t_s"]
    return {
        "time_s": float(t[-1] - t[0]) if t.size else 0.0,
        "cycles": int(t.size),
        "cutting": summarize(e[cutting], r_p),
        "coupled": summarize(e[coupled], r_p),
        "stop": summarize(e[stopping & coupled], r_p),
    }


def _pitch_radius_mm(meta: dict[str, Any]) -> float | None:
    """The reference radius of the record's gear, or None when its meta does not give a
    positive finite one (the summary then has no arcsec)."""
    gear = meta.get("gear", {})
    values = [gear.get(k, 0) for k in ("normal_module_mm", "teeth", "helix_angle_deg")]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        return None
    m_n, z, beta_deg = values
    cos_b = math.cos(math.radians(beta_deg))
    r_p = m_n * z / 2 / cos_b if cos_b > 0 else math.inf
    return r_p if math.isfinite(r_p) and r_p > 0 else None


OUTCOME_TEXT = {
    "completed": "completed",
    "unknown": "unknown: the record has no result (recovered from a run killed before it closed it)",
}


def summary_text(
    arrays: dict[str, np.ndarray], meta: dict[str, Any], events: list[dict[str, Any]], *, title: str
) -> Any:
    from rich.table import Table

    s = summarize_record(arrays, meta)
    t = Table(title=f"hobsync run: {title}")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_row(
        "time (wall clock)" if meta.get("realtime") else "time (simulated clock)",
        f"{s['time_s']:.3f} s, {s['cycles']} cycles of {meta.get('cycle_s', 0) * 1e3:g} ms",
    )
    for key, label in (
        ("cutting", "steady cutting"),
        ("coupled", "all coupled cycles"),
        ("stop", "during the stop"),
    ):
        d = s[key]
        if d["n"]:
            t.add_row(
                f"sync error, {label}: RMS / p99 / max",
                f"{d['rms_um']:.3f} / {d['p99_um']:.3f} / {d['max_um']:.3f} µm  "
                f"({d.get('rms_arcsec', 0):.2f} / {d.get('p99_arcsec', 0):.2f} / "
                f'{d.get("max_arcsec", 0):.2f}")',
            )
    faults = [e for e in events if e.get("kind") in ("alarm", "fault", "error")]
    stops = [e for e in events if e.get("kind") == "stop"]
    result = meta.get("result") if isinstance(meta.get("result"), dict) else {}
    outcome = run_outcome(meta)
    t.add_row("result", OUTCOME_TEXT.get(outcome, f"stopped: {result.get('stop_reason')}"))
    if meta.get("dry_run"):
        t.add_row("dry run", _dry_run_line(arrays, meta))
    if meta.get("infeed_correction_mm"):
        span = meta.get("measured_span_mm")
        t.add_row(
            "measure-and-correct: last cut's X",
            f"{meta['infeed_correction_mm']:+.4f} mm" + (f" (measured span {span:g} mm)" if span else ""),
        )
    if result.get("homed"):
        t.add_row("homed by the drives", ", ".join(result["homed"]))
    if result.get("phase_measured_deg") is not None:
        t.add_row("tooth-gap phase measured (sensor)", f"{result['phase_measured_deg']:.6f} deg")
    if result.get("phase_deg") is not None:
        t.add_row("tooth-gap phase obtained (job.phase_deg)", f"{result['phase_deg']:.6f} deg")
    t.add_row("faults / alarms", str(len(faults)) if faults else "none")
    for e in faults[:10]:
        at = "?" if e.get("t_s") is None else f"{e['t_s']:.3f}"
        t.add_row(f"  t = {at} s {e.get('axis', '') or ''}", str(e.get("message", ""))[:100])
    for e in stops[-2:]:
        t.add_row("  stop", str(e.get("message", ""))[:100])
    return t


#: the plot's panels: (y label, unit, [(column, scale to the unit, label)], symlog threshold).
#: Speeds use a symmetric-log axis (linear within the threshold), so a table at 30 rpm or a
#: feed of 60 mm/min stays readable under a hob at 900 rpm or a rapid at 3000 mm/min.  The
#: hob's position is left out (its angle grows by its speed: the rpm panel says it).
PLOT_PANELS: tuple[tuple[str, str, tuple[tuple[str, float, str], ...], float | None], ...] = (
    ("position", "deg", (("act_C", 1.0, "C"), ("act_A", 1.0, "A")), None),
    ("position", "mm", (("act_X", 1.0, "X"), ("act_Y", 1.0, "Y"), ("act_Z", 1.0, "Z")), None),
    ("speed", "rpm", (("vel_B", 1 / 6.0, "B"), ("vel_C", 1 / 6.0, "C")), 1.0),
    ("feed", "mm/min", (("vel_X", 60.0, "X"), ("vel_Y", 60.0, "Y"), ("vel_Z", 60.0, "Z")), 1.0),
)


def sync_windows_um(meta: dict[str, Any] | None) -> dict[str, float]:
    """The machine's fine and coarse sync windows from a record's meta (``machine.monitor``),
    µm at the pitch circle; only those the meta gives."""
    mon = ((meta or {}).get("machine") or {}).get("monitor") or {}
    out = {}
    for name in ("fine", "coarse"):
        v = mon.get(f"sync_{name}_um") if isinstance(mon, dict) else None
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
            out[name] = float(v)
    return out


def cut_spans(arrays: dict[str, np.ndarray]) -> list[tuple[float, float]]:
    """(start, end) times of each run of rows in phase ``cut`` (the record's ``phase`` column)."""
    t = arrays["t_s"]
    phase = arrays.get("phase")
    if phase is None or not t.size:
        return []
    cutting = np.concatenate(([False], phase == PHASE_CODES["cut"], [False]))
    edges = np.flatnonzero(np.diff(cutting.astype(np.int8)))
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def plot_figure(arrays: dict[str, np.ndarray], *, title: str, meta: dict[str, Any] | None = None) -> Any:
    """The run plot as a matplotlib Figure: axis positions (deg, mm) and speeds (rpm, mm/min)
    on panels of their own, then the sync error with the machine's fine and coarse windows
    (from ``meta``, when it gives them); the cuts shaded on every panel."""
    from matplotlib.figure import Figure

    t = arrays["t_s"]
    fig = Figure(figsize=(10, 11))
    axes = fig.subplots(len(PLOT_PANELS) + 1, 1, sharex=True)
    spans = cut_spans(arrays)
    for ax, (what, unit, traces, symlog) in zip(axes, PLOT_PANELS, strict=False):
        for column, scale, label in traces:
            if column in arrays and np.isfinite(arrays[column]).any():
                ax.plot(t, arrays[column] * scale, lw=0.8, label=label)
        ax.set_ylabel(f"{what}, {unit}")
        if symlog is not None:
            ax.set_yscale("symlog", linthresh=symlog)
        if ax.lines:
            ax.legend(loc="upper right", fontsize=8)
    err = axes[-1]
    err.plot(t, arrays["sync_error_um"], lw=0.8, color="black", label="sync error")
    for (name, value), color in zip(sync_windows_um(meta).items(), ("tab:green", "tab:red"), strict=False):
        err.axhline(value, color=color, ls="--", lw=0.8, label=f"{name} window ±{value:g} µm")
        err.axhline(-value, color=color, ls="--", lw=0.8, label=f"_{name} window")
    err.set_ylabel("sync error at pitch circle, µm")
    err.set_xlabel("t, s")
    err.legend(loc="upper right", fontsize=8)
    for ax in axes:
        for t0, t1 in spans:
            ax.axvspan(t0, t1, color="tab:orange", alpha=0.15, lw=0, label="_cut")
        ax.grid(True)
    axes[0].set_title(title + ("; shaded: cuts" if spans else ""))
    fig.tight_layout()
    return fig


def plot(arrays: dict[str, np.ndarray], path: str, *, title: str, meta: dict[str, Any] | None = None) -> None:
    """Write :func:`plot_figure` to ``path`` (PNG, 100 dpi)."""
    fig = plot_figure(arrays, title=title, meta=meta)
    fig.savefig(path, dpi=100)


def _dry_run_line(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> str:
    """What the record says of a dry run's X: its closest approach to the blank, from the
    recorded actual positions (not a claim)."""
    x = arrays.get("act_X")
    touch = meta.get("x_touch_mm")
    known = x[np.isfinite(x)] if x is not None else np.zeros(0)
    if not isinstance(touch, int | float) or not known.size:
        return "yes (the record does not say how near X came to the blank)"
    gap = float(known.min()) - float(touch)
    if gap >= 0:
        return f"yes: X stayed {gap:.3f} mm clear of the blank's tip, nothing was cut"
    return f"yes, but X came {-gap:.3f} mm inside the blank's tip: the hob touched the blank"
