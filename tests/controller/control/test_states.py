"""The controller's state machine: the command table, refusals with a reason (never a
silent queue), the emergency stop and the reset after it, a fault that must be reset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.state import LEGAL, CommandRefused, State, check_legal, state_of
from hobsync.controller.record.format import COUPLING_STATES
from tests.helpers.control import in_cut, operate, state_is
from tests.helpers.runtime import DATA

JOB = load_job(DATA / "spur.toml")


@pytest.mark.parametrize("command", sorted(LEGAL))
def test_every_command_is_refused_outside_its_states_with_the_legal_ones_named(command: str) -> None:
    for state in State:
        if state in LEGAL[command]:
            check_legal(command, state)
            continue
        with pytest.raises(CommandRefused) as info:
            check_legal(command, state)
        assert info.value.state is state
        for legal in LEGAL[command]:
            assert legal.value in info.value.reason


def test_the_table_is_what_an_operator_expects() -> None:
    assert LEGAL["estop"] == frozenset(State)  # always
    assert LEGAL["reset"] == {State.FAULT, State.ESTOP}
    assert LEGAL["confirm"] == {State.AWAITING}
    assert LEGAL["jog"] == {State.READY, State.HOLD}
    for moving in (State.RUNNING, State.HOLD, State.AWAITING, State.HOMING):
        assert moving in LEGAL["stop"] and moving not in LEGAL["load"] and moving not in LEGAL["start"]


def test_state_of_has_estop_and_stopping_over_everything() -> None:
    assert state_of(None, None, fault=True, estop=True) is State.ESTOP
    assert state_of(None, "stop", fault=True, estop=False) is State.STOPPING
    assert state_of(None, None, fault=True, estop=False) is State.FAULT
    assert state_of(None, None, fault=False, estop=False) is State.IDLE


def test_estop_in_the_cut_then_reset_then_home_retracts_x_first(tmp_path: Path) -> None:
    """Emergency stop mid-pass: every drive stops on its own quick-stop ramp and the ramps
    keep hob and table together; the state latches estop and every command but reset is
    refused; reset brings idle (the drives off, referencing lost); the next home first
    retracts X alone (the hob may be in the part), then references (the rotary axes to the
    next mark of their revolution) and the machine is ready."""
    seen: dict[str, object] = {"enabled_in_retract": set()}

    def in_estop(c) -> None:
        for cmd in (c.home, lambda: c.start(unattended=True), c.resume):
            with pytest.raises(CommandRefused, match="refused in state estop"):
                cmd()
        seen["status"] = c.status()
        c.reset()

    def idle_after_reset(c) -> None:
        seen["after_reset"] = c.status()
        seen["x_before"] = c.rt.axes["X"].act
        c.home()

    def retracting(c) -> bool:
        if c.runner.ctx.phase == "retract":
            seen["enabled_in_retract"] |= {a for a, ax in c.rt.axes.items() if ax.drive.is_enabled}
        return c.runner.ctx.phase == "reference"

    def referencing(c) -> None:
        seen["x_after"] = c.rt.axes["X"].act

    def homed(c) -> bool:
        return c.state is State.READY and c.runner.activity is None

    run = operate(
        JOB,
        tmp_path,
        [
            (in_cut(0.4), lambda c: c.estop()),
            (lambda c: c.state is State.ESTOP and c.runner.activity is None, in_estop),
            (state_is("idle"), idle_after_reset),
            (retracting, referencing),
            (homed, lambda c: seen.setdefault("homed_at", c.machine_time_s)),
        ],
    )
    ctl = run.ctl
    assert seen["status"]["state"] == "estop"
    assert seen["after_reset"]["state"] == "idle"
    assert not any(a["enabled"] for a in seen["after_reset"]["axes"].values())
    assert seen["enabled_in_retract"] == {"X"}
    plan = ctl.runner.plan
    assert seen["x_before"] < plan.x_clear - 1.0  # the hob was in the part
    assert seen["x_after"] == pytest.approx(plan.x_clear, abs=2e-3)
    arrays, _, events = run.record()
    t = arrays["t_s"]
    t_estop = next(e["t_s"] for e in events if e["kind"] == "phase" and "stop" in e["message"])
    after = (t >= t_estop) & np.isfinite(arrays["sync_error_um"])
    assert after.sum() > 100
    # the drives' own quick-stop ramps (0x6085) keep hob and table together: the gear is
    # not scrapped by the emergency stop (it was 10.9 mm when the quick stop went out one
    # cycle late behind a stale target)
    assert np.abs(arrays["sync_error_um"][after]).max() < 5.0
    assert (arrays["coupling"][after] == COUPLING_STATES.index("engaged")).all()
    assert ctl.last_result["stop_reason"] == "emergency stop"
    assert ctl.state is State.READY and ctl.runner.ctx.limits_armed  # referenced again


def test_stop_in_a_hold_is_the_synchronized_stop_and_leaves_ready(tmp_path: Path) -> None:
    run = operate(
        JOB,
        tmp_path,
        [(in_cut(0.5), lambda c: c.hold()), (lambda c: c.runner.ctx.feed_held, lambda c: c.stop())],
    )
    assert run.ctl.last_result == {
        **run.ctl.last_result,
        "completed": False,
        "stop_reason": "operator: operator stop",
    }
    assert run.ctl.state is State.READY  # an operator stop is no fault
    assert run.ctl.runner.ctx.x_retracted
