"""The closed quality loop through the control API (docs/shop.md "Quality loop"): a part's
measured span at the load_part prompt corrects the next part's last cut, bounded, logged.
On the simulated clock (tests/helpers/control.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.plan import JobPlan
from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.controller import MachineController
from hobsync.controller.control.state import BadCommand, CommandRefused
from hobsync.controller.record.format import PHASE_CODES
from tests.helpers.control import operate

DATA = Path(__file__).parent / "data"
ALPHA = math.radians(20.0)
AIM_MM = 21.5 + (-0.04 - 0.08) / 2  #: the drawing's W_4, middle of its tolerance


def _prompt(kind: str, nth: int = 1):
    """True when the nth prompt of ``kind`` waits (counted by prompt ids seen)."""
    seen: list[str] = []

    def cond(ctl: MachineController) -> bool:
        p = ctl.runner.ctx.prompt if ctl.runner is not None and ctl.runner.ctx is not None else None
        if p is not None and p.kind == kind and p.id not in seen and ctl.state.value == "awaiting":
            seen.append(p.id)
        return len(seen) >= nth and p is not None and p.id == seen[nth - 1]

    return cond


def _confirm(ctl: MachineController) -> None:
    ctl.confirm(ctl.runner.ctx.prompt.id)


def _x_at_depth(arrays: dict[str, np.ndarray]) -> float:
    """The lowest commanded X during the axial pass (no crowning, no taper: X at depth)."""
    cut = arrays["phase"] == PHASE_CODES["cut"]
    return float(arrays["cmd_X"][cut].min())


def test_measured_span_corrects_the_next_part(tmp_path: Path) -> None:
    job = load_job(DATA / "loop3-target.toml")
    measured = AIM_MM + 0.030  # part 1 came out 30 µm thick over W_4
    answers: list[dict] = []
    refused: list[Exception] = []

    def measure(ctl: MachineController) -> None:
        for bad in ({"span_mm": AIM_MM + 1.0}, {"span_mm": -1.0}, {}):  # beyond the limit, nonsense, none
            try:
                ctl.measured(**bad)
            except BadCommand as exc:
                refused.append(exc)
        answers.append(ctl.measured(span_mm=measured))
        _confirm(ctl)

    steps = [
        (_prompt("tool_change"), _confirm),
        (_prompt("swivel"), _confirm),
        (_prompt("load_part", 1), measure),
        (_prompt("load_part", 2), _confirm),
    ]
    out = operate(job, tmp_path, steps, unattended=False, max_machine_s=400.0)
    assert len(out.records) == 3
    x = [_x_at_depth(out.record(k)[0]) for k in range(3)]
    # by hand: W = W_0 + 2 dX sin(alpha_n) (spur: beta_b = 0), so dX = (W_aim - W) / (2 sin 20 deg)
    dx_hand = (AIM_MM - measured) / (2 * math.sin(ALPHA))
    assert dx_hand == pytest.approx(-0.043858, abs=1e-6)
    assert answers[0]["dx_mm"] == pytest.approx(dx_hand, abs=1e-12)
    # the record keeps float32 positions: 55 mm resolves to 3.8e-6 mm, so two of them to 8e-6
    assert x[1] - x[0] == pytest.approx(dx_hand, abs=8e-6)
    assert x[2] == pytest.approx(x[1], abs=8e-6)  # it stays for the parts after
    # and exactly in the plan the cuts read
    assert out.ctl.runner.plan.x_depth(0) - JobPlan.of(job).x_depth(0) == pytest.approx(dx_hand, abs=1e-12)
    # part 1 was cut to the drawing: X = the design centre distance 55 + (W_aim - W_0)/(2 sin a)
    w0 = 21.505252410904  # W_4 of m 2, z 30, 20 deg: m cos a (pi (k - 0.5) + z inv a)
    inv_a = math.tan(ALPHA) - ALPHA
    assert w0 == pytest.approx(2 * math.cos(ALPHA) * (math.pi * 3.5 + 30 * inv_a), abs=1e-9)
    assert x[0] == pytest.approx(55.0 + (AIM_MM - w0) / (2 * math.sin(ALPHA)), abs=4e-6)
    assert len(refused) == 3 and "limit" in str(refused[0])
    # logged once, with the correction and the depth of the next last cut; the next cut says it
    events = [e for k in range(3) for e in out.record(k)[2]]
    logged = [e for e in events if e["kind"] == "measured"]
    assert len(logged) == 1
    assert logged[0]["dx_mm"] == pytest.approx(dx_hand) and logged[0]["span_mm"] == measured
    depth2 = 4.5 - (AIM_MM - w0) / (2 * math.sin(ALPHA)) - dx_hand
    assert logged[0]["depth_mm"] == pytest.approx(depth2)
    cuts = [e["message"] for e in events if e["kind"] == "cut"]
    assert f"depth {depth2:g} mm" in cuts[1] and f"depth {depth2:g} mm" in cuts[2], cuts


def test_measured_is_refused_outside_the_load_prompt(tmp_path: Path) -> None:
    """While the tool-change prompt waits, a measurement is refused and changes nothing."""
    job = load_job(DATA / "loop3-target.toml")
    seen: list[Exception] = []

    def measure(ctl: MachineController) -> None:
        before = ctl.runner.infeed_correction_mm
        with pytest.raises(CommandRefused) as exc:
            ctl.measured(span_mm=AIM_MM)
        seen.append(exc.value)
        assert ctl.runner.infeed_correction_mm == before
        ctl.stop()

    operate(job, tmp_path, [(_prompt("tool_change"), measure)], unattended=False, max_machine_s=60.0)
    assert "load_part" in str(seen[0])
