"""Velocity jogs (the jog key an HMI holds): the axis runs while the request is repeated
within the keep-alive, brakes when the repeats end or a velocity of 0 comes, and stops at
its soft limit or outside the blank whatever the operator does.  All on the simulated
clock; positions are the simulated drives' actuals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.state import BadCommand, CommandRefused
from hobsync.controller.record.format import COUPLING_STATES
from hobsync.controller.runtime.operate import TIMEOUT_JOG_KEEPALIVE_S
from tests.helpers.control import in_cut, operate, rows_between
from tests.helpers.runtime import DATA

JOB = load_job(DATA / "spur.toml")
V_MM_PER_S = 5.0
REPEAT_S = 0.2  #: the HMI repeats the jog this often while the key is held


def _ready(c) -> bool:
    return c.jobs_ended > 0 and c.state.value == "ready" and c.runner.activity is None


class Key:
    """A jog key held for ``held_s`` of machine time: the request repeated every REPEAT_S.
    ``samples``: (machine time, commanded velocity, actual position) of the axis, per cycle."""

    def __init__(self, axis: str, velocity: float, held_s: float):
        self.axis, self.velocity, self.held_s = axis, velocity, held_s
        self.t0: float | None = None
        self.last = -1.0
        self.samples: list[tuple[float, float, float]] = []
        self.released_at: float | None = None

    def press(self, c) -> None:
        self.t0 = self.last = c.machine_time_s
        c.jog(self.axis, velocity=self.velocity)

    def holding(self, c) -> bool:
        """The step condition: repeats while held, samples, True once the axis stands."""
        t = c.machine_time_s
        self.samples.append((t, c.runner.ctx.motion[self.axis].v, c.rt.axes[self.axis].act))
        assert self.t0 is not None
        if t - self.t0 < self.held_s:
            if t - self.last >= REPEAT_S - 1e-9:
                self.last = t
                c.jog(self.axis, velocity=self.velocity)
            return False
        if self.released_at is None:
            self.released_at = self.last
        return c.runner.activity is None


def test_a_held_key_runs_the_axis_and_it_stops_after_the_keep_alive(tmp_path: Path) -> None:
    key = Key("X", V_MM_PER_S, held_s=1.0)
    seen: dict[str, float] = {}

    def press(c) -> None:
        seen["x0"] = c.rt.axes["X"].act
        key.press(c)

    run = operate(JOB, tmp_path, [(_ready, press), (key.holding, lambda c: None)])
    assert run.ctl.last_result["completed"] is True
    v = [s[1] for s in key.samples]
    assert max(v) == pytest.approx(V_MM_PER_S, rel=1e-6)  # at the asked speed, not above
    assert key.released_at is not None
    # it ran until the keep-alive of the last repeat ran out, then braked
    t_cruise_end = max(t for t, vel, _ in key.samples if vel >= V_MM_PER_S - 1e-9)
    assert t_cruise_end == pytest.approx(key.released_at + TIMEOUT_JOG_KEEPALIVE_S, abs=0.01)
    assert abs(key.samples[-1][1]) < 1e-9
    moved = key.samples[-1][2] - seen["x0"]
    # about v * (held + keep-alive): accel and braking ramps take a little off
    assert V_MM_PER_S * 1.2 < moved < V_MM_PER_S * (1.0 + TIMEOUT_JOG_KEEPALIVE_S + 0.1)
    kinds = [e["message"] for e in run.ctl.events_since(0) if e["kind"] == "jog"]
    assert any("not repeated within" in m for m in kinds), kinds


def test_velocity_zero_stops_the_jog_at_once(tmp_path: Path) -> None:
    seen: dict[str, float] = {}

    def press(c) -> None:
        c.jog("X", velocity=V_MM_PER_S)
        seen["t"] = c.machine_time_s

    def cruising(c) -> bool:
        return abs(c.runner.ctx.motion["X"].v - V_MM_PER_S) < 1e-9

    def release(c) -> None:
        seen["t_release"] = c.machine_time_s
        c.jog("X", velocity=0)

    def stood(c) -> bool:
        if c.runner.activity is None:
            seen["t_stand"] = c.machine_time_s
            return True
        return False

    operate(JOB, tmp_path, [(_ready, press), (cruising, release), (stood, lambda c: None)])
    # brakes on the X ramp (500 mm/s^2): far sooner than the keep-alive would
    assert seen["t_stand"] - seen["t_release"] < TIMEOUT_JOG_KEEPALIVE_S / 2


@pytest.mark.parametrize("direction", [+1, -1])
def test_a_velocity_jog_ends_at_the_soft_limit_or_outside_the_blank(tmp_path: Path, direction: int) -> None:
    """Held for longer than the travel: X stops at its soft limit (+) or outside the
    blank's tip (-), within the tolerance of the drive's actual, never beyond."""
    key = Key("X", direction * 40.0, held_s=30.0)
    seen: dict[str, float] = {}

    def press(c) -> None:
        seen["limit"] = c.rt.axes["X"].config.max_position if direction > 0 else c.runner.plan.x_touch
        key.press(c)

    def at_end(c) -> bool:
        key.holding(c)
        moved = any(abs(v) > 1.0 for _, v, _ in key.samples)
        return moved and c.runner.activity is None

    def refused_further(c) -> None:
        with pytest.raises(CommandRefused, match="end of its travel"):
            c.jog("X", velocity=direction * 1.0)
        c.jog("X", velocity=0)

    operate(JOB, tmp_path, [(_ready, press), (at_end, refused_further)])
    positions = [p for _, _, p in key.samples]
    end = max(positions) if direction > 0 else min(positions)
    assert end == pytest.approx(seen["limit"], abs=2e-3)
    assert (end - seen["limit"]) * direction < 2e-3  # never past it


def test_velocity_jog_rules(tmp_path: Path) -> None:
    why: dict[str, str] = {}

    def press(c) -> None:
        for args, kw, exc, match in [
            (("X",), {"velocity": float("nan")}, BadCommand, "finite"),
            (("X", 1.0), {"velocity": 1.0}, BadCommand, "one of them"),
            (("X",), {}, BadCommand, "one of them"),
            (("B",), {"velocity": 1.0}, CommandRefused, "does not jog"),
        ]:
            with pytest.raises(exc, match=match):
                c.jog(*args, **kw)
        c.jog("X", velocity=2.0)

    def jogging(c) -> bool:
        return c.runner.ctx.phase == "jog" and "X" in c.runner.ctx.jog_keepalive

    def while_jogging(c) -> None:
        for call, name in [
            (lambda: c.jog("X", velocity=-2.0), "reverse"),
            (lambda: c.start(unattended=True), "start"),
            (lambda: c.home(), "home"),
        ]:
            with pytest.raises(CommandRefused) as info:
                call()
            why[name] = info.value.reason
        c.jog("X", velocity=3.0)  # a repeat may change the speed
        c.stop()  # in ready: brakes the jogs

    operate(JOB, tmp_path, [(_ready, press), (jogging, while_jogging), (_ready, lambda c: None)])
    assert "velocity jog" in why["reverse"]
    assert "a jog is in progress" in why["start"] and "a jog is in progress" in why["home"]


def test_a_coupled_velocity_jog_of_z_in_a_feed_hold(tmp_path: Path) -> None:
    """Held in the cut, the Z key held for 0.4 s: Z runs up at the asked speed and stops
    after the keep-alive, the coupling engaged and the sync error in the fine window
    throughout (the table follows Z through the A' terms); resume finishes the job."""
    job = load_job(Path(__file__).parent / "data" / "helical-full.toml")
    key = Key("Z", 1.0, held_s=0.4)

    def jogged(c) -> bool:
        key.holding(c)
        ctx = c.runner.ctx
        return key.released_at is not None and ctx.jog is None and not ctx.jogging and ctx.feed_held

    run = operate(
        job,
        tmp_path,
        [
            (in_cut(0.5), lambda c: c.hold()),
            (lambda c: c.runner.ctx.feed_held, key.press),
            (jogged, lambda c: c.resume()),
        ],
    )
    assert run.ctl.last_result["completed"] is True
    arrays, _, events = run.record()
    rows = rows_between(arrays, events, "jog", "resume")
    i = np.flatnonzero(rows)
    d_z = arrays["act_Z"][i[-1]] - arrays["act_Z"][i[0]]
    assert 0.4 < d_z < 1.0 * (0.4 + TIMEOUT_JOG_KEEPALIVE_S + 0.05)
    assert max(v for _, v, _ in key.samples) == pytest.approx(1.0, rel=1e-6)
    assert (arrays["coupling"][rows] == COUPLING_STATES.index("engaged")).all()
    assert np.abs(arrays["sync_error_um"][rows]).max() < run.ctl.machine.monitor["sync_fine_um"]


def test_shutdown_brakes_a_running_jog_before_it_closes(tmp_path: Path) -> None:
    """The service shutting down (SIGTERM) while an HMI jogs: the jog brakes on its ramp
    (``stop``), it is not left to the keep-alive or to the drives being switched off."""
    import time

    from hobsync.controller.control.controller import MachineController
    from hobsync.controller.runtime.engine import PacedSimClock

    ctl = MachineController(JOB.machine, PacedSimClock(), record_dir=tmp_path)
    ctl.open()
    ctl.start_thread()
    try:

        def wait(cond, timeout_s: float = 60.0) -> None:
            t_end = time.monotonic() + timeout_s
            while not cond():
                assert time.monotonic() < t_end, ctl.status()
                time.sleep(0.01)

        assert ctl.load(JOB) == []
        wait(lambda: ctl.runner is not None and ctl.runner.job is JOB and ctl.state.value == "idle")
        ctl.home()
        wait(lambda: ctl.state.value == "ready" and ctl.runner.activity is None)
        ctl.jog("X", velocity=-V_MM_PER_S)  # X homes at its upper end: towards the work
        wait(lambda: "X" in ctl.runner.ctx.jog_keepalive)
    finally:
        ctl.shutdown(timeout_s=10.0)
    messages = [e["message"] for e in ctl.events_since(0) if e["kind"] == "jog"]
    assert "jog X stops" in messages, messages
    assert not any("not repeated within" in m for m in messages)
    assert abs(ctl.runner.ctx.motion["X"].v) < 1e-9
