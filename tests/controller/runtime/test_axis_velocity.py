"""The axis velocity the stop and actual-value coupling feed forward comes from fresh positions,
not from a drive velocity object that a lean PDO mapping sends only every 10th SYNC."""

import pytest

from hobsync.controller.config.profiles import builtin_dir, load_machine
from hobsync.controller.runtime.machine import Axis, axis_scale
from hobsync.drivers.base import Actuals


def make_axis() -> Axis:
    cfg = load_machine(builtin_dir("machines") / "generic-5axis-sim.toml").axes["B"]
    return Axis("B", cfg, None, axis_scale(cfg), 1.0, 0.0)  # type: ignore[arg-type]


def act(pos: int, vel: int, cycle: int, age: int = 0) -> Actuals:
    return Actuals(pos, vel, "OPERATION ENABLED", 0, cycle, age)


def test_velocity_from_fresh_positions() -> None:
    a = make_axis()
    a.update(act(1000, 7, 1), 0.002)
    assert a.act_vel_counts_per_s == 7  # no previous position: the drive's value
    a.update(act(1200, 0, 2), 0.002)  # the drive's (slow-TPDO) velocity is stale: 0
    assert a.act_vel_counts_per_s == pytest.approx(200 / 0.002)
    a.update(act(1200, 0, 3, age=1), 0.002)  # stale data: keep the last velocity
    assert a.act_vel_counts_per_s == pytest.approx(200 / 0.002)
    a.update(act(1800, 0, 5), 0.002)  # three cycles after the last fresh position
    assert a.act_vel_counts_per_s == pytest.approx(600 / 0.006)


def test_across_the_int32_wrap() -> None:
    a = make_axis()
    a.update(act(2**31 - 100, 0, 1), 0.002)
    a.update(act(-(2**31) + 100, 0, 2), 0.002)
    assert a.act_vel_counts_per_s == pytest.approx(200 / 0.002)
