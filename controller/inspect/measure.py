"""Measure the cut gear like a gear-measuring machine: teeth, helix, pitch, profile, helix
deviations, tooth thickness, span and runout, from the envelope of the recorded motion.

Where and how (see docs/inspection.md):

* **Rings.** The envelope (:mod:`.envelope`) is evaluated on rings: the reference circle
  at mid-face (pitch, thickness, runout), ``profile_points`` radii at mid-face spread
  evenly in roll length over the profile evaluation range (profile, span), and the
  reference circle at ``helix_points`` slices over the helix evaluation range (helix; by
  default at least ``helix_points_per_feed`` = 8 per feed mark), the reference circle at
  ``face_sections`` planes over that range (pitch and runout per section,
  :mod:`.sections`), and, with a flank modification in the job, the profile radii at the
  first and last section (twist).
* **Flanks.** Looking at the gear from its top face (``Z = face_z0 + b``, the face away
  from the table) with a tooth tip up, the *right* flank of a tooth is the one on the
  right: the tooth's lower-``theta`` side (``theta`` counter-clockwise about +Z).
* **Directions and signs.** Profile and helix deviations are measured along the base
  tangent in the transverse plane (``r_b`` times the angular deviation), the way a
  gear-measuring machine probes an involute; positive = more material (ISO 1328-1).
  Pitch deviations are arcs on the reference circle, counted in +``theta``.
* **Ranges.** Profile: the generated involute from the form circle (where the hob tip's
  straight flank ends) to the tip circle, less ``profile_margin`` of its roll length at
  each end.  Helix: the face width less ``min(5 % b, m_n)`` at each end (ISO 1328-1's L_b).
* **Design references.** The involute of the nominal base radius; the nominal lead.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hobsync.controller.kinematics.helicoid import Gear, Hob

from . import sections as sec
from .envelope import EnvelopeParams, HobModel, InspectionError, Passages, Trajectory, envelope_passages

TWO_PI = 2.0 * math.pi
#: a helix angle below this counts as spur, deg
SPUR_HELIX_DEG = 0.01
#: the number of teeth must come out this close to a whole number
TEETH_WHOLE_TOL = 0.01
#: a motion indexing more tooth spaces per table turn than this does not show a gear
MAX_TEETH = 10_000
#: an evaluation range (roll length, face) shorter than this cannot be measured, mm
MIN_RANGE_MM = 1e-6


@dataclass(frozen=True)
class InspectionParams:
    """How finely the gear is measured (each value is stated in the report)."""

    profile_points: int = 21  #: radii along the profile evaluation range (mid-face)
    helix_points: int | None = None  #: slices along the helix evaluation range; None: auto
    helix_points_per_feed: float = 8.0  #: auto: at least this many slices per feed mark (feed per rev)
    helix_points_min: int = 9
    helix_points_max: int = 321  #: auto: at most (the report says when this caps the resolution)
    face_sections: int = 5  #: transverse planes over the helix range for pitch and runout
    profile_margin: float = 0.05  #: fraction of the involute's roll length left out at each end
    compare_commanded: bool = True  #: also envelope the commanded motion (tooth phase)
    envelope: EnvelopeParams = field(default_factory=EnvelopeParams)


@dataclass
class FlankData:
    """Deviations of one flank side (``right`` or ``left``) of every tooth, um."""

    profile_um: np.ndarray  #: (teeth, profile_points) profile traces, material +
    helix_um: np.ndarray  #: (teeth, helix_points) helix traces, material +
    pitch_um: np.ndarray  #: (teeth,) cumulative pitch deviation of each flank (mean 0)
    single_pitch_um: np.ndarray  #: (teeth,) f_pi: from the previous tooth to this one
    F_a: np.ndarray  #: per tooth total profile deviation
    f_Ha: np.ndarray  #: per tooth profile slope deviation (+ = more material at the tip)
    f_fa: np.ndarray  #: per tooth profile form deviation
    F_b: np.ndarray
    f_Hb: np.ndarray  #: + = more material towards the top face
    f_fb: np.ndarray

    def summary(self) -> dict[str, float]:
        """Worst values over the teeth (slope deviations with their sign)."""

        def worst(a: np.ndarray) -> float:
            return float(a[np.argmax(np.abs(a))])

        return {
            "f_pt": float(np.max(np.abs(self.single_pitch_um))),
            "F_p": float(np.ptp(self.pitch_um)),
            "F_a": float(np.max(self.F_a)),
            "f_Ha": worst(self.f_Ha),
            "f_Ha_mean": float(np.mean(self.f_Ha)),
            "f_fa": float(np.max(self.f_fa)),
            "F_b": float(np.max(self.F_b)),
            "f_Hb": worst(self.f_Hb),
            "f_Hb_mean": float(np.mean(self.f_Hb)),
            "f_fb": float(np.max(self.f_fb)),
        }


@dataclass
class Measurement:
    """The cut gear (lengths mm, deviations um, angles deg)."""

    teeth: int
    teeth_exact: float  #: table-angle spacing of consecutive thread passages, as teeth per turn
    helix_angle_deg: float  #: at the reference circle, + right hand, - left hand
    hand: str  #: "right", "left" or "spur"
    lead_mm: float | None
    thickness_mm: np.ndarray  #: normal arc thickness at the reference circle, per tooth
    span_teeth: int
    span_mm: np.ndarray  #: W_k per tooth group
    runout_um: float  #: F_r, ball touching at the reference circle of the nominal gear
    root_diameter_mm: float
    #: tooth phase vs the commanded motion at the reference circle (+ = +theta): the mean
    #: shift of both boundaries of every tooth space
    phase_um: float | None
    flanks: dict[str, FlankData]
    roll_mm: np.ndarray  #: profile abscissa: roll length sqrt(r^2 - r_b^2)
    profile_radii_mm: np.ndarray
    helix_z_mm: np.ndarray
    nominal: dict[str, Any]
    settings: dict[str, Any]
    accounting: dict[str, Any]
    #: pitch and runout per face section and the worst (:func:`.sections.section_table`)
    face_sections: dict[str, Any] = field(default_factory=dict)
    feed_marks: dict[str, Any] = field(default_factory=dict)  #: :func:`.sections.feed_marks`
    modifications: dict[str, Any] = field(default_factory=dict)  #: C_beta, S_alpha

    def summary(self) -> dict[str, Any]:
        fl = {k: v.summary() for k, v in self.flanks.items()}
        worst = {
            q: max(abs(fl["right"][q]), abs(fl["left"][q])) for q in fl["right"] if not q.endswith("_mean")
        }
        return {
            "teeth": self.teeth,
            "teeth_exact": self.teeth_exact,
            "hand": self.hand,
            "helix_angle_deg": self.helix_angle_deg,
            "lead_mm": self.lead_mm,
            "thickness_mm": {
                "mean": float(np.mean(self.thickness_mm)),
                "min": float(np.min(self.thickness_mm)),
                "max": float(np.max(self.thickness_mm)),
            },
            "span_teeth": self.span_teeth,
            "span_mm": {
                "mean": float(np.mean(self.span_mm)),
                "min": float(np.min(self.span_mm)),
                "max": float(np.max(self.span_mm)),
            },
            "teeth_intact": bool(np.all(self.thickness_mm > 0)),
            "runout_um": self.runout_um,
            "root_diameter_mm": self.root_diameter_mm,
            "phase_vs_command_um": self.phase_um,
            "flanks": fl,
            "worst": worst,
        }


def _gap_extremes(p: Passages, n_rings: int, n_teeth: int) -> np.ndarray:
    """``out[side, ring, gap]``: the tooth-space boundary angles (side 0 lower, 1 upper),
    each gap's passages reduced to the branch of its first passage; NaN where none."""
    side = (p.g > 0).astype(np.int64)
    lab = np.mod(p.k, n_teeth)
    key = (side * n_rings + p.ring) * n_teeth + lab
    size = 2 * n_rings * n_teeth
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.full(size, np.nan)
    uniq, at = np.unique(ks, return_index=True)
    first[uniq] = p.theta[order][at]
    th = p.theta - TWO_PI * np.round((p.theta - first[key]) / TWO_PI)
    best = np.full(size, -np.inf)
    np.maximum.at(best, key, p.g * th)
    sign = np.repeat(np.array([-1.0, 1.0]), n_rings * n_teeth)
    out = np.where(np.isfinite(best), sign * best, np.nan)
    result: np.ndarray = out.reshape(2, n_rings, n_teeth)
    return result


def _align(values: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``values`` moved by whole turns to within pi of ``ref`` (elementwise)."""
    return values - TWO_PI * np.round((values - ref) / TWO_PI)


def count_teeth(p: Passages, ring: int) -> tuple[int, float]:
    """Teeth per turn from the table angle between consecutive thread passages of one ring."""
    m = (p.ring == ring) & (p.g > 0)
    k, th = p.k[m], p.theta[m]
    if k.size < 3:
        raise InspectionError("the hob cut fewer than three tooth spaces on the reference circle")
    o = np.argsort(k)
    dk, dth = np.diff(k[o]), np.diff(th[o])
    step = float(np.median(dth[dk == 1])) if np.any(dk == 1) else float(np.median(dth / dk))
    if not (math.isfinite(step) and abs(step) * MAX_TEETH > TWO_PI):
        raise InspectionError(
            f"the table turned {abs(step):.3g} rad between thread passages: not the motion of a gear "
            f"of at most {MAX_TEETH} teeth"
        )
    exact = TWO_PI / abs(step)
    return round(exact), exact


def _line_fit(x: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares line through each row of ``e`` over ``x``: (slope per row, residuals)."""
    xm = x - x.mean()
    slope = (e - e.mean(axis=1, keepdims=True)) @ xm / (xm @ xm)
    fit = e.mean(axis=1, keepdims=True) + slope[:, None] * xm[None, :]
    return slope, e - fit


def _flank_deviations(
    e_prof: np.ndarray, roll: np.ndarray, e_hel: np.ndarray, zs: np.ndarray
) -> tuple[np.ndarray, ...]:
    sa, ra = _line_fit(roll, e_prof)
    sb, rb_ = _line_fit(zs, e_hel)
    return (
        np.ptp(e_prof, axis=1),
        sa * (roll[-1] - roll[0]),
        np.ptp(ra, axis=1),
        np.ptp(e_hel, axis=1),
        sb * (zs[-1] - zs[0]),
        np.ptp(rb_, axis=1),
    )


def form_radius_mm(gear: Gear, root_radius_mm: float) -> float:
    """Where the involute generated by a straight-flanked rack with its tip line at
    ``root_radius_mm`` begins (rack rolling on the reference circle)."""
    at, rp, rb = gear.transverse_pressure_angle_rad, gear.pitch_radius_mm, gear.base_radius_mm
    along = rp * math.sin(at) - (rp - root_radius_mm) / math.sin(at)
    return math.sqrt(rb * rb + max(along, 0.0) ** 2)


@dataclass(frozen=True)
class _Layout:
    """Where the flanks are evaluated: the rings (radius, z) of the envelope."""

    root_r: float  #: the deepest radius the hob reached at mid-face, mm
    feed_mm: float  #: axial feed per table turn seen in the motion, mm
    r_form: float  #: form radius, mm
    roll: np.ndarray  #: profile evaluation points as roll lengths, mm
    radii: np.ndarray  #: ... as radii, mm
    zs: np.ndarray  #: helix evaluation points, mm
    z_mid: float  #: mid-face, mm
    rings: list[tuple[float, float]]  #: (radius, z): pitch ring, profile, helix, sections, twist
    sec_zs: np.ndarray  #: face sections (pitch, runout), mm
    twist_zs: tuple[float, float] | None  #: the end sections where the profile is also measured
    swivel_rad: float  #: median recorded A
    hob_radius_mm: float  #: hob radius at the gear's reference circle at depth


def _layout(
    traj: Trajectory,
    gear: Gear,
    hm: HobModel,
    params: InspectionParams,
    face_z0_mm: float,
    ra: float,
    twist: bool,
) -> _Layout:
    """Depth and feed from the motion, then the profile and helix evaluation ranges."""
    rp, rb = gear.pitch_radius_mm, gear.base_radius_mm
    b, mn = gear.face_width_mm, gear.normal_module_mm
    z_mid = face_z0_mm + b / 2.0
    # where the hob reached the reference circle at mid-face: depth, feed
    reach = traj.x_mm - hm.tip_radius_mm < rp
    swivel = float(np.median(traj.a_rad))
    near = reach & (np.abs(traj.z_mm - z_mid) <= hm.tip_radius_mm / max(abs(math.cos(swivel)), 1e-6))
    if not near.any():
        raise InspectionError(
            "the hob never reached the reference circle at mid-face (a dry run, or X too far out)"
        )
    root_r = float(np.min(traj.x_mm[near])) - hm.tip_radius_mm
    idx = np.flatnonzero(near)
    dzt, dct = abs(traj.z_mm[idx[-1]] - traj.z_mm[idx[0]]), abs(traj.c_rad[idx[-1]] - traj.c_rad[idx[0]])
    feed_mm = TWO_PI * dzt / dct if dct > 0 else 0.0
    # evaluation ranges
    r_form = form_radius_mm(gear, root_r)
    l_lo, l_hi = math.sqrt(max(r_form**2 - rb**2, 0.0)), math.sqrt(ra**2 - rb**2)
    if not l_hi - l_lo > MIN_RANGE_MM:
        raise InspectionError(
            f"the profile evaluation range is empty: the form circle (d = {2 * r_form:.4f} mm) is not "
            f"below the tip circle (d = {2 * ra:.4f} mm)"
        )
    margin = params.profile_margin * (l_hi - l_lo)
    roll = np.linspace(l_lo + margin, l_hi - margin, params.profile_points)
    radii = np.sqrt(rb**2 + roll**2)
    trim = min(0.05 * b, mn)
    if params.helix_points is not None:
        n_hel = params.helix_points
    elif feed_mm > 0:
        # at least helix_points_per_feed slices per feed mark (one mark per table turn)
        want = math.ceil(params.helix_points_per_feed * (b - 2 * trim) / feed_mm) + 1
        n_hel = int(min(max(want, params.helix_points_min), params.helix_points_max))
    else:
        n_hel = params.helix_points_min
    zs = np.linspace(face_z0_mm + trim, face_z0_mm + b - trim, n_hel)
    if not zs[-1] - zs[0] > MIN_RANGE_MM:
        raise InspectionError(f"the helix evaluation range is empty (face width b = {b:.4g} mm)")
    sec_zs = np.linspace(zs[0], zs[-1], params.face_sections)
    twist_zs = (float(sec_zs[0]), float(sec_zs[-1])) if twist else None
    rings = [(rp, z_mid)] + [(float(r), z_mid) for r in radii] + [(rp, float(z)) for z in zs]
    rings += [(rp, float(z)) for z in sec_zs]
    for zt in twist_zs or ():
        rings += [(float(r), zt) for r in radii]
    # the hob radius through the reference circle: X at mid-face (crowning moves X along Z)
    hob_r = float(traj.x_mm[idx[int(np.argmin(np.abs(traj.z_mm[idx] - z_mid)))]]) - rp
    return _Layout(root_r, feed_mm, r_form, roll, radii, zs, z_mid, rings, sec_zs, twist_zs, swivel, hob_r)


def _flank_angles(passages: Passages, lay: _Layout, teeth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, left, extremes): the flank angles of every ring and tooth, unwrapped and
    ordered counter-clockwise (tooth i lies between tooth space i and i + 1), and the raw
    gap extremes (lower, upper) per ring and space."""
    n_rings, n_prof, n_hel = len(lay.rings), len(lay.radii), len(lay.zs)
    ext = _gap_extremes(passages, n_rings, teeth)
    low, up = ext[0].copy(), ext[1].copy()
    if np.isnan(up[0]).any() or np.isnan(low[0]).any():
        missing = int(np.isnan(up[0]).sum() + np.isnan(low[0]).sum())
        raise InspectionError(f"{missing} tooth-space flanks on the reference circle were never cut")
    low[0] = _align(low[0], up[0])
    prof = slice(1, 1 + n_prof)
    up[prof], low[prof] = _align(up[prof], up[0]), _align(low[prof], low[0])
    # helix slices: unwrap outward from the one nearest mid-face
    hel0 = 1 + n_prof
    mid = int(np.argmin(np.abs(lay.zs - lay.z_mid)))
    up[hel0 + mid], low[hel0 + mid] = _align(up[hel0 + mid], up[0]), _align(low[hel0 + mid], low[0])
    for step in (1, -1):
        j = mid + step
        while 0 <= j < n_hel:
            for a in (up, low):
                a[hel0 + j] = _align(a[hel0 + j], a[hel0 + j - step])
            j += step
    # face sections: aligned to the nearest helix slice; twist profiles to their section
    sec0 = hel0 + n_hel
    for j, z in enumerate(lay.sec_zs):
        near = hel0 + int(np.argmin(np.abs(lay.zs - z)))
        for a in (up, low):
            a[sec0 + j] = _align(a[sec0 + j], a[near])
    for t, _zt in enumerate(lay.twist_zs or ()):
        at_sec = sec0 + (0 if t == 0 else len(lay.sec_zs) - 1)
        rows = slice(sec0 + len(lay.sec_zs) + t * n_prof, sec0 + len(lay.sec_zs) + (t + 1) * n_prof)
        for a in (up, low):
            a[rows] = _align(a[rows], a[at_sec])
    if np.isnan(ext).any():
        raise InspectionError(
            f"{int(np.isnan(ext).sum())} flank points in the evaluation ranges were never cut "
            "(the pass did not cover the face, or the cut is too shallow)"
        )
    # order the tooth spaces counter-clockwise; tooth i lies between space o[i] and o[i+1]
    turns = np.floor(up[0] / TWO_PI)
    up -= TWO_PI * turns[None, :]
    low -= TWO_PI * turns[None, :]
    o = np.argsort(up[0])
    up, low = up[:, o], low[:, o]
    right = up  # the upper boundary of space i is the right flank of tooth i
    left = np.concatenate([low[:, 1:], low[:, :1] + TWO_PI], axis=1)  # lower boundary of the next
    return right, left, ext


def _profile(
    gear: Gear, lay: _Layout, right: np.ndarray, left: np.ndarray, first: int
) -> tuple[np.ndarray, ...]:
    """Profile traces (right, left; material +, um) and base angles of the profile rings
    starting at ring ``first``: right flank theta = theta0 + inv(alpha), left theta0 - inv(alpha)."""
    rb = gear.base_radius_mm
    rows = slice(first, first + len(lay.radii))
    alpha = np.arccos(rb / lay.radii)
    inv_r = np.tan(alpha) - alpha
    base_r = right[rows] - inv_r[:, None]
    base_l = left[rows] + inv_r[:, None]
    e_pr = (-rb * (base_r - base_r.mean(axis=0)) * 1000.0).T
    e_pl = (rb * (base_l - base_l.mean(axis=0)) * 1000.0).T
    return e_pr, e_pl, base_r, base_l


def _helix(gear: Gear, lay: _Layout, right: np.ndarray, left: np.ndarray) -> tuple[Any, ...]:
    """Helix deviations at the reference circle and the measured helix:
    (e_right, e_left, helix_deg, hand, lead)."""
    rb, rp = gear.base_radius_mm, gear.pitch_radius_mm
    n_prof, zs = len(lay.radii), lay.zs
    hel = slice(1 + n_prof, 1 + n_prof + len(zs))
    c_nom = gear.c_mm_per_rad
    twist = np.zeros(len(zs)) if math.isinf(c_nom) else (zs - lay.z_mid) / c_nom
    kappa_r = _line_fit(zs, right[hel].T)[0]
    kappa_l = _line_fit(zs, left[hel].T)[0]
    kappa = float(np.mean(np.r_[kappa_r, kappa_l]))
    hr = right[hel] - twist[:, None]
    hl = left[hel] - twist[:, None]
    e_hr = (-rb * (hr - hr.mean(axis=0)) * 1000.0).T
    e_hl = (rb * (hl - hl.mean(axis=0)) * 1000.0).T
    beta_meas = math.degrees(math.atan(rp * abs(kappa)))
    if beta_meas < SPUR_HELIX_DEG:
        hand, lead, helix_deg = "spur", None, 0.0 if kappa == 0 else math.copysign(beta_meas, kappa)
    else:
        hand, lead, helix_deg = (
            ("right" if kappa > 0 else "left"),
            TWO_PI / abs(kappa),
            math.copysign(beta_meas, kappa),
        )
    return e_hr, e_hl, helix_deg, hand, lead


def _size(
    gear: Gear, teeth: int, helix_deg: float, right: np.ndarray, left: np.ndarray, base_r: Any, base_l: Any
) -> tuple[np.ndarray, int, np.ndarray, float, float]:
    """(thickness, k, span, runout, ball radius / r_b): tooth thickness on the reference
    circle, the span over k teeth, the radial runout over balls on the reference circle."""
    rp, rb = gear.pitch_radius_mm, gear.base_radius_mm
    beta_r = math.radians(abs(helix_deg))
    thickness = rp * (left[0] - right[0]) * math.cos(beta_r)
    k_span = gear.span_teeth()
    th0r, th0l = base_r.mean(axis=0), base_l.mean(axis=0)
    th0l_k = np.roll(th0l, -(k_span - 1)) + TWO_PI * (np.arange(teeth) + k_span - 1 >= teeth)
    cos_bb = math.sqrt(1.0 - (math.sin(beta_r) * math.cos(gear.alpha_n_rad)) ** 2)
    span = rb * (th0l_k - th0r) * cos_bb
    runout, ball = sec.ball_runout_um(gear, teeth, th0r, th0l)
    return thickness, k_span, span, runout, ball


def _phase_um(
    commanded: Trajectory | None,
    hm: HobModel,
    lay: _Layout,
    params: InspectionParams,
    ext_actual: np.ndarray,
    teeth: int,
    rp: float,
) -> tuple[float | None, int]:
    """The tooth phase of the cut against the commanded motion at the reference circle, µm
    (None without a commanded motion), and the envelope evaluations it took.

    The phase is the mean shift of *both* boundaries (lower and upper) of every tooth space
    between the actual and the commanded cut: a change of tooth thickness (an X offset)
    moves the two the opposite way and leaves it unchanged; a rotation moves both alike."""
    if commanded is None:
        return None, 0
    pc = envelope_passages(commanded, hm, lay.rings[:1], params.envelope)
    ec = _gap_extremes(pc, 1, teeth)[:, 0]
    act = ext_actual[:, 0]
    ok = np.isfinite(ec) & np.isfinite(act)
    if not ok.any():
        return None, int(pc.evaluations)
    d = act[ok] - ec[ok]
    half = math.pi / teeth
    d = np.mod(d + half, 2 * half) - half
    return float(np.mean(d) * rp * 1000.0), int(pc.evaluations)


def _report_tables(
    gear: Gear,
    k_span: int,
    params: InspectionParams,
    lay: _Layout,
    ball: float,
    passages: Passages,
    evals_cmd: int,
    traj: Trajectory,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """The nominal values, the settings and the accounting of a measurement."""
    rp, rb = gear.pitch_radius_mm, gear.base_radius_mm
    nominal = {
        "teeth": gear.teeth,
        "hand": "spur" if gear.is_spur else gear.hand.value,
        "helix_angle_deg": gear.helix_angle_deg * (1 if gear.is_spur else gear.hand_sign),
        "lead_mm": None if gear.is_spur else gear.lead_mm,
        "thickness_mm": gear.normal_tooth_thickness_mm,
        "span_mm": gear.span_mm(k_span),
        "pitch_diameter_mm": 2 * rp,
        "base_diameter_mm": 2 * rb,
        "root_diameter_mm": 2 * gear.root_radius_mm,
    }
    settings = {
        "profile_points": params.profile_points,
        "profile_range_roll_mm": [float(lay.roll[0]), float(lay.roll[-1])],
        "profile_range_diameter_mm": [float(2 * lay.radii[0]), float(2 * lay.radii[-1])],
        "form_diameter_mm": 2 * lay.r_form,
        "helix_points": len(lay.zs),
        "helix_points_per_feed_mark": (
            None if lay.feed_mm <= 0 else (len(lay.zs) - 1) * lay.feed_mm / float(lay.zs[-1] - lay.zs[0])
        ),
        "helix_points_rule": (
            "given"
            if params.helix_points is not None
            else f"from the feed: at least {params.helix_points_per_feed:g} per feed mark "
            f"({params.helix_points_min}..{params.helix_points_max})"
        ),
        "face_sections_z_mm": [float(z) for z in lay.sec_zs],
        "helix_range_z_mm": [float(lay.zs[0]), float(lay.zs[-1])],
        "feed_mm_per_rev": lay.feed_mm,
        "samples_per_passage": params.envelope.samples_per_passage,
        "golden_iterations": params.envelope.golden_iterations,
        "newton_iterations": params.envelope.newton_iterations,
        "ball_diameter_mm": 2 * ball * rb,
    }
    accounting = {
        "rings": len(lay.rings),
        "passages": int(passages.k.size),
        "flank_crossings": int(passages.evaluations + evals_cmd),
        "record_samples": int(traj.t_s.size),
    }
    return nominal, settings, accounting


def measure_gear(
    traj: Trajectory,
    gear: Gear,
    hob: Hob,
    params: InspectionParams = InspectionParams(),
    *,
    face_z0_mm: float = 0.0,
    tip_radius_mm: float | None = None,
    commanded: Trajectory | None = None,
    modified: dict[str, float] | None = None,
) -> Measurement:
    """Envelope ``traj`` and measure the gear it cut (see the module docstring).

    ``modified``: the job's flank modifications that are non-zero (``crowning_um``,
    ``taper_deg``, ``diagonal_shift_per_feed``); with any, C_beta and the profile twist
    are measured (the profile also at the two end sections)."""
    t_start = time.perf_counter()
    hm = HobModel.from_hob(hob)
    rp = gear.pitch_radius_mm
    ra = gear.tip_radius_mm if tip_radius_mm is None else tip_radius_mm
    lay = _layout(traj, gear, hm, params, face_z0_mm, ra, bool(modified))
    passages = envelope_passages(traj, hm, lay.rings, params.envelope)
    teeth, teeth_exact = count_teeth(passages, 0)
    if abs(teeth_exact - teeth) > TEETH_WHOLE_TOL * teeth or teeth < 3:
        raise InspectionError(
            f"the motion does not index a whole number of teeth: "
            f"{teeth_exact:.4f} tooth spaces per table turn"
        )
    right, left, ext = _flank_angles(passages, lay, teeth)
    n_prof, n_hel, n_sec = len(lay.radii), len(lay.zs), len(lay.sec_zs)
    e_pr, e_pl, base_r, base_l = _profile(gear, lay, right, left, 1)
    e_hr, e_hl, helix_deg, hand, lead = _helix(gear, lay, right, left)
    flanks: dict[str, FlankData] = {}
    for name, e_p, e_h, th in (("right", e_pr, e_hr, right[0]), ("left", e_pl, e_hl, left[0])):
        dev = _flank_deviations(e_p, lay.roll, e_h, lay.zs)
        cum, single = sec.pitch_deviations(th, rp, teeth)  # reference circle, mid-face
        flanks[name] = FlankData(e_p, e_h, cum, single, *dev)
    thickness, k_span, span, runout, ball = _size(gear, teeth, helix_deg, right, left, base_r, base_l)
    phase, evals_cmd = _phase_um(commanded, hm, lay, params, ext, teeth, rp)
    nominal, settings, accounting = _report_tables(gear, k_span, params, lay, ball, passages, evals_cmd, traj)
    s0 = 1 + n_prof + n_hel
    face = sec.section_table(gear, teeth, lay.sec_zs, right[s0 : s0 + n_sec], left[s0 : s0 + n_sec])
    marks = sec.feed_marks(gear, lay.feed_mm, lay.swivel_rad, lay.hob_radius_mm, [e_hr, e_hl], lay.zs)
    twist = None
    if lay.twist_zs is not None:
        ends = [_profile(gear, lay, right, left, s0 + n_sec + t * n_prof) for t in (0, 1)]
        twist = {}
        for i, name in ((0, "right"), (1, "left")):
            f_ha = [_line_fit(lay.roll, e[i])[0] * (lay.roll[-1] - lay.roll[0]) for e in ends]
            twist[name] = f_ha[1] - f_ha[0]
    mods = sec.modification_table(modified or {}, lay.zs, {"right": e_hr, "left": e_hl}, twist, lay.twist_zs)
    accounting["seconds"] = time.perf_counter() - t_start
    return Measurement(
        teeth,
        teeth_exact,
        helix_deg,
        hand,
        lead,
        thickness,
        k_span,
        span,
        runout,
        2 * lay.root_r,
        phase,
        flanks,
        lay.roll,
        lay.radii,
        lay.zs,
        nominal,
        settings,
        accounting,
        face,
        marks,
        mods,
    )
