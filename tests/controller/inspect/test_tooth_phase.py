"""The tooth phase against the commanded motion is the mean shift of both boundaries of
every tooth space: a thickness change (an X offset) leaves it at zero, a rotation of the
table moves it by r_p times the angle."""

from __future__ import annotations

import math

import pytest

from hobsync.controller.inspect import Inspection, inspect_arrays
from tests.helpers.inspect_scenarios import FAST, helical, ideal


@pytest.fixture(scope="module")
def exact() -> Inspection:
    return inspect_arrays(*ideal(helical()), FAST)


def test_an_x_offset_changes_the_thickness_not_the_phase(exact: Inspection) -> None:
    arrays, meta = ideal(helical())
    moved = dict(arrays, act_X=arrays["act_X"] + 0.020)  # the hob 20 um further out than commanded
    s = inspect_arrays(moved, meta, FAST).measurement.summary()
    s0 = exact.measurement.summary()
    # about 2 x 20 um x tan(alpha_n) thicker: clearly visible
    assert s["thickness_mm"]["mean"] - s0["thickness_mm"]["mean"] > 0.010
    # only one boundary's shift would report half the thickness change as a phase (~7 um)
    assert abs(s["phase_vs_command_um"]) < 0.05


def test_a_rotation_of_the_table_is_a_pure_phase(exact: Inspection) -> None:
    gear = helical()
    arrays, meta = ideal(gear)
    lag_deg = 0.01
    lagging = dict(arrays, act_C=arrays["act_C"] - lag_deg)  # the table lags the command
    s = inspect_arrays(lagging, meta, FAST).measurement.summary()
    # the teeth are cut lag further on (+theta), as a latency cuts them
    expected_um = gear.pitch_radius_mm * math.radians(lag_deg) * 1000.0
    assert s["phase_vs_command_um"] == pytest.approx(expected_um, rel=1e-3)
    assert s["thickness_mm"]["mean"] == pytest.approx(
        exact.measurement.summary()["thickness_mm"]["mean"], abs=1e-5
    )
