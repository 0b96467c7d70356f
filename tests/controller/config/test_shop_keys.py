"""Profile keys as the shop has them: a spur gear needs no hand; a hob may be given by the
lead angle of its data sheet instead of its pitch diameter.  The JSON Schema agrees."""

from __future__ import annotations

import math
import tomllib

import jsonschema
import pytest

from hobsync.controller.config.loader import builtin_dir
from hobsync.controller.config.profiles import load_gear, load_hob
from hobsync.controller.config.schema import schema
from hobsync.controller.errors import ProfileError

GEAR = (
    '[gear]\nnormal_module_mm = 2.0\nteeth = 30\nhelix_angle_deg = {beta}\n{hand}'
    "normal_pressure_angle_deg = 20.0\nface_width_mm = 10.0\n"
)
HOB = (
    "[hob]\nstarts = 2\nnormal_module_mm = 2.0\nnormal_pressure_angle_deg = 20.0\n{size}"
    'outside_diameter_mm = 70.0\nhand = "right"\nlength_mm = 80.0\n'
)


def _schema_ok(kind: str, text: str) -> bool:
    return jsonschema.Draft202012Validator(schema(kind)).is_valid(tomllib.loads(text))


def test_a_spur_gear_needs_no_hand(tmp_path) -> None:
    p = tmp_path / "g.toml"
    p.write_text(GEAR.format(beta=0.0, hand=""))
    assert load_gear(p).is_spur and _schema_ok("gear", p.read_text())


def test_a_helical_gear_needs_its_hand(tmp_path) -> None:
    p = tmp_path / "g.toml"
    p.write_text(GEAR.format(beta=15.0, hand=""))
    with pytest.raises(ProfileError) as e:
        load_gear(p)
    assert "gear.hand: required for a helical gear (helix_angle_deg 15)" in str(e.value)
    assert not _schema_ok("gear", p.read_text())
    p.write_text(GEAR.format(beta=15.0, hand='hand = "left"\n'))
    assert load_gear(p).hand.value == "left" and _schema_ok("gear", p.read_text())


def test_a_hob_by_its_data_sheets_lead_angle(tmp_path) -> None:
    p = tmp_path / "h.toml"
    gamma_deg = 3.5
    p.write_text(HOB.format(size=f"lead_angle_deg = {gamma_deg}\n"))
    hob = load_hob(p)
    assert hob.pitch_diameter_mm == pytest.approx(2 * 2.0 / math.sin(math.radians(gamma_deg)))
    assert math.degrees(hob.lead_angle_rad) == pytest.approx(gamma_deg)
    assert _schema_ok("hob", p.read_text())


def test_a_hob_needs_a_size(tmp_path) -> None:
    p = tmp_path / "h.toml"
    p.write_text(HOB.format(size=""))
    with pytest.raises(ProfileError) as e:
        load_hob(p)
    assert "hob.pitch_diameter_mm: give hob.pitch_diameter_mm or hob.lead_angle_deg" in str(e.value)
    assert not _schema_ok("hob", p.read_text())


def test_a_lead_angle_that_makes_the_hob_too_big(tmp_path) -> None:
    p = tmp_path / "h.toml"
    p.write_text(HOB.format(size="lead_angle_deg = 1.0\n"))  # d0 = 229 mm > d_a0 70 mm
    with pytest.raises(ProfileError) as e:
        load_hob(p)
    rule = "hob.outside_diameter_mm: must be larger than d0 = 229.1948 mm (from hob.lead_angle_deg)"
    assert rule in str(e.value)


def test_the_job_schema_has_the_shift_table() -> None:
    base = tomllib.loads((builtin_dir("jobs") / "example-quick.toml").read_text())
    ok = {**base, "shift": {"strategy": "per_part", "step_mm": 2.0}}
    assert jsonschema.Draft202012Validator(schema("job")).is_valid(ok)
    bad = {**base, "shift": {"strategy": "sideways"}}
    assert not jsonschema.Draft202012Validator(schema("job")).is_valid(bad)
