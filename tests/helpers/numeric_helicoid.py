"""Independent numerical geometry of two involute helicoids (Poritsky & Dudley 1948), for tests only.

This module measures, with numpy only and without importing hobsync's kinematics, what the paper's
formulas claim: the velocity ratio of two helicoids kept in contact, its sign, the contact path and
the tooth thickness a tool generates.  Nothing here evaluates a formula of the paper that is under
test; every number comes from the surfaces (1.3) and (1.6) placed with the frames (1.4).

Public entry points (all angles in rad, lengths in mm):

- :func:`measure_ratio` -- measured ``d(theta')/d(theta)`` of S' kept in contact with S.
- :func:`gap` -- signed normal gap between S and S' at a given motion, near a known contact.
- :class:`ContactTracker` -- bring S' into contact, then the gap at any later motion (warm start).
- :func:`find_contacts` -- every contact branch (common normal) at one motion.
- :func:`generate_flanks`, :func:`follow_flanks`, :func:`angular_thickness_rad`,
  :func:`measure_thickness_change` -- the gear flanks a two-flank tool generates (paper Sec. 5).

Conventions
-----------
World frame = the paper's right-handed (x, y, z): z along axis A of S, x along the common
perpendicular OO'.  S' lives in the left-handed primed frame of (1.4): x' = D - x,
y' = y cos S + z sin S, z' = -y sin S + z cos S, so i' = -i, j' = j cos S + k sin S,
k' = -j sin S + k cos S.  Because (1.6) has ``-y'``, S' is the standard helicoid (1.3) written in
the right-handed frame (i', -j', k') whose origin is O' = (D, 0, 0): its "body frame".

A helicoid in its body frame is parametrised by (p1, w): p1 is the paper's phi1 (the generator)
and w the axial coordinate, so phi2 = w / C.  This is (1.3) with phi20 = 0 and also covers the
spur limit C = +-inf (phi2 = 0: an involute cylinder)::

    tau = w / C - p1                  (= phi2 - phi1; tau > 0 is side (5.4), tau < 0 side (5.5))
    r   = (Rb (cos p1 - tau sin p1), Rb (sin p1 + tau cos p1), w)

Motion: S is rotated by theta about +z (right-handed) and translated by u along +z; S' rotated by
theta' about +z' (right-handed, i.e. the usual rotation in (i', -j', k')) and translated by u'
along +z'.  Positive C is a right-handed screw in both cases.

Reference normal of a helicoid: unit(u_hat x dr/dw) times sign(1/C), u_hat = (cos p1, sin p1, 0)
being the direction of dr/dp1 = -Rb tau u_hat.  This is the cross product of the two tangent
vectors, oriented so that its component along the own axis is >= 0 (the spur limit is taken as
C -> +inf unless C = -inf).  The signed gap is (P' - P) . n with n the reference normal of S at
the closest points P on S and P' on S'.  "family" is the measured sign of n . k': +1 is the
paper's common normal of (3.10), -1 the one with reversed right-hand sides (end of Sec. 5).

Numerics: float64; Newton with analytic first derivatives on five equations (position closure
P' - P - g n = 0 and "n' normal to both tangents of S"), which stays regular at zero gap and at
the cusp of the base helix.  Residuals converge to ~1e-13 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]

#: Newton stops when the step is below this, relative to the size of the unknowns.
STEP_TOL = 1e-14
#: Largest residual accepted after Newton: positions in mm, direction rows dimensionless.
RESIDUAL_TOL = 1e-10
#: Residual at which Newton stops at once (round-off level for coordinates of ~100 mm).
RESIDUAL_STOP = 1e-13
MAX_NEWTON_ITER = 40
#: Largest allowed continuation sub-step in any rotation (rad) before the step is split.
MAX_ROTATION_STEP_RAD = 2.0 * math.pi

# Layout of the full state vector z used by the solver.
Z_P1, Z_W, Z_Q1, Z_W2, Z_GAP, Z_TH, Z_U, Z_TH2, Z_U2 = range(9)
_MOTION = (Z_TH, Z_U, Z_TH2, Z_U2)


class NumericalError(RuntimeError):
    """A Newton solve did not converge or a requested contact branch does not exist."""


def wrap_angle_rad(angle_rad: float) -> float:
    """Angle wrapped into (-pi, pi]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _cross(a: Vec, b: Vec) -> Vec:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rz(angle_rad: float) -> Vec:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Helicoid:
    """Involute helicoid (1.3): base radius R_b > 0 (mm) and C = axial advance per radian (mm/rad).

    C > 0 is right-handed, C < 0 left-handed, C = +-inf the spur (straight) limit.
    """

    base_radius_mm: float
    lead_mm_per_rad: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.base_radius_mm) and self.base_radius_mm > 0.0):
            raise ValueError(f"base_radius_mm must be finite and > 0, got {self.base_radius_mm!r}")
        if math.isnan(self.lead_mm_per_rad) or self.lead_mm_per_rad == 0.0:
            raise ValueError(f"lead_mm_per_rad must be non-zero (inf = spur), got {self.lead_mm_per_rad!r}")

    @property
    def inverse_lead_rad_per_mm(self) -> float:
        """1/C in rad/mm (signed zero for a spur)."""
        return 1.0 / self.lead_mm_per_rad

    @property
    def orientation(self) -> float:
        """+1 for right hand (and +inf), -1 for left hand (and -inf)."""
        return math.copysign(1.0, self.inverse_lead_rad_per_mm)

    def tau(self, p1: float, w_mm: float) -> float:
        """phi2 - phi1 at body parameters (p1, w): > 0 on side (5.4), < 0 on side (5.5), 0 at the cusp."""
        return w_mm * self.inverse_lead_rad_per_mm - p1

    def local(self, p1: float, w_mm: float) -> tuple[Vec, Vec, Vec, Vec, Vec, Vec, Vec, Vec]:
        """Body-frame point and derivatives at (p1, w).

        Returns (r, dr/dp1, dr/dw, u_hat, du_hat/dp1, d(dr/dw)/dp1, n, dn/dp1); n is the reference
        unit normal described in the module docstring.
        """
        rb, k = self.base_radius_mm, self.inverse_lead_rad_per_mm
        c, s = math.cos(p1), math.sin(p1)
        tau = w_mm * k - p1
        r = np.array([rb * (c - tau * s), rb * (s + tau * c), w_mm])
        u_hat = np.array([c, s, 0.0])
        du_hat = np.array([-s, c, 0.0])
        r_p1 = -rb * tau * u_hat
        r_w = np.array([-rb * k * s, rb * k * c, 1.0])
        r_w_p1 = np.array([-rb * k * c, -rb * k * s, 0.0])
        n_raw = _cross(u_hat, r_w)
        n_raw_p1 = _cross(du_hat, r_w) + _cross(u_hat, r_w_p1)
        norm = float(np.linalg.norm(n_raw))
        n = self.orientation * n_raw / norm
        n_p1 = self.orientation * (n_raw_p1 - n_raw * float(n_raw @ n_raw_p1) / norm**2) / norm
        return r, r_p1, r_w, u_hat, du_hat, r_w_p1, n, n_p1

    def normals(self, p1: NDArray[np.float64]) -> NDArray[np.float64]:
        """Reference unit normals (body frame) for an array of p1, shape (len(p1), 3)."""
        rb, k = self.base_radius_mm, self.inverse_lead_rad_per_mm
        c, s = np.cos(p1), np.sin(p1)
        u_hat = np.stack([c, s, np.zeros_like(c)], axis=-1)
        r_w = np.stack([-rb * k * s, rb * k * c, np.ones_like(c)], axis=-1)
        n_raw = np.cross(u_hat, r_w)
        return np.asarray(
            self.orientation * n_raw / np.linalg.norm(n_raw, axis=-1, keepdims=True), dtype=np.float64
        )


@dataclass(frozen=True)
class HelicoidPair:
    """S (``gear``, axis A = z) and S' (``tool``, axis A') at shaft angle Sigma and distance D (1.4)."""

    gear: Helicoid
    tool: Helicoid
    shaft_angle_rad: float
    center_distance_mm: float

    @property
    def tool_origin_mm(self) -> Vec:
        """O' = (D, 0, 0), the foot of the common perpendicular on A'."""
        return np.array([self.center_distance_mm, 0.0, 0.0])

    @property
    def tool_basis(self) -> Vec:
        """Columns (i', -j', k') in world coordinates: the right-handed body frame of S'."""
        c, s = math.cos(self.shaft_angle_rad), math.sin(self.shaft_angle_rad)
        return np.array([[-1.0, 0.0, 0.0], [0.0, -c, -s], [0.0, -s, c]])

    @property
    def tool_axis(self) -> Vec:
        """k' = -j sin Sigma + k cos Sigma."""
        return self.tool_basis[:, 2].copy()


@dataclass(frozen=True)
class Motion:
    """Rotations (rad, right-handed about +z / +z') and translations (mm along +z / +z') of S and S'."""

    theta_rad: float = 0.0
    u_mm: float = 0.0
    theta2_rad: float = 0.0
    u2_mm: float = 0.0

    def as_array(self) -> Vec:
        return np.array([self.theta_rad, self.u_mm, self.theta2_rad, self.u2_mm])


@dataclass(frozen=True, eq=False)
class Contact:
    """A solved pair of closest points (a contact when ``gap_mm`` is ~0).

    ``point_mm``/``point2_mm``: closest points on S / S' (world); ``normal``: reference normal of S
    there; ``normal2``: reference normal of S'; ``family``: sign of normal . k'; ``tau``/``tau2``:
    phi2 - phi1 on S / S' (which side of the base helix); ``phi1_world_rad``: p1 + theta (the
    paper's phi1 of the contacting generator in the fixed frame), ``phi1p_world_rad`` likewise.
    """

    pair: HelicoidPair
    z: Vec
    gap_mm: float
    point_mm: Vec
    point2_mm: Vec
    normal: Vec
    normal2: Vec
    family: int
    tau: float
    tau2: float
    phi1_world_rad: float
    phi1p_world_rad: float

    @property
    def motion(self) -> Motion:
        return Motion(*(float(v) for v in self.z[list(_MOTION)]))

    @property
    def midpoint_mm(self) -> Vec:
        return 0.5 * (self.point_mm + self.point2_mm)


def _system(pair: HelicoidPair, z: Vec) -> tuple[Vec, Vec]:
    """Residual E (5,) and Jacobian dE/dz (5, 9) of the closest-point/contact equations.

    E[0:3] = P'(q1, w2) - P(p1, w) - g n(p1);  E[3] = n'(q1) . A;  E[4] = n'(q1) . B, where A, B are
    the world tangent vectors u_hat and dr/dw of S.  E = 0 means P, P' are closest points with
    common normal n and signed gap g.
    """
    p1, w, q1, w2, g, th, u, th2, u2 = (float(v) for v in z)
    r, r_p1, r_w, a_hat, da_hat, r_w_p1, n, n_p1 = pair.gear.local(p1, w)
    rt, rt_q1, rt_w, _, _, _, nt, nt_q1 = pair.tool.local(q1, w2)
    ez = np.array([0.0, 0.0, 1.0])
    rot = _rz(th)
    basis2 = pair.tool_basis
    axis2 = basis2[:, 2]
    rot2 = basis2 @ _rz(th2)
    pos_rel = rot @ r  # P minus the point u*k on axis A
    pos = pos_rel + u * ez
    pos2_rel = rot2 @ rt
    pos2 = pair.tool_origin_mm + u2 * axis2 + pos2_rel
    nw, tan_a, tan_b = rot @ n, rot @ a_hat, rot @ r_w
    ntw = rot2 @ nt
    e = np.empty(5)
    e[0:3] = pos2 - pos - g * nw
    e[3] = ntw @ tan_a
    e[4] = ntw @ tan_b
    jac = np.zeros((5, 9))
    jac[0:3, Z_P1] = -(rot @ r_p1) - g * (rot @ n_p1)
    jac[3, Z_P1] = ntw @ (rot @ da_hat)
    jac[4, Z_P1] = ntw @ (rot @ r_w_p1)
    jac[0:3, Z_W] = -tan_b
    dntw = rot2 @ nt_q1
    jac[0:3, Z_Q1] = rot2 @ rt_q1
    jac[3, Z_Q1] = dntw @ tan_a
    jac[4, Z_Q1] = dntw @ tan_b
    jac[0:3, Z_W2] = rot2 @ rt_w
    jac[0:3, Z_GAP] = -nw
    jac[0:3, Z_TH] = -_cross(ez, pos_rel) - g * _cross(ez, nw)
    jac[3, Z_TH] = ntw @ _cross(ez, tan_a)
    jac[4, Z_TH] = ntw @ _cross(ez, tan_b)
    jac[0:3, Z_U] = -ez
    jac[0:3, Z_TH2] = _cross(axis2, pos2_rel)
    jac[3, Z_TH2] = _cross(axis2, ntw) @ tan_a
    jac[4, Z_TH2] = _cross(axis2, ntw) @ tan_b
    jac[0:3, Z_U2] = axis2
    return e, jac


def _newton(
    pair: HelicoidPair, z0: Vec, unknowns: tuple[int, ...], rows: tuple[int, ...] = (0, 1, 2, 3, 4)
) -> Vec:
    """Solve the rows of E(z) = 0 for the listed unknowns (len(rows) == len(unknowns)); raise if stuck."""
    z = z0.astype(np.float64, copy=True)
    cols, rws = list(unknowns), list(rows)
    previous = math.inf
    for _ in range(MAX_NEWTON_ITER):
        e, jac = _system(pair, z)
        worst = float(np.max(np.abs(e[rws])))
        # converged, or stagnating at round-off level
        if worst <= RESIDUAL_STOP or (worst <= RESIDUAL_TOL and worst > 0.25 * previous):
            return z
        previous = worst
        step = np.linalg.solve(jac[np.ix_(rws, cols)], -e[rws])
        z[cols] += step
        if float(np.max(np.abs(step))) <= STEP_TOL * (1.0 + float(np.max(np.abs(z[cols])))):
            break
    e, _ = _system(pair, z)
    worst = float(np.max(np.abs(e[rws])))
    if not worst <= RESIDUAL_TOL:
        raise NumericalError(f"Newton did not converge: residual {worst:.3e} for unknowns {unknowns}")
    return z


def _contact_from_z(pair: HelicoidPair, z: Vec) -> Contact:
    p1, w, q1, w2, g, th, u, th2, u2 = (float(v) for v in z)
    r, *_, n, _ = pair.gear.local(p1, w)
    rt, *_, nt, _ = pair.tool.local(q1, w2)
    rot, rot2 = _rz(th), pair.tool_basis @ _rz(th2)
    pos = rot @ r + np.array([0.0, 0.0, u])
    pos2 = pair.tool_origin_mm + u2 * pair.tool_axis + rot2 @ rt
    nw, ntw = rot @ n, rot2 @ nt
    return Contact(
        pair=pair,
        z=z.copy(),
        gap_mm=g,
        point_mm=pos,
        point2_mm=pos2,
        normal=nw,
        normal2=ntw,
        family=1 if float(nw @ pair.tool_axis) >= 0.0 else -1,
        tau=pair.gear.tau(p1, w),
        tau2=pair.tool.tau(q1, w2),
        phi1_world_rad=wrap_angle_rad(p1 + th),
        phi1p_world_rad=wrap_angle_rad(q1 + th2),
    )


def _state(
    motion: Motion, p1: float = 0.0, w: float = 0.0, q1: float = 0.0, w2: float = 0.0, g: float = 0.0
) -> Vec:
    return np.array([p1, w, q1, w2, g, *motion.as_array()])


def _direction_solutions(pair: HelicoidPair, motion: Motion, grid: int = 72) -> list[tuple[float, float]]:
    """Body generators (p1, q1) where the normals of S and S' are parallel (both signs), deduplicated.

    A coarse periodic grid of 1 - (n . n')^2 gives the candidates (local minima), Newton polishes them.
    """
    angles = np.linspace(-math.pi, math.pi, grid, endpoint=False)
    ng = pair.gear.normals(angles) @ _rz(motion.theta_rad).T
    nt = pair.tool.normals(angles) @ (pair.tool_basis @ _rz(motion.theta2_rad)).T
    f = 1.0 - (ng @ nt.T) ** 2
    is_min = np.ones_like(f, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min &= f <= np.roll(np.roll(f, di, axis=0), dj, axis=1)
    found: list[tuple[float, float]] = []
    for i, j in zip(*np.nonzero(is_min & (f < 0.1)), strict=True):
        z0 = _state(motion, p1=float(angles[i]), q1=float(angles[j]))
        try:
            z = _newton(pair, z0, (Z_P1, Z_Q1), rows=(3, 4))
        except (NumericalError, np.linalg.LinAlgError):
            continue
        p1, q1 = float(z[Z_P1]), float(z[Z_Q1])
        key = (wrap_angle_rad(p1), wrap_angle_rad(q1))
        if all(abs(wrap_angle_rad(key[0] - a)) + abs(wrap_angle_rad(key[1] - b)) > 1e-7 for a, b in found):
            found.append(key)
    return found


def _closest_points(pair: HelicoidPair, motion: Motion, p1: float, q1: float) -> Vec:
    """Closest points (and signed gap) for generators p1 of S and q1 of S' whose normals are parallel."""
    z = _state(motion, p1=p1, q1=q1)
    z = _newton(pair, z, (Z_W, Z_W2, Z_GAP), rows=(0, 1, 2))
    return _newton(pair, z, (Z_P1, Z_W, Z_Q1, Z_W2, Z_GAP))


def find_contacts(pair: HelicoidPair, motion: Motion = Motion(), solve_for: int = Z_TH2) -> list[Contact]:
    """All contact branches at ``motion``: for each common normal, rotate S' (``solve_for=Z_TH2``) or S
    (``Z_TH``) until the gap is zero.  Sorted by family (+1 first), then by phi1_world."""
    contacts = []
    for p1, q1 in _direction_solutions(pair, motion):
        z = _closest_points(pair, motion, p1, q1)
        z[Z_GAP] = 0.0
        z = _newton(pair, z, (Z_P1, Z_W, Z_Q1, Z_W2, solve_for))
        contacts.append(_contact_from_z(pair, z))
    contacts.sort(key=lambda c: (-c.family, c.phi1_world_rad))
    return contacts


def _advance(pair: HelicoidPair, z_from: Vec, target: Vec, unknowns: tuple[int, ...], depth: int = 0) -> Vec:
    """Continuation from z_from (a solution) to the prescribed motion values ``target`` (length 4,
    entries for unknown motion variables are initial guesses).  Euler predictor with the solver's
    Jacobian, Newton corrector, step split on failure."""
    fixed_motion = [m for m in _MOTION if m not in unknowns]
    delta = np.zeros(9)
    for m in fixed_motion:
        delta[m] = target[m - Z_TH] - z_from[m]
    rot_step = max(abs(delta[Z_TH]), abs(delta[Z_TH2]))
    if rot_step > MAX_ROTATION_STEP_RAD and depth < 30:
        half = z_from[list(_MOTION)] + 0.5 * (target - z_from[list(_MOTION)])
        mid = _advance(pair, z_from, half, unknowns, depth + 1)
        return _advance(pair, mid, target, unknowns, depth + 1)
    _, jac = _system(pair, z_from)
    cols = list(unknowns)
    pred = z_from + delta
    pred[cols] += np.linalg.solve(jac[:, cols], -(jac @ delta))
    try:
        return _newton(pair, pred, unknowns)
    except (NumericalError, np.linalg.LinAlgError):
        if depth >= 30 or rot_step < 1e-9:
            raise
    half = z_from[list(_MOTION)] + 0.5 * (target - z_from[list(_MOTION)])
    mid = _advance(pair, z_from, half, unknowns, depth + 1)
    return _advance(pair, mid, target, unknowns, depth + 1)


def gap_near(contact: Contact, motion: Motion) -> Contact:
    """Closest points and signed gap at a prescribed ``motion``, continued from ``contact``."""
    z = _advance(contact.pair, contact.z, motion.as_array(), (Z_P1, Z_W, Z_Q1, Z_W2, Z_GAP))
    return _contact_from_z(contact.pair, z)


def contact_near(contact: Contact, motion: Motion, solve_for: int = Z_TH2) -> Contact:
    """Re-establish contact at ``motion`` by solving the rotation ``solve_for`` (its value in
    ``motion`` is ignored: it is predicted from ``contact``)."""
    z = _advance(contact.pair, contact.z, motion.as_array(), (Z_P1, Z_W, Z_Q1, Z_W2, solve_for))
    return _contact_from_z(contact.pair, z)


def select_contact(
    pair: HelicoidPair, motion: Motion = Motion(), family: int = 1, branch: int = 0
) -> Contact:
    """The ``branch``-th contact (by phi1_world) of the given family at ``motion`` (S' rotated)."""
    candidates = [c for c in find_contacts(pair, motion) if c.family == family]
    if branch >= len(candidates):
        raise NumericalError(f"no contact branch {branch} of family {family:+d} ({len(candidates)} found)")
    return candidates[branch]


class ContactTracker:
    """S' brought into contact with S at ``motion`` (by rotating S'), then gaps at later motions.

    Each :meth:`gap_mm` call continues from the previous solution, so call it along a path with
    moderate steps (it sub-divides rotations above MAX_ROTATION_STEP_RAD itself).
    """

    def __init__(
        self, pair: HelicoidPair, motion: Motion = Motion(), family: int = 1, branch: int = 0
    ) -> None:
        self.initial = select_contact(pair, motion, family, branch)
        self.last = self.initial

    def gap_mm(self, motion: Motion) -> float:
        """Signed normal gap (P' - P) . n in mm at ``motion`` (absolute, not relative to the start)."""
        self.last = gap_near(self.last, motion)
        return self.last.gap_mm


def _pair(rb: float, c: float, rb2: float, c2: float, sigma_rad: float, d_mm: float) -> HelicoidPair:
    return HelicoidPair(Helicoid(rb, c), Helicoid(rb2, c2), sigma_rad, d_mm)


def gap(
    rb: float, c: float, rb2: float, c2: float, sigma_rad: float, d_mm: float, motion: Motion, near: Contact
) -> float:
    """Signed normal gap (mm) of S (R_b=rb, C=c) and S' (rb2, c2) at Sigma, D and ``motion``.

    ``near`` is a contact of the same pair (from :func:`select_contact` or a tracker) that picks the
    branch and seeds the solve; the motion is followed from ``near.motion`` in small steps.
    """
    pair = _pair(rb, c, rb2, c2, sigma_rad, d_mm)
    if pair != near.pair:
        raise ValueError("`near` belongs to another pair")
    return gap_near(near, motion).gap_mm


@dataclass(frozen=True, eq=False)
class RatioMeasurement:
    """Rotations of S (imposed) and of S' (solved for zero gap), and the contacts along the way."""

    thetas_rad: Vec
    thetas2_rad: Vec
    contacts: tuple[Contact, ...]

    @property
    def ratio(self) -> float:
        """Secant d(theta')/d(theta) over the whole travel."""
        return float(
            (self.thetas2_rad[-1] - self.thetas2_rad[0]) / (self.thetas_rad[-1] - self.thetas_rad[0])
        )

    @property
    def step_ratios(self) -> Vec:
        """d(theta')/d(theta) of every step: constant if the ratio is uniform."""
        return np.diff(self.thetas2_rad) / np.diff(self.thetas_rad)


def measure_ratio_run(
    pair: HelicoidPair, family: int = 1, branch: int = 0, travel_rad: float = 0.6, steps: int = 6
) -> RatioMeasurement:
    """Rotate S in ``steps`` equal steps over ``travel_rad``; at each step solve theta' for zero gap."""
    contact = select_contact(pair, Motion(), family, branch)
    contacts = [contact]
    for j in range(1, steps + 1):
        contact = contact_near(contact, Motion(theta_rad=travel_rad * j / steps))
        contacts.append(contact)
    thetas = np.array([c.motion.theta_rad for c in contacts])
    thetas2 = np.array([c.motion.theta2_rad for c in contacts])
    return RatioMeasurement(thetas, thetas2, tuple(contacts))


def measure_ratio(
    rb: float,
    c: float,
    rb2: float,
    c2: float,
    sigma_rad: float,
    d_mm: float,
    *,
    family: int = 1,
    branch: int = 0,
) -> float:
    """Measured omega'/omega = d(theta')/d(theta) of S' kept in contact with S (signed).

    S: base radius ``rb`` (mm), C = ``c`` (mm/rad, >0 right hand, +-inf spur); S' likewise ``rb2``,
    ``c2``; shaft angle ``sigma_rad`` and centre distance ``d_mm`` as in (1.4).  ``family`` +1 picks the
    paper's common normal (n . k' > 0), -1 the other one; raises NumericalError if it does not exist.
    """
    return measure_ratio_run(_pair(rb, c, rb2, c2, sigma_rad, d_mm), family, branch).ratio


# --------------------------------------------------------------------------------------------------
# Line of contact l and the base-cylinder tangent points on it
# --------------------------------------------------------------------------------------------------


def tangent_point_offsets_mm(contact: Contact) -> tuple[float, float]:
    """Signed positions along l (direction ``contact.normal``, origin the contact point) of the points
    where l comes closest to axis A and to axis A' (where l touches the base cylinders)."""
    pos, n = contact.midpoint_mm, contact.normal
    s_gear = -float(pos[:2] @ n[:2]) / float(n[:2] @ n[:2])
    axis2 = contact.pair.tool_axis
    rel = pos - contact.pair.tool_origin_mm
    rel_perp = rel - (rel @ axis2) * axis2
    n_perp = n - (n @ axis2) * axis2
    s_tool = -float(rel_perp @ n_perp) / float(n_perp @ n_perp)
    return s_gear, s_tool


def distance_to_axes_mm(pair: HelicoidPair, point_mm: Vec) -> tuple[float, float]:
    """Distances of a world point from axis A and from axis A'."""
    axis2 = pair.tool_axis
    rel = point_mm - pair.tool_origin_mm
    return float(np.hypot(point_mm[0], point_mm[1])), float(np.linalg.norm(rel - (rel @ axis2) * axis2))


# --------------------------------------------------------------------------------------------------
# Tooth thickness generated by a two-flank tool (paper Sec. 5)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GeneratedFlanks:
    """Rotations of the gear helicoid S that put its two flanks in contact with the tool at rest.

    ``alpha_a_rad``: rotation of the flank on side tau < 0 (5.5), the clockwise boundary of a gear
    tooth seen from +z; ``alpha_b_rad``: side tau > 0 (5.4), the counter-clockwise boundary.  The
    angular tooth thickness changes by the change of alpha_b - alpha_a.  ``contact_a``/``contact_b``
    are the contacts (inside the segment of l between the two base cylinders).
    """

    pair: HelicoidPair
    tool_rotations_rad: tuple[float, float]
    contact_a: Contact
    contact_b: Contact

    @property
    def alpha_a_rad(self) -> float:
        return self.contact_a.motion.theta_rad

    @property
    def alpha_b_rad(self) -> float:
        return self.contact_b.motion.theta_rad


def _on_segment(contact: Contact, margin: float = 0.02) -> tuple[bool, float]:
    """Is the contact strictly between the two tangent points of l? Also the segment midpoint offset."""
    s_gear, s_tool = tangent_point_offsets_mm(contact)
    lo, hi = min(s_gear, s_tool), max(s_gear, s_tool)
    pad = margin * (hi - lo)
    return lo + pad < 0.0 < hi - pad, 0.5 * (lo + hi)


def _tool_rotation_for(contact: Contact, tool_rotations_rad: tuple[float, float]) -> float:
    """Rotation of the tool flank that this contact touches: index 0 for tool side tau' < 0, 1 for > 0."""
    return tool_rotations_rad[1] if contact.tau2 > 0.0 else tool_rotations_rad[0]


def _flank_contact(pair: HelicoidPair, p1: float, q1: float, tool_rotation_rad: float) -> Contact:
    """Contact on the common normal with S generator p1 and S' generator q1 (S' at
    ``tool_rotation_rad``), found by rotating S, then moved to the segment of l between the base
    cylinders by choosing another turn of the tool's thread (the tool itself does not move)."""
    motion = Motion(theta2_rad=tool_rotation_rad)
    z = _closest_points(pair, motion, p1, q1)
    z[Z_GAP] = 0.0
    contact = _contact_from_z(pair, _newton(pair, z, (Z_P1, Z_W, Z_Q1, Z_W2, Z_TH)))
    for _ in range(6):
        inside, s_mid = _on_segment(contact)
        if inside:
            return contact
        # the next turn of the thread: generator q1 - 2 pi, same tool position
        z_next = contact.z.copy()
        z_next[Z_Q1] -= 2.0 * math.pi
        z_next = _newton(pair, z_next, (Z_P1, Z_W, Z_Q1, Z_W2, Z_TH))
        ds_per_turn = float(
            (_contact_from_z(pair, z_next).midpoint_mm - contact.midpoint_mm) @ contact.normal
        )
        turns = round(s_mid / ds_per_turn)
        alpha_per_turn = float(z_next[Z_TH] - contact.z[Z_TH])
        z_new = contact.z.copy()
        z_new[Z_Q1] -= 2.0 * math.pi * turns
        z_new[Z_TH] += alpha_per_turn * turns
        z_new[Z_P1] -= alpha_per_turn * turns
        contact = _contact_from_z(pair, _newton(pair, z_new, (Z_P1, Z_W, Z_Q1, Z_W2, Z_TH)))
    raise NumericalError("the segment of l between the base cylinders is shorter than one thread turn")


def generate_flanks(
    pair: HelicoidPair, tool_rotations_rad: tuple[float, float] = (0.0, 0.0), family: int = 1
) -> GeneratedFlanks:
    """Gear flanks generated by a tool at rest whose flank on side tau' < 0 is S' rotated by
    ``tool_rotations_rad[0]`` and whose flank on side tau' > 0 is S' rotated by ``tool_rotations_rad[1]``.

    For each of the two common normals of ``family``, the gear is rotated until it touches the tool
    flank found on that normal inside the segment of l between the base cylinders (the physical
    part of the line of action).  Raises NumericalError unless the two normals give opposite gear
    sides.
    """
    by_side: dict[bool, Contact] = {}
    for p1, q1 in _direction_solutions(pair, Motion()):
        probe = _flank_contact(pair, p1, q1, 0.0)
        if probe.family != family:
            continue
        rotation = _tool_rotation_for(probe, tool_rotations_rad)
        contact = _flank_contact(pair, p1, q1 - rotation, rotation)
        if (contact.tau2 > 0.0) != (probe.tau2 > 0.0) or (contact.tau > 0.0) != (probe.tau > 0.0):
            raise NumericalError("the tool flank offset moved the contact to another side")
        by_side[contact.tau > 0.0] = contact
    if set(by_side) != {False, True}:
        raise NumericalError(f"expected contacts on both gear sides, got sides {sorted(by_side)}")
    return GeneratedFlanks(pair, tool_rotations_rad, by_side[False], by_side[True])


def follow_flanks(flanks: GeneratedFlanks, new_pair: HelicoidPair, steps: int = 8) -> GeneratedFlanks:
    """The same two flank contacts continued to another shaft angle / centre distance (same gear and
    tool), by re-solving the gear rotation in ``steps`` small steps (no jumps between thread turns)."""
    old = flanks.pair
    contacts = []
    for contact in (flanks.contact_a, flanks.contact_b):
        z = contact.z.copy()
        for j in range(1, steps + 1):
            f = j / steps
            pair = replace(
                old,
                shaft_angle_rad=old.shaft_angle_rad + f * (new_pair.shaft_angle_rad - old.shaft_angle_rad),
                center_distance_mm=old.center_distance_mm
                + f * (new_pair.center_distance_mm - old.center_distance_mm),
            )
            z = _newton(pair, z, (Z_P1, Z_W, Z_Q1, Z_W2, Z_TH))
        contacts.append(_contact_from_z(new_pair, z))
    if (contacts[0].tau > 0.0) or not (contacts[1].tau > 0.0):
        raise NumericalError("a followed contact changed gear side")
    return GeneratedFlanks(new_pair, flanks.tool_rotations_rad, contacts[0], contacts[1])


def flank_angle_rad(helicoid: Helicoid, rotation_rad: float, side: int, radius_mm: float) -> float:
    """Polar angle (rad, about the own axis) where the flank on ``side`` (+1: tau > 0, -1: tau < 0) of
    ``helicoid`` rotated by ``rotation_rad`` crosses the circle of ``radius_mm`` in the plane w = 0.

    Found by Newton on |r(p1, 0)| = radius along the involute w = 0 (numerical, from (1.3)).
    """
    if radius_mm <= helicoid.base_radius_mm:
        raise ValueError(f"radius {radius_mm} mm is inside the base circle {helicoid.base_radius_mm} mm")
    p1 = -side * 1.0
    for _ in range(MAX_NEWTON_ITER):
        r, r_p1, *_ = helicoid.local(p1, 0.0)
        f = float(r @ r) - radius_mm**2
        step = -f / (2.0 * float(r @ r_p1))
        p1 += step
        if abs(step) < 1e-15:
            break
    r, *_ = helicoid.local(p1, 0.0)
    if side * helicoid.tau(p1, 0.0) <= 0.0 or abs(math.hypot(r[0], r[1]) - radius_mm) > 1e-9:
        raise NumericalError("involute point on the requested side not found")
    return math.atan2(r[1], r[0]) + rotation_rad


def angular_thickness_rad(flanks: GeneratedFlanks, radius_mm: float) -> float:
    """Angular thickness (rad, not reduced modulo the tooth pitch) of the gear tooth bounded by the
    generated flanks, at ``radius_mm`` in the transverse plane z = 0: angle of flank b minus angle of
    flank a."""
    gear = flanks.pair.gear
    return flank_angle_rad(gear, flanks.alpha_b_rad, +1, radius_mm) - flank_angle_rad(
        gear, flanks.alpha_a_rad, -1, radius_mm
    )


def measure_thickness_change(
    rb: float,
    c: float,
    rb2: float,
    c2: float,
    sigma_rad: float,
    d_mm: float,
    sigma_bar_rad: float,
    d_bar_mm: float,
    *,
    family: int = 1,
) -> float:
    """Measured change (rad, + = thicker) of the angular tooth thickness of the gear S (rb, c) generated
    by the tool S' (rb2, c2), when the setting goes from (sigma_rad, d_mm) to (sigma_bar_rad, d_bar_mm).

    ``family`` selects the common normals as in :func:`measure_ratio` (+1 for the paper's case, -1
    e.g. for a left-hand gear at Sigma = pi + lambda_p + lambda_p').  The change is the same at every
    radius (both flanks are rigidly rotated copies of S).
    """
    flanks = generate_flanks(_pair(rb, c, rb2, c2, sigma_rad, d_mm), family=family)
    moved = follow_flanks(flanks, _pair(rb, c, rb2, c2, sigma_bar_rad, d_bar_mm))
    return (moved.alpha_b_rad - moved.alpha_a_rad) - (flanks.alpha_b_rad - flanks.alpha_a_rad)


# --------------------------------------------------------------------------------------------------
# Test fixtures: textbook gear and hob data -> helicoid parameters (not formulas of the paper)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ToothedHelicoid:
    """An involute helicoid with a tooth count and its textbook pitch data (a test fixture).

    ``pitch_lead_angle_rad`` is the signed lead angle of the pitch helix (+ right hand):
    90 deg - helix angle for a gear, the lead angle gamma for a hob.
    """

    helicoid: Helicoid
    teeth: int
    pitch_radius_mm: float
    pitch_lead_angle_rad: float


def helical_gear(
    normal_module_mm: float,
    teeth: int,
    helix_angle_deg: float,
    hand: int,
    normal_pressure_angle_deg: float = 20.0,
) -> ToothedHelicoid:
    """Helical gear (hand +1 right, -1 left; helix angle 0 = spur, C = +-inf) from textbook data:
    r_p = m_n z / (2 cos beta), tan alpha_t = tan alpha_n / cos beta, R_b = r_p cos alpha_t,
    C = r_p / tan beta."""
    beta = math.radians(helix_angle_deg)
    alpha_t = math.atan(math.tan(math.radians(normal_pressure_angle_deg)) / math.cos(beta))
    r_p = normal_module_mm * teeth / (2.0 * math.cos(beta))
    lead = hand * r_p / math.tan(beta) if helix_angle_deg != 0.0 else hand * math.inf
    return ToothedHelicoid(Helicoid(r_p * math.cos(alpha_t), lead), teeth, r_p, hand * (math.pi / 2.0 - beta))


def involute_hob(
    normal_module_mm: float,
    starts: int,
    lead_angle_deg: float,
    hand: int,
    normal_pressure_angle_deg: float = 20.0,
) -> ToothedHelicoid:
    """Involute-helicoid hob (worm) from textbook data: r_p = m_n z0 / (2 sin gamma),
    tan alpha_t = tan alpha_n / sin gamma, R_b = r_p cos alpha_t, C = r_p tan gamma."""
    gamma = math.radians(lead_angle_deg)
    alpha_t = math.atan(math.tan(math.radians(normal_pressure_angle_deg)) / math.sin(gamma))
    r_p = normal_module_mm * starts / (2.0 * math.sin(gamma))
    return ToothedHelicoid(
        Helicoid(r_p * math.cos(alpha_t), hand * r_p * math.tan(gamma)), starts, r_p, hand * gamma
    )


def pitch_setting(gear: ToothedHelicoid, hob: ToothedHelicoid) -> HelicoidPair:
    """Textbook hobbing setting (shop practice, used only to choose test set-ups): D = r_p + r_p',
    Sigma = lambda_p + lambda_p' taken into (0, pi) (a left-hand gear then needs family -1)."""
    sigma = gear.pitch_lead_angle_rad + hob.pitch_lead_angle_rad
    if sigma <= 0.0:
        sigma += math.pi
    return HelicoidPair(gear.helicoid, hob.helicoid, sigma, gear.pitch_radius_mm + hob.pitch_radius_mm)
