"""The setup sheet: every number the operator and the controller need for one gear/hob
pair, as a JSON-ready dict (mm and degrees; a spur gear's infinite lead is ``None``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .helicoid import Gear, Hob
from .hobbing import FeedDirection, Method, hob_rotation_sign, hobbing_relation
from .mesh import contact_ratio
from .shop import (
    backlash_gear_rad,
    design_center_distance_mm,
    generated_thickness,
    infeed_from_span_mm,
    resharpened_hob,
    thickness_change_mm,
)

#: shaft-angle error used for the "wrong swivel" example row, deg
EXAMPLE_SIGMA_ERROR_DEG = 1.0
#: centre-distance change used for the backlash example row, mm
EXAMPLE_DELTA_D_MM = 0.01
#: span error used for the infeed-correction example row, mm
EXAMPLE_SPAN_ERROR_MM = 0.02
#: radial stock ground off the hob for the resharpened-hob example row, mm
EXAMPLE_RESHARPEN_MM = 0.5


def _deg(x: float) -> float:
    return math.degrees(x)


def _lead(x: float) -> float | None:
    return None if math.isinf(x) else x


def _gear_section(gear: Gear, k_span: int) -> dict[str, Any]:
    g = gear.helicoid
    return {
        "teeth": gear.teeth,
        "hand": "spur" if gear.is_spur else gear.hand.value,
        "pitch_radius_mm": gear.pitch_radius_mm,
        "base_radius_mm": gear.base_radius_mm,
        "tip_radius_mm": gear.tip_radius_mm,
        "root_radius_mm": gear.root_radius_mm,
        "lead_mm": _lead(gear.lead_mm),
        "c_mm_per_rad": _lead(g.c_mm_per_rad),
        "transverse_module_mm": gear.transverse_module_mm,
        "transverse_pressure_angle_deg": _deg(gear.transverse_pressure_angle_rad),
        "base_lead_angle_deg": _deg(g.base_lead_angle_rad),
        "pitch_lead_angle_deg": _deg(gear.pitch_lead_angle_rad),
        "base_helix_angle_deg": _deg(g.base_helix_angle_rad),
        "normal_tooth_thickness_mm": gear.normal_tooth_thickness_mm,
        "span_teeth": k_span,
        "span_mm": gear.span_mm(k_span),
    }


def _hob_section(hob: Hob) -> dict[str, Any]:
    t = hob.helicoid
    return {
        "starts": hob.starts,
        "hand": hob.hand.value,
        "lead_mm": hob.lead_mm,
        "c_mm_per_rad": t.c_mm_per_rad,
        "lead_angle_deg": _deg(hob.lead_angle_rad),
        "base_radius_mm": hob.base_radius_mm,
        "base_lead_angle_deg": _deg(t.base_lead_angle_rad),
        "transverse_pressure_angle_deg": _deg(hob.transverse_pressure_angle_rad),
    }


@dataclass(frozen=True)
class ShopInputs:
    """The shop's own values for the Sec. 5 rows; None: the row shows the example value
    (:data:`EXAMPLE_DELTA_D_MM` ...) and says it is an example."""

    center_distance_change_mm: float | None = None  #: dD of a backlash question
    span_measured_mm: float | None = None  #: a measured span W_k, over the sheet's k teeth
    shaft_angle_error_deg: float | None = None  #: a swivel set wrong by this much
    resharpened_od_mm: float | None = None  #: the hob's outside diameter after sharpening


def _shop_section(
    gear: Gear, hob: Hob, shaft_angle_rad: float, d: float, k_span: int, given: ShopInputs
) -> dict[str, Any]:
    """The Sec. 5 answers for the shop's values (or the examples): backlash from a change of
    centre distance, the infeed from a measured span, a wrong shaft angle, a resharpened
    hob.  Each row says whether its input is the shop's (``example: false``)."""
    dd = given.center_distance_change_mm
    dd_mm = EXAMPLE_DELTA_D_MM if dd is None else dd
    span = given.span_measured_mm
    span_mm = gear.span_mm(k_span) + EXAMPLE_SPAN_ERROR_MM if span is None else span
    sigma = given.shaft_angle_error_deg
    sigma_deg = EXAMPLE_SIGMA_ERROR_DEG if sigma is None else sigma
    od = given.resharpened_od_mm
    od_mm = hob.outside_diameter_mm - 2 * EXAMPLE_RESHARPEN_MM if od is None else od
    wrong = generated_thickness(gear, hob, shaft_angle_rad + math.radians(sigma_deg), d)
    right = generated_thickness(gear, hob, shaft_angle_rad, d)
    backlash = backlash_gear_rad(gear, hob, dd_mm)
    rs = resharpened_hob(gear, hob, od_mm)
    return {
        "backlash": {
            "example": dd is None,
            "delta_center_distance_mm": dd_mm,
            "gear_rotation_rad": backlash,
            "normal_thickness_change_mm": thickness_change_mm(gear, backlash),
        },
        "infeed_from_span": {
            "example": span is None,
            "span_teeth": k_span,
            "span_measured_mm": span_mm,
            "span_error_mm": span_mm - gear.span_mm(k_span),
            "infeed_correction_mm": infeed_from_span_mm(gear, span_mm),
        },
        "wrong_shaft_angle": {
            "example": sigma is None,
            "shaft_angle_error_deg": sigma_deg,
            "normal_thickness_change_mm": wrong.normal_thickness_mm - right.normal_thickness_mm,
            "profile": "involute of the same base cylinder; ratio unchanged",
        },
        "resharpened_hob": {
            "example": od is None,
            "new_outside_diameter_mm": rs.new_outside_diameter_mm,
            "new_pitch_diameter_mm": rs.new_pitch_diameter_mm,
            "lead_angle_deg": _deg(rs.lead_angle_rad),
            "old_lead_angle_deg": _deg(rs.old_lead_angle_rad),
            "ratio_unchanged": rs.ratio_unchanged,
            "recommended_shaft_angle_deg": abs(_deg(rs.recommended_shaft_angle_rad)),
            "recommended_swivel_angle_deg": _deg(rs.recommended_swivel_angle_rad),
            "recommended_center_distance_mm": rs.recommended_center_distance_mm,
            "unchanged_sigma_center_distance_mm": rs.unchanged_sigma_center_distance_mm,
            "unchanged_sigma_thickness_error_mm": rs.unchanged_sigma_thickness_error_mm,
        },
    }


def setup_sheet(
    gear: Gear,
    hob: Hob,
    *,
    method: Method = Method.CLIMB,
    feed: FeedDirection = FeedDirection.DOWN,
    shop: ShopInputs | None = None,
) -> dict[str, Any]:
    rel = hobbing_relation(gear, hob)
    pp = rel.pitch
    d = design_center_distance_mm(gear, hob)
    cr = contact_ratio(
        gear.helicoid,
        hob.helicoid,
        rel.shaft_angle_rad,
        gear.teeth,
        work_tip_radius_mm=gear.tip_radius_mm,
        tool_tip_radius_mm=hob.tip_radius_mm,
        work_face_width_mm=gear.face_width_mm,
        tool_length_mm=hob.length_mm,
    )
    b_sign = hob_rotation_sign(method, feed)
    k_span = gear.span_teeth()
    table_sign = (1 if rel.k_b > 0 else -1) * b_sign
    return {
        "ratio": {
            "exact": f"{rel.k_b.numerator}/{rel.k_b.denominator}",
            "value": float(rel.k_b),
            "meaning": "table C revolutions per hob B revolution, machine senses (docs/sign-conventions.md)",
            "eq_1_11": rel.ratio_1_11,
            "teeth_over_starts": gear.teeth / hob.starts,
        },
        "differential_rad_per_mm": rel.k_z_rad_per_mm,
        "shift_rad_per_mm": rel.k_y_rad_per_mm,
        "shaft_angle_deg": abs(_deg(rel.shaft_angle_rad)),
        "shaft_angle_signed_deg": _deg(rel.shaft_angle_rad),
        "swivel_angle_deg": _deg(rel.swivel_angle_rad),
        "center_distance_mm": d,
        "pitch_point_center_distance_mm": pp.center_distance_mm,
        "contact_case": rel.case.value,
        "contact_theorem": rel.case.theorem,
        "normal_base_pitch_mm": gear.normal_base_pitch_mm,
        "hob_normal_base_pitch_mm": hob.normal_base_pitch_mm,
        "contact_length_needed_mm": gear.normal_base_pitch_mm,
        "contact_ratio": cr,
        "common_normal": list(pp.n),
        "phi1_deg": _deg(pp.phi1_rad),
        "phi1_hob_deg": _deg(pp.phi1_tool_rad),
        "method": method.value,
        "feed_direction": feed.value,
        "hob_rotation": "positive" if b_sign > 0 else "negative",
        "table_rotation": "positive" if table_sign > 0 else "negative",
        "gear": _gear_section(gear, k_span),
        "hob": _hob_section(hob),
        "shop": _shop_section(gear, hob, rel.shaft_angle_rad, d, k_span, shop or ShopInputs()),
    }
