"""The cut gear's flanks from the hob's recorded motion: an exact envelope, ring by ring.

Model
-----
The hob is a worm with ``z0`` threads whose flanks are involute helicoids of base radius
``R_b'`` and axial displacement per radian ``C'`` (signed like the hob's hand), exactly the
:class:`~hobsync.controller.kinematics.helicoid.Hob` of the kinematics core; its thread is
continuous (no gashes), bounded by the tip cylinder ``r_a0`` and its length.  In the hob's
transverse plane the thread occupies the helical angle ``mu = psi - w / C'`` within
``|mu - 2 pi k / z0| <= Psi(rho) / 2`` with ``Psi(rho) / 2 = pi / (2 z0) + inv(alpha_0) -
inv(alpha(rho))`` (thread thickness pi / z0 at the pitch radius, Poritsky & Dudley (5.20)),
``cos alpha(rho) = R_b' / rho``.

Machine frame (docs/sign-conventions.md): work axis +Z, hob centre at
``(X, 0, Z) + Y h`` with ``h = (0, cos A, sin A)``; hob body axes at ``B = 0``:
``e1 = +X``, ``e2 = h x e1``, ``e3 = h``; ``B`` right-handed about ``+h``; the table ``C``
right-handed about ``+Z``.  A point of the work frame at polar angle ``theta`` is at
machine angle ``phi = theta + C``.

Envelope
--------
A *ring* is the circle of radius ``r`` in the transverse slice ``z`` of the work.  At any
instant the hob's thread turns cross a ring in a set of flank points; a crossing of the
flank ``s = +-1`` of thread turn ``k`` solves (Newton, in ``phi``)::

    atan2(-a2, -a1) - r sin(phi) cos(A) / C' - s Psi(rho) / 2
        = B - Y / C' + (z - Z) sin(A) / C' - pi + 2 pi k / z0

with ``a1 = r cos(phi) - X``, ``a2 = r sin(phi) sin(A) - (z - Z) cos(A)``,
``rho^2 = a1^2 + a2^2``.  Thread turn ``k`` stays in the same tooth space while it rolls
through the ring (the generating motion) and comes back to it after one table turn, so the
tooth space is ``k mod N``.  A tooth space's boundary on the ring is the extreme
``theta = phi - C`` over all instants and all turns that visit it: the lower boundary is
the minimum of the hob tooth's lower crossing, the upper one the maximum of its upper
crossing.  The instants come from the record (every axis interpolated linearly between
cycles); each turn's passage is sampled coarsely and its extremum refined by a golden
section search in continuous time.  Nothing is assumed about where contact happens, so a
wrong ratio, a wrong differential sign or a wrong swivel are simulated as they cut.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hobsync.controller.kinematics.helicoid import Hob, inv

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
TWO_PI = 2.0 * math.pi
#: the most (coarse instant, thread turn) candidates of one ring: a hobbing motion has a
#: few thread turns in a ring at a time; a motion that puts millions there is not one
#: (and would take gigabytes)
MAX_RING_CANDIDATES = 8_000_000


class InspectionError(ValueError):
    """The record does not show a cut gear (raised as a ProfileError by the callers)."""


@dataclass(frozen=True)
class EnvelopeParams:
    """Resolution of the envelope (see docs/inspection.md for the accuracy they give)."""

    #: coarse instants across one thread turn's passage through a ring (>= 4)
    samples_per_passage: int = 12
    #: golden-section iterations refining each passage's extremum (bracket shrinks 0.618^n)
    golden_iterations: int = 18
    #: Newton iterations per flank crossing (from a neighbouring solution: ~1e-13 rad in 5)
    newton_iterations: int = 5


@dataclass(frozen=True)
class HobModel:
    """The hob as the envelope needs it (mm, rad)."""

    starts: int
    c_mm_per_rad: float  #: C', signed like the hob's hand
    base_radius_mm: float  #: R_b'
    tip_radius_mm: float  #: r_a0
    half_length_mm: float
    k0_rad: float  #: pi / (2 z0) + inv(alpha_0): half thread thickness at R_b' as helical angle

    @classmethod
    def from_hob(cls, hob: Hob) -> HobModel:
        a0 = math.acos(hob.base_radius_mm / hob.pitch_radius_mm)
        return cls(
            hob.starts,
            hob.c_mm_per_rad,
            hob.base_radius_mm,
            hob.tip_radius_mm,
            hob.length_mm / 2.0,
            hob.reference_thickness_rad / 2.0 + inv(a0),
        )


@dataclass(frozen=True)
class Trajectory:
    """Axis positions over time in the units the envelope uses (s, rad, mm).

    ``sin_a``/``cos_a`` are per-sample so that a recorded A is used as it was."""

    t_s: np.ndarray
    b_rad: np.ndarray
    c_rad: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    z_mm: np.ndarray
    a_rad: np.ndarray

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], prefix: str = "act", swivel_deg: float | None = None
    ) -> Trajectory:
        """From record arrays (degrees for B, C, A): ``prefix`` is ``act`` or ``cmd``."""
        t = np.asarray(arrays["t_s"], dtype=np.float64)
        a_key = f"{prefix}_A"
        if a_key in arrays:
            a = np.radians(arrays[a_key])
        elif swivel_deg is not None:
            a = np.full(t.size, math.radians(swivel_deg))
        else:
            raise KeyError("no A array and no swivel angle")
        cols = [
            t,
            np.radians(arrays[f"{prefix}_B"]),
            np.radians(arrays[f"{prefix}_C"]),
            np.asarray(arrays[f"{prefix}_X"], dtype=np.float64),
            np.asarray(arrays[f"{prefix}_Y"], dtype=np.float64),
            np.asarray(arrays[f"{prefix}_Z"], dtype=np.float64),
            a,
        ]
        # A recorder writes NaN where a position was not known (before referencing):
        # such samples say nothing about the cut and are left out.
        known = np.logical_and.reduce([np.isfinite(c) for c in cols])
        if not known.all():
            cols = [c[known] for c in cols]
        return cls(*cols)

    def at(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(B, C, X, Y, Z, A)`` at times ``t``, linear between samples."""
        return tuple(
            np.interp(t, self.t_s, v)
            for v in (self.b_rad, self.c_rad, self.x_mm, self.y_mm, self.z_mm, self.a_rad)
        )

    def sample(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        return (
            self.b_rad[idx],
            self.c_rad[idx],
            self.x_mm[idx],
            self.y_mm[idx],
            self.z_mm[idx],
            self.a_rad[idx],
        )


@dataclass
class Pose:
    """Hob poses at a set of instants (arrays of one shape)."""

    b: np.ndarray
    c: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    sin_a: np.ndarray
    cos_a: np.ndarray

    @classmethod
    def of(
        cls, b: np.ndarray, c: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, a: np.ndarray
    ) -> Pose:
        return cls(b, c, x, y, z, np.sin(a), np.cos(a))


def _flank_lhs(
    phi: np.ndarray, s: Any, r: Any, dz: np.ndarray, pose: Pose, hob: HobModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Left side of the crossing equation, its d/dphi, rho and the axial coordinate w."""
    cp, sp = np.cos(phi), np.sin(phi)
    a1 = r * cp - pose.x
    a2 = r * sp * pose.sin_a - dz * pose.cos_a
    da1 = -r * sp
    da2 = r * cp * pose.sin_a
    rho2 = a1 * a1 + a2 * a2
    rho = np.sqrt(rho2)
    u = np.sqrt(np.maximum(rho2 / hob.base_radius_mm**2 - 1.0, 0.0))  # tan(alpha(rho))
    inv_a = u - np.arctan(u)
    c2 = hob.c_mm_per_rad
    lhs = np.arctan2(-a2, -a1) - r * sp * pose.cos_a / c2 - s * (hob.k0_rad - inv_a)
    dlhs = (
        (a1 * da2 - a2 * da1) / rho2 - r * cp * pose.cos_a / c2 + s * (u / rho) * (a1 * da1 + a2 * da2) / rho
    )
    w = r * sp * pose.cos_a + dz * pose.sin_a - pose.y
    return lhs, dlhs, rho, w


def _rhs_base(z: Any, pose: Pose, hob: HobModel) -> np.ndarray:
    """Right side of the crossing equation without the thread term 2 pi k / z0."""
    c2 = hob.c_mm_per_rad
    return pose.b - pose.y / c2 + (z - pose.z) * pose.sin_a / c2 - math.pi


def solve_crossings(
    r: Any, z: Any, s: Any, pose: Pose, k: np.ndarray, phi0: np.ndarray, hob: HobModel, iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """Machine angle ``phi`` where flank ``s`` of thread turn ``k`` crosses ring ``(r, z)``
    at each pose, and whether that crossing is on the real hob (inside its tip cylinder and
    its length, converged).  All arrays of one shape."""
    dz = z - pose.z
    target = _rhs_base(z, pose, hob) + TWO_PI * k / hob.starts
    phi = phi0.copy()
    for _ in range(iterations):
        lhs, dlhs, _, _ = _flank_lhs(phi, s, r, dz, pose, hob)
        step = (lhs - target) / dlhs
        phi = phi - np.clip(step, -0.25, 0.25)
    lhs, _, rho, w = _flank_lhs(phi, s, r, dz, pose, hob)
    ok = (
        (np.abs(lhs - target) < 1e-9)
        & (rho <= hob.tip_radius_mm)
        & (np.abs(w) <= hob.half_length_mm)
        & (r * np.cos(phi) > 0.0)
    )
    return phi, ok


def upper_flank_sign(r: float, x_mm: float, a_rad: float, hob: HobModel) -> int:
    """The hob flank ``s`` that bounds a hob tooth on its upper-``theta`` side: the sign of
    d(mu)/d(phi) at the cutting point."""
    dmu = r * math.sin(a_rad) / (r - x_mm) - r * math.cos(a_rad) / hob.c_mm_per_rad
    return 1 if dmu > 0 else -1


@dataclass
class Passages:
    """Extreme flank positions of every thread-turn passage through a set of rings.

    Flat arrays, one entry per (ring, boundary side, passage): ``ring`` indexes the ring
    list, ``g`` is -1 for a tooth space's lower boundary and +1 for its upper one, ``k`` the
    thread-turn label and ``theta`` the extreme work angle (rad, not reduced modulo 2 pi)."""

    ring: np.ndarray
    g: np.ndarray
    k: np.ndarray
    theta: np.ndarray
    evaluations: int  #: flank crossings solved


def _engaged(traj: Trajectory, r: float, z: float, hob: HobModel) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices where the hob can reach ring (r, z), and the half-window in phi."""
    depth_ok = traj.x_mm - hob.tip_radius_mm < r
    cosw = np.clip((traj.x_mm - hob.tip_radius_mm) / r, -1.0, 1.0)
    phi_w = np.arccos(cosw)
    sin_a, cos_a = np.abs(np.sin(traj.a_rad)), np.abs(np.cos(traj.a_rad))
    reach = (hob.tip_radius_mm + r * np.sin(phi_w) * sin_a) / np.maximum(cos_a, 1e-6)
    ok = depth_ok & (np.abs(z - traj.z_mm) <= reach)
    idx = np.nonzero(ok)[0]
    return idx, phi_w[idx]


def _take(pose: Pose, rows: np.ndarray) -> Pose:
    return Pose(*(getattr(pose, f)[rows] for f in ("b", "c", "x", "y", "z", "sin_a", "cos_a")))


@dataclass
class _Candidates:
    """Coarse extrema of one ring, to be refined."""

    g: np.ndarray
    s: np.ndarray
    k: np.ndarray
    t: np.ndarray
    phi: np.ndarray
    value: np.ndarray  #: g * theta at the coarse extremum
    dt: float  #: coarse step, s


def _coarse(
    traj: Trajectory, hob: HobModel, r: float, z: float, params: EnvelopeParams
) -> tuple[_Candidates, int]:
    """All flank crossings of ring (r, z) at coarse instants; per passage the best one."""
    idx, phi_w_all = _engaged(traj, r, z, hob)
    if idx.size == 0:
        e = np.zeros(0)
        return _Candidates(e.astype(np.int64), e, e.astype(np.int64), e, e, e, 0.0), 0
    dc = np.abs(np.diff(traj.c_rad))
    dc_med = float(np.median(dc[idx[:-1]])) if idx.size > 1 else 0.0
    phi_w_med = float(np.median(phi_w_all))
    stride = max(1, int(2.0 * phi_w_med / (params.samples_per_passage * dc_med))) if dc_med > 0 else 1
    ci = idx[::stride]
    phi_w = phi_w_all[::stride]
    t_c = traj.t_s[ci]
    dt = float(np.median(np.diff(traj.t_s))) * stride
    pose_c = Pose.of(*traj.sample(ci))
    s_up = upper_flank_sign(r, float(np.median(traj.x_mm[ci])), float(np.median(traj.a_rad[ci])), hob)
    dz = z - pose_c.z
    base = _rhs_base(z, pose_c, hob)
    parts = []
    for g in (-1, 1):
        s = float(g * s_up)
        lo = _flank_lhs(-phi_w, s, r, dz, pose_c, hob)[0]
        hi = _flank_lhs(phi_w, s, r, dz, pose_c, hob)[0]
        kf_lo = (lo - base) * hob.starts / TWO_PI
        kf_hi = (hi - base) * hob.starts / TWO_PI
        k_min = np.ceil(np.minimum(kf_lo, kf_hi)).astype(np.int64)
        k_max = np.floor(np.maximum(kf_lo, kf_hi)).astype(np.int64)
        n_k = int(np.max(k_max - k_min)) + 1
        if n_k <= 0:
            continue
        if n_k * ci.size > MAX_RING_CANDIDATES:
            raise InspectionError(
                f"the ring r = {r:.4g} mm, z = {z:.4g} mm meets {n_k} thread turns at one instant: "
                "not the motion of a hob in a gear"
            )
        kk = k_min[:, None] + np.arange(n_k)[None, :]
        use = kk <= k_max[:, None]
        rows = np.broadcast_to(np.arange(ci.size)[:, None], kk.shape)[use]
        kk = kk[use]
        span = kf_hi[rows] - kf_lo[rows]
        frac = (kk - kf_lo[rows]) / np.where(span != 0, span, 1.0)
        phi0 = (2.0 * frac - 1.0) * phi_w[rows]
        parts.append((g, s, rows, kk, phi0))
    if not parts:
        e = np.zeros(0)
        return _Candidates(e.astype(np.int64), e, e.astype(np.int64), e, e, e, dt), 0
    g_all = np.concatenate([np.full(p[2].size, p[0]) for p in parts])
    s_all = np.concatenate([np.full(p[2].size, p[1]) for p in parts])
    rows = np.concatenate([p[2] for p in parts])
    kk = np.concatenate([p[3] for p in parts])
    phi0 = np.concatenate([p[4] for p in parts])
    pose_r = _take(pose_c, rows)
    phi, ok = solve_crossings(r, z, s_all, pose_r, kk.astype(np.float64), phi0, hob, params.newton_iterations)
    val = np.where(ok, g_all * (phi - pose_r.c), -np.inf)
    # per passage (side g, thread turn k): the best coarse instant
    order = np.lexsort((rows, kk, g_all))
    g_s, k_s, v_s, r_s, p_s = g_all[order], kk[order], val[order], rows[order], phi[order]
    new = np.r_[True, (k_s[1:] != k_s[:-1]) | (g_s[1:] != g_s[:-1])]
    starts = np.flatnonzero(new)
    best = np.maximum.reduceat(v_s, starts)
    group = np.cumsum(new) - 1
    pos = np.flatnonzero(v_s == best[group])[::-1]
    first = np.empty(starts.size, dtype=np.int64)
    first[group[pos]] = pos
    keep = np.isfinite(best)
    at = first[keep]
    cand = _Candidates(g_s[at], s_all[order][at], k_s[at], t_c[r_s[at]], p_s[at], best[keep], dt)
    return cand, int(phi.size)


def envelope_passages(
    traj: Trajectory, hob: HobModel, rings: list[tuple[float, float]], params: EnvelopeParams
) -> Passages:
    """The extreme flank positions of every thread-turn passage through each ring ``(r, z)``:
    coarse instants per ring, then one golden-section refinement of all passages at once."""
    cands = []
    evals = 0
    for i, (r, z) in enumerate(rings):
        c, n = _coarse(traj, hob, r, z, params)
        evals += n
        cands.append((i, r, z, c))
    ring = np.concatenate([np.full(c.k.size, i) for i, _, _, c in cands]).astype(np.int64)
    r_a = np.concatenate([np.full(c.k.size, r) for _, r, _, c in cands])
    z_a = np.concatenate([np.full(c.k.size, z) for _, _, z, c in cands])
    dt_a = np.concatenate([np.full(c.k.size, c.dt) for *_, c in cands])
    g = np.concatenate([c.g for *_, c in cands]).astype(np.int64)
    s = np.concatenate([c.s for *_, c in cands])
    k = np.concatenate([c.k for *_, c in cands]).astype(np.int64)
    t = np.concatenate([c.t for *_, c in cands])
    phi = np.concatenate([c.phi for *_, c in cands])
    value = np.concatenate([c.value for *_, c in cands])
    refined = np.empty_like(value)
    chunk = 50_000
    for a in range(0, value.size, chunk):
        sl = slice(a, a + chunk)
        refined[sl] = _refine(
            traj, hob, r_a[sl], z_a[sl], s[sl], g[sl], k[sl], t[sl], phi[sl], dt_a[sl], params
        )
    evals += value.size * (params.golden_iterations + 2)
    best = np.maximum(value, refined)
    return Passages(ring, g, k, g * best, evals)


def _refine(
    traj: Trajectory,
    hob: HobModel,
    r: np.ndarray,
    z: np.ndarray,
    s: np.ndarray,
    g: np.ndarray,
    k: np.ndarray,
    t_best: np.ndarray,
    phi_best: np.ndarray,
    dt: np.ndarray,
    params: EnvelopeParams,
) -> np.ndarray:
    """Golden-section search of ``g * theta(t)`` for each passage in
    ``[t_best - dt, t_best + dt]`` (positions interpolated linearly); the best value found."""
    if k.size == 0:
        return np.zeros(0)
    kf = k.astype(np.float64)
    t0, t1 = traj.t_s[0], traj.t_s[-1]

    def f(t: np.ndarray) -> np.ndarray:
        pose = Pose.of(*traj.at(t))
        phi, ok = solve_crossings(r, z, s, pose, kf, phi_best, hob, params.newton_iterations)
        return np.where(ok, g * (phi - pose.c), -np.inf)

    a = np.clip(t_best - dt, t0, t1)
    b = np.clip(t_best + dt, t0, t1)
    c = b - GOLDEN * (b - a)
    d = a + GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    best = np.maximum(fc, fd)
    for _ in range(params.golden_iterations):
        left = fc >= fd  # the maximum is in [a, d]
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        new_c = b - GOLDEN * (b - a)
        new_d = a + GOLDEN * (b - a)
        f_new = f(np.where(left, new_c, new_d))
        best = np.maximum(best, f_new)
        c, d = np.where(left, new_c, d), np.where(left, c, new_d)
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
    return best
