"""Face sections, feed marks, crowning and twist of a measured gear (docs/inspection.md §4).

* **Face sections.** Pitch (f_pt, F_p) and runout F_r are measured at ``face_sections``
  transverse planes spread evenly over the helix evaluation range, not only at mid-face.
  At one plane the feed marks stand at a different depth on each tooth (their phase steps
  from tooth to tooth), so a single plane's F_r and f_pt include them.
* **Feed-mark depth** (theory, derived in docs/inspection.md §4).  Between two passes of
  the hob over a tooth space (one table turn apart, axial feed ``f``) the hob's surface
  recedes from the envelope by ``w^2 / (2 rho)`` at a distance ``w`` across its axis,
  ``rho`` being the hob radius that cuts the gear's reference circle (X at depth less the
  reference radius).  The two passes lie ``f cos A`` apart across the hob axis, so
  halfway the scallop is ``f^2 cos^2 A / (8 rho)`` deep radially and, along the transverse
  base tangent (how the helix chart measures), ``f^2 cos^2 A sin(alpha_t) / (8 rho)``.
  For a spur gear (A = the hob's lead angle, nearly 0) that is ``f^2 sin(alpha_n) / (4 d_0)``
  with the hob's reference diameter d_0.  The measured depth: each helix trace less its
  running mean over one mark, cut into windows one mark long; the 90th percentile of their ranges.
* **Crowning C_beta** (ISO 21771 / ISO/TR 10064-1 wording: the height of the arc of the
  helix trace over its chord across L_beta): the least-squares parabola ``a + b z + c z^2``
  through each helix trace; ``C_beta = -c (L_beta / 2)^2``, positive when the ends carry
  less material.
* **Profile twist S_alpha** (ISO 21771: flank twist as the change of the profile slope
  across the face): ``f_H_alpha`` at the top section less ``f_H_alpha`` at the bottom
  section, per tooth and flank, the profile measured at both end sections.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hobsync.controller.kinematics.helicoid import Gear, inv, inv_inverse

TWO_PI = 2.0 * math.pi


def pitch_deviations(theta: np.ndarray, rp: float, teeth: int) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative, single) pitch deviations of one flank's angles on a circle of radius
    ``rp``, um: arcs against the ideal spacing, the cumulative ones of mean 0."""
    ideal = np.arange(teeth) * TWO_PI / teeth
    d = rp * (theta - ideal) * 1000.0
    d = d - d.mean()
    return d, d - np.roll(d, 1)


def ball_runout_um(gear: Gear, teeth: int, th0r: np.ndarray, th0l: np.ndarray) -> tuple[float, float]:
    """(F_r, ball radius / r_b): the range of the radial position of a ball placed in
    every tooth space, from the flanks' base angles (right ``theta0 + inv``, left
    ``theta0 - inv``); the ball's centre lies on the reference circle of the nominal gear."""
    rp, rb = gear.pitch_radius_mm, gear.base_radius_mm
    at = gear.transverse_pressure_angle_rad
    tau_b = gear.normal_tooth_thickness_mm / math.cos(gear.beta_rad) / rp + 2.0 * inv(at)
    ball = (TWO_PI / teeth - tau_b) / 2.0 + inv(at)
    eta = (np.roll(th0r, -1) + TWO_PI * (np.arange(teeth) == teeth - 1) - th0l) / 2.0
    centre = np.array([rb / math.cos(inv_inverse(max(ball - e, 0.0))) for e in eta])
    return float(np.ptp(centre) * 1000.0), ball


def section_table(
    gear: Gear, teeth: int, zs: np.ndarray, right: np.ndarray, left: np.ndarray
) -> dict[str, Any]:
    """Pitch and runout at each face section (``right``/``left``: (sections, teeth)
    flank angles on the reference circle)."""
    rp = gear.pitch_radius_mm
    inv_t = inv(gear.transverse_pressure_angle_rad)
    rows = []
    for j, z in enumerate(zs):
        fpt, fp = 0.0, 0.0
        for th in (right[j], left[j]):
            cum, single = pitch_deviations(th, rp, teeth)
            fpt, fp = max(fpt, float(np.max(np.abs(single)))), max(fp, float(np.ptp(cum)))
        fr, _ = ball_runout_um(gear, teeth, right[j] - inv_t, left[j] + inv_t)
        rows.append({"z_mm": float(z), "f_pt_um": fpt, "F_p_um": fp, "F_r_um": fr})
    worst = {k: max(r[k] for r in rows) for k in ("f_pt_um", "F_p_um", "F_r_um")}
    return {
        "sections": rows,
        "worst": worst,
        "note": "F_r and f_pt at any one plane include the feed marks: their depth at that plane "
        "differs from tooth to tooth",
    }


def _parabola(zs: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares parabola through each row of ``e`` over ``zs``: (curvature c, residuals)."""
    u = zs - zs.mean()
    basis = np.vstack([np.ones_like(u), u, u * u]).T
    coef, *_ = np.linalg.lstsq(basis, e.T, rcond=None)
    return coef[2], e - (basis @ coef).T


def _undulation_um(zs: np.ndarray, feed_mm: float, helix: list[np.ndarray]) -> float:
    """The measured feed-mark depth: each helix trace less its running mean over one feed
    mark (which removes any slope or crowning and keeps the marks), cut into windows one
    mark long; the 90th percentile of the windows' ranges over all traces (the samples
    fall at a different phase of the marks on each tooth, so some catch the ridges)."""
    step = float(zs[1] - zs[0])
    k = round(feed_mm / step) if feed_mm > 0 else 0
    if k < 2 or 2 * k + 1 > len(zs):
        return float("nan")  # fewer than 2 points per mark or less than two marks: not measurable
    kernel = np.full(k, 1.0 / k)
    ranges = []
    for e in helix:
        trend = np.array([np.convolve(row, kernel, mode="valid") for row in e])  # (teeth, n - k + 1)
        res = e[:, k // 2 : k // 2 + trend.shape[1]] - trend
        for i0 in range(0, res.shape[1] - k, k):
            ranges.append(np.ptp(res[:, i0 : i0 + k + 1], axis=1))
    return float(np.percentile(np.concatenate(ranges), 90.0))


def feed_marks(
    gear: Gear,
    feed_mm: float,
    swivel_rad: float,
    hob_radius_mm: float,
    helix: list[np.ndarray],
    zs: np.ndarray,
) -> dict[str, Any]:
    """Theoretical and measured feed-mark depth, um (see the module docstring)."""
    at = gear.transverse_pressure_angle_rad
    radial = feed_mm**2 * math.cos(swivel_rad) ** 2 / (8.0 * hob_radius_mm) * 1000.0
    measured = _undulation_um(zs, feed_mm, helix)
    return {
        "feed_mm_per_rev": feed_mm,
        "hob_radius_at_reference_circle_mm": hob_radius_mm,
        "theory_um": radial * math.sin(at),
        "theory_radial_um": radial,
        "measured_um": None if math.isnan(measured) else measured,  # None: under 2 points per mark
        "formula": "f^2 cos^2(A) sin(alpha_t) / (8 rho), along the transverse base tangent; "
        "rho = hob radius at the gear's reference circle",
        "measured_as": "range over one feed mark of the helix trace less its running mean over one mark "
        "(90th percentile over marks, teeth and flanks)",
    }


def crowning_um(zs: np.ndarray, e: np.ndarray) -> np.ndarray:
    """C_beta of each helix trace (rows of ``e``): arc height of its parabola over L_beta."""
    c, _ = _parabola(zs, e)
    out: np.ndarray = -c * ((zs[-1] - zs[0]) / 2.0) ** 2
    return out


def modification_table(
    modified: dict[str, float],
    zs: np.ndarray,
    helix: dict[str, np.ndarray],
    twist: dict[str, np.ndarray] | None,
    twist_zs: tuple[float, float] | None,
) -> dict[str, Any]:
    """C_beta and profile twist S_alpha per flank (mean, min, max over the teeth), or why not."""
    if not modified:
        return {
            "measured": False,
            "why_not": "no crowning, taper or diagonal shift in the job: C_beta and twist not evaluated",
        }

    def stats(a: np.ndarray) -> dict[str, float]:
        return {"mean": float(np.mean(a)), "min": float(np.min(a)), "max": float(np.max(a))}

    out: dict[str, Any] = {"measured": True, "job": dict(modified)}
    out["C_beta_um"] = {f: stats(crowning_um(zs, e)) for f, e in helix.items()}
    if twist is not None and twist_zs is not None:
        out["S_alpha_um"] = {f: stats(v) for f, v in twist.items()}
        out["twist_sections_z_mm"] = list(twist_zs)
    out["definitions"] = {
        "C_beta": "height of the least-squares parabola of the helix trace over its chord across L_beta "
        "(+ = less material at the ends)",
        "S_alpha": "profile twist: f_H_alpha at the top section less f_H_alpha at the bottom section",
    }
    return out
