"""Commands that reach the controller between two cycles: a second cycle start (or home)
while one waits for its cycle is refused with a reason, never run over the first; a prompt
left behind by a stop is not shown once the machine no longer waits for it."""

from __future__ import annotations

from pathlib import Path

import pytest

from hobsync.controller.control.state import CommandRefused, State
from tests.helpers.control import operate

JOB = "spur.toml"


def test_a_second_start_in_the_same_cycle_is_refused(tmp_path: Path) -> None:
    refused: list[str] = []

    def double_start(ctl) -> None:
        ctl.start(unattended=True, record_path=tmp_path / "first")
        for again in (lambda: ctl.start(unattended=True, record_path=tmp_path / "second"), ctl.home):
            with pytest.raises(CommandRefused) as e:
                again()
            refused.append(str(e.value))

    loaded = lambda c: c.runner is not None and c.runner.ctx is not None  # noqa: E731
    run = operate(JOB, tmp_path, [(loaded, double_start)], start=False)
    assert refused == [
        "start refused in state idle: a start is already on its way to the cycle",
        "home refused in state idle: a start is already on its way to the cycle",
    ]
    assert run.ctl.last_result["completed"] is True
    assert (tmp_path / "first.npz").is_file() and not (tmp_path / "second.npz").exists()


def test_a_stopped_prompt_is_not_shown(tmp_path: Path) -> None:
    seen: dict[str, object] = {}

    def stop(ctl) -> None:
        seen["awaiting"] = ctl.status()["prompt"]
        ctl.stop()

    run = operate(
        JOB,
        tmp_path,
        [
            (lambda c: c.state is State.AWAITING, stop),
            (lambda c: c.state is State.READY, lambda c: seen.update(ready=c.status()["prompt"])),
        ],
        unattended=False,
    )
    assert seen["awaiting"] is not None and seen["awaiting"]["kind"] in ("tool_change", "swivel")
    assert run.ctl.runner.ctx.prompt is not None  # the run keeps it; the snapshot does not show it
    assert seen["ready"] is None
