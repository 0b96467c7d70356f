"""Shared gears, hobs and cached synthetic records for the inspection tests."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from hobsync.controller.inspect import InspectionParams
from hobsync.controller.inspect import synthetic as sy
from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob

#: a measuring resolution that keeps each inspection to a few seconds
FAST = InspectionParams(profile_points=7, helix_points=9)

HOB_RH = Hob(1, 2.0, 20.0, 50.0, 55.0, Hand.RIGHT, 80.0)

#: a quick pass for the tests of the readers and the checks: 50 ms cycles of a motion that
#: is linear in time (the envelope is exact all the same) at a coarse 2 mm/rev feed
QUICK = sy.PassSpec(cycle_s=0.05, feed_mm_per_rev=2.0)


def helical(hand: Hand = Hand.RIGHT, face_mm: float = 6.0) -> Gear:
    return Gear(2.0, 30, 20.0, hand, 20.0, face_mm)


def spur(face_mm: float = 20.0) -> Gear:
    return Gear(2.0, 30, 0.0, Hand.RIGHT, 20.0, face_mm)


@functools.cache
def ideal(
    gear: Gear, hob: Hob = HOB_RH, spec: sy.PassSpec | None = None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """An ideal record (cached: treat as read-only)."""
    return sy.ideal_record(gear, hob, spec or sy.PassSpec())
