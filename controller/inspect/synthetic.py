"""Synthetic run records from the kinematics core, with deliberate errors.

An *ideal* record is one axial pass at full depth: the hob (design centre distance,
design swivel) feeds along Z over the face plus its contact half-length at each end while
the table follows the position form of Theorem A' exactly::

    C = K_B B + K_Y Y + K_Z Z        (hobbing_relation; rad, mm)

with the hob's sense from :func:`~hobsync.controller.kinematics.hobbing.hob_rotation_sign`
and the feed ``v_Z = feed x table rev/s``, like the sequencer.  Commanded and actual
positions are equal; the error functions below change the actual (or both) the way a
machine fault would, and are what the inspection tests must find and size.

Units in the arrays: B, C, A in degrees (unwrapped), X, Y, Z in mm, t in s.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hobsync.controller.kinematics.helicoid import Gear, Hob
from hobsync.controller.kinematics.hobbing import FeedDirection, Method, hob_rotation_sign, hobbing_relation
from hobsync.controller.kinematics.shop import design_center_distance_mm

#: the table encoder of the built-in simulated machine: counts per motor rev, worm reduction
TABLE_COUNTS_PER_MOTOR_REV = 1_048_576
TABLE_REDUCTION = (90, 1)


@dataclass(frozen=True)
class PassSpec:
    """One synthetic axial pass."""

    feed_mm_per_rev: float = 1.0  #: axial feed per work revolution
    hob_speed_rpm: float = 500.0
    method: Method = Method.CLIMB
    feed_direction: FeedDirection = FeedDirection.DOWN
    cycle_s: float = 0.002
    center_distance_mm: float | None = None  #: default: design (shop.design_center_distance_mm)
    shift_mm: float = 0.0  #: hob shift Y during the pass
    face_z0_mm: float = 0.0  #: the face runs from face_z0 to face_z0 + b (table side first)
    overrun_mm: float | None = None  #: beyond each face end; default: contact half-length + 1 mm
    k_z_sign: int = 1  #: -1 flips the helical differential (a deliberate error)
    #: crowning as the plan's X(Z) sets it (config/plan.py ``x_profile``): X less
    #: C / tan(alpha_n) (2 (Z - mid-face) / b)^2; unlike the plan the parabola is not clamped
    #: at the face ends, so that the hand formula holds out to them (inside the face they agree)
    crowning_um: float = 0.0
    #: diagonal hobbing: Y = shift + k (Z - Z_start), the table following K_Y Y
    diagonal_shift_per_feed: float = 0.0


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    return obj


def gear_meta(gear: Gear) -> dict[str, Any]:
    """The gear as the runtime writes it into a record (profile keys)."""
    d = _plain(gear)
    d["tip_diameter_mm"] = 2 * gear.tip_radius_mm
    d["root_diameter_mm"] = 2 * gear.root_radius_mm
    return d


def hob_meta(hob: Hob) -> dict[str, Any]:
    return _plain(hob)


def table_counts_per_rev() -> int:
    return TABLE_COUNTS_PER_MOTOR_REV * TABLE_REDUCTION[0] // TABLE_REDUCTION[1]


def ideal_record(
    gear: Gear, hob: Hob, spec: PassSpec = PassSpec()
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and meta of an ideal pass (see the module docstring)."""
    rel = hobbing_relation(gear, hob)
    a = rel.swivel_angle_rad
    x = design_center_distance_mm(gear, hob) if spec.center_distance_mm is None else spec.center_distance_mm
    depth = gear.tip_radius_mm + hob.tip_radius_mm - x
    if spec.overrun_mm is None:
        h = max(depth, 0.0)
        overrun = math.sqrt(h * (hob.outside_diameter_mm - h)) / math.cos(a) + 1.0
    else:
        overrun = spec.overrun_mm
    b_sign = hob_rotation_sign(spec.method, spec.feed_direction)
    w_b = b_sign * spec.hob_speed_rpm / 60.0 * 2.0 * math.pi
    table_rev_per_s = abs(float(rel.k_b)) * spec.hob_speed_rpm / 60.0
    v_z = spec.feed_direction.sign * spec.feed_mm_per_rev * table_rev_per_s
    z_lo, z_hi = spec.face_z0_mm - overrun, spec.face_z0_mm + gear.face_width_mm + overrun
    z_start = z_hi if v_z < 0 else z_lo
    duration = (z_hi - z_lo) / abs(v_z)
    n = math.ceil(duration / spec.cycle_s) + 1
    t = np.arange(n) * spec.cycle_s
    b = w_b * t
    z = z_start + v_z * t
    y = spec.shift_mm + spec.diagonal_shift_per_feed * (z - z_start)
    u = 2.0 * (z - spec.face_z0_mm - gear.face_width_mm / 2.0) / gear.face_width_mm
    x_z = x - spec.crowning_um / 1000.0 / math.tan(gear.alpha_n_rad) * u * u
    c = float(rel.k_b) * b + rel.k_y_rad_per_mm * y + spec.k_z_sign * rel.k_z_rad_per_mm * z
    arrays: dict[str, np.ndarray] = {"t_s": t}
    for name, v in (("B", np.degrees(b)), ("C", np.degrees(c)), ("X", x_z), ("Y", y), ("Z", z)):
        arrays[f"cmd_{name}"] = v
        arrays[f"act_{name}"] = v.copy()
    arrays["sync_error_um"] = np.zeros(n)
    meta = {
        "gear": gear_meta(gear),
        "hob": hob_meta(hob),
        "job": {
            "name": "synthetic pass",
            "method": spec.method.value,
            "feed_direction": spec.feed_direction.value,
            "cuts": [
                {
                    "name": "synthetic",
                    "depth_mm": depth,
                    "feed_mm_per_rev": spec.feed_mm_per_rev,
                    "hob_speed_rpm": spec.hob_speed_rpm,
                }
            ],
            "face_z0_mm": spec.face_z0_mm,
            "crowning_um": spec.crowning_um,
            "diagonal_shift_per_feed": spec.diagonal_shift_per_feed,
        },
        "machine": {
            "name": "synthetic",
            "axes": {"C": {"counts_per_rev": TABLE_COUNTS_PER_MOTOR_REV, "reduction": list(TABLE_REDUCTION)}},
        },
        "cycle_s": spec.cycle_s,
        "swivel_deg": math.degrees(a),
        "k_b": str(rel.k_b),
        "synthetic": {"k_z_sign": spec.k_z_sign},
    }
    return arrays, meta


# -- deliberate errors (each returns new arrays; the input is not changed) -------------------
def with_ratio_error(arrays: dict[str, np.ndarray], counts_per_hob_rev: float = 1.0) -> dict[str, np.ndarray]:
    """The table gains ``counts_per_hob_rev`` table-encoder counts per hob revolution
    (a ratio numerator off by one count): commanded and actual both (the controller's error)."""
    out = dict(arrays)
    b = arrays["act_B"]
    extra_deg = (b - b[0]) / 360.0 * counts_per_hob_rev * 360.0 / table_counts_per_rev()
    for p in ("cmd", "act"):
        out[f"{p}_C"] = arrays[f"{p}_C"] + extra_deg
    return out


def with_eccentric_table(
    arrays: dict[str, np.ndarray], swivel_deg: float, eccentricity_mm: float, phase_deg: float = 0.0
) -> dict[str, np.ndarray]:
    """The part's axis runs ``eccentricity_mm`` off the table axis, at table angle
    ``phase_deg``.  Seen from the part's own axis (where the inspection measures), the hob
    moves by ``-e (cos, sin)(C + phase)``: radially through X, tangentially through Y
    along the hob axis with Z compensating its axial part.  Only the actuals change."""
    out = dict(arrays)
    u = np.radians(arrays["act_C"] + phase_deg)
    a = math.radians(swivel_deg)
    dy = -eccentricity_mm * np.sin(u)
    out["act_X"] = arrays["act_X"] - eccentricity_mm * np.cos(u)
    out["act_Y"] = arrays["act_Y"] + dy / math.cos(a)
    out["act_Z"] = arrays["act_Z"] - dy * math.tan(a)
    return out


def with_latency(arrays: dict[str, np.ndarray], axis: str, latency_s: float) -> dict[str, np.ndarray]:
    """Axis ``axis`` reaches each commanded position ``latency_s`` late (actual only)."""
    out = dict(arrays)
    t = arrays["t_s"]
    cmd = arrays[f"cmd_{axis}"]
    slope0 = (cmd[1] - cmd[0]) / (t[1] - t[0])
    late = t - latency_s
    out[f"act_{axis}"] = np.where(late >= t[0], np.interp(late, t, cmd), cmd[0] + slope0 * (late - t[0]))
    return out


def with_swivel_error(meta: dict[str, Any], error_deg: float) -> dict[str, Any]:
    """The swivel A was set ``error_deg`` off the setup sheet's angle (and recorded so)."""
    out = dict(meta)
    out["swivel_deg"] = meta["swivel_deg"] + error_deg
    return out
