"""The axis velocity the stop and actual-value coupling feed forward comes from fresh positions,
not from a drive velocity object that a lean PDO mapping sends only every 10th SYNC."""

from types import SimpleNamespace

import pytest

from hobsync.controller.config.profiles import builtin_dir, load_machine
from hobsync.controller.runtime.machine import Axis, axis_scale
from hobsync.drivers.base import Actuals, Lifecycle


def make_axis(state: Lifecycle = Lifecycle.ACTIVE) -> Axis:
    cfg = load_machine(builtin_dir("machines") / "generic-5axis-sim.toml").axes["B"]
    drive = SimpleNamespace(state=state)  # only its lifecycle is read
    return Axis("B", cfg, drive, axis_scale(cfg), 1.0, 0.0)  # type: ignore[arg-type]


def act(pos: int, vel: int, cycle: int, age: int = 0) -> Actuals:
    return Actuals(pos, vel, "OPERATION ENABLED", 0, cycle, age)


def test_velocity_from_fresh_positions() -> None:
    a = make_axis()
    a.update(act(1000, 7, 1), 0.002)
    assert a.act_vel_counts_per_s == 7  # no previous position: the drive's value
    a.update(act(1200, 0, 2), 0.002)  # the drive's (slow-TPDO) velocity is stale: 0
    assert a.act_vel_counts_per_s == pytest.approx(200 / 0.002)
    a.cmd_counts, a.cmd_vel_counts_per_s = 1400, 1e5
    a.update(act(1200, 0, 3, age=1), 0.002)  # stale data of a drive we command: our command
    assert a.estimated and a.act_counts == 1400 and a.act_vel_counts_per_s == 1e5
    a.update(act(1800, 0, 5), 0.002)  # three cycles after the last fresh position
    assert a.act_vel_counts_per_s == pytest.approx(600 / 0.006)


def test_across_the_int32_wrap() -> None:
    a = make_axis()
    a.update(act(2**31 - 100, 0, 1), 0.002)
    a.update(act(-(2**31) + 100, 0, 2), 0.002)
    assert a.act_vel_counts_per_s == pytest.approx(200 / 0.002)


def test_stale_data_of_a_drive_stopping_on_its_own_is_its_ramp() -> None:
    """A faulted drive that stops on its own stop ramp and sends nothing: the position is
    dead-reckoned along that ramp from the last fresh position and speed, never frozen."""
    a = make_axis(Lifecycle.FAULT)
    a.update(act(0, 0, 1), 0.002)
    a.update(act(2000, 0, 2), 0.002)  # 1e6 counts/s
    a.stop_decel_counts_per_s2 = 10**7  # stands still after 0.1 s, 5e4 counts on
    # it answered no more once it began to stop: 50 ms of ramp from its last answer
    a.update(act(2000, 0, 27, age=25), 0.002)
    assert a.estimated
    assert a.act_vel_counts_per_s == pytest.approx(5e5)
    assert a.act_counts == pytest.approx(2000 + 1e6 * 0.05 - 1e7 * 0.05**2 / 2, abs=1)
    a.update(act(2000, 0, 202, age=200), 0.002)  # long after standstill: at rest
    assert a.act_vel_counts_per_s == pytest.approx(0.0)
    assert a.act_counts == pytest.approx(2000 + 1e6**2 / (2 * 1e7), abs=1)
