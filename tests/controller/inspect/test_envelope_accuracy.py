"""The envelope itself: an ideal motion must cut the nominal gear to far below a micrometre.

Feed marks are real (the hob's finite diameter leaves scallops of about f^2 sin(a_n) / (4 d_a0)),
so exactness is checked where they vanish: a plunge (no axial feed) for a spur gear, and a fine
feed for a helical gear."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hobsync.controller.inspect import InspectionParams, inspect_arrays
from hobsync.controller.inspect import synthetic as sy
from hobsync.controller.inspect.envelope import Trajectory
from hobsync.controller.inspect.measure import measure_gear
from hobsync.controller.kinematics.helicoid import Gear, Hand
from hobsync.controller.kinematics.hobbing import hobbing_relation
from hobsync.controller.kinematics.shop import design_center_distance_mm
from tests.helpers.inspect_scenarios import HOB_RH, helical


def test_spur_plunge_is_exact() -> None:
    gear = Gear(2.0, 30, 0.0, Hand.RIGHT, 20.0, 2.0)
    rel = hobbing_relation(gear, HOB_RH)
    n_b = 500.0 / 60.0
    t = np.arange(0.0, 2.2 * 30 / n_b, 0.002)
    b = 2 * math.pi * n_b * t
    n = t.size
    traj = Trajectory(
        t,
        b,
        float(rel.k_b) * b,
        np.full(n, design_center_distance_mm(gear, HOB_RH)),
        np.zeros(n),
        np.full(n, gear.face_width_mm / 2),
        np.full(n, rel.swivel_angle_rad),
    )
    m = measure_gear(traj, gear, HOB_RH, InspectionParams(profile_points=9, helix_points=3))
    s = m.summary()
    assert m.teeth == 30 and s["hand"] == "spur"
    for flank in ("left", "right"):
        f = s["flanks"][flank]
        assert f["F_a"] < 1e-3 and f["f_pt"] < 1e-3 and f["F_p"] < 1e-3
    assert np.ptp(m.thickness_mm) < 1e-6
    assert s["thickness_mm"]["mean"] == pytest.approx(gear.normal_tooth_thickness_mm, abs=1e-6)
    assert s["span_mm"]["mean"] == pytest.approx(gear.span_mm(gear.span_teeth()), abs=1e-6)


def test_helical_fine_feed_is_nominal() -> None:
    gear = helical(face_mm=2.0)
    spec = sy.PassSpec(feed_mm_per_rev=0.2, overrun_mm=4.0, cycle_s=0.004)
    arrays, meta = sy.ideal_record(gear, HOB_RH, spec)
    ins = inspect_arrays(arrays, meta, InspectionParams(profile_points=7, helix_points=3))
    s = ins.measurement.summary()
    scallop_um = (
        1000 * spec.feed_mm_per_rev**2 * math.sin(gear.alpha_n_rad) / (4 * HOB_RH.outside_diameter_mm)
    )
    assert s["teeth"] == 30 and s["hand"] == "right"
    assert s["helix_angle_deg"] == pytest.approx(gear.helix_angle_deg, abs=1e-5)
    assert s["lead_mm"] == pytest.approx(gear.lead_mm, rel=1e-6)
    assert s["worst"]["F_a"] < 3 * scallop_um
    assert s["thickness_mm"]["mean"] == pytest.approx(
        gear.normal_tooth_thickness_mm, abs=2 * scallop_um / 1000
    )
    assert s["span_mm"]["mean"] == pytest.approx(gear.span_mm(gear.span_teeth()), abs=2 * scallop_um / 1000)
