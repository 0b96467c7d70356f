"""The tooth-gap measurement on its own: edges at the midpoint of the samples around them,
gap centres, the circular mean across the pitch wrap, plausibility checks, and the
simulated probe's model."""

from __future__ import annotations

import math

import pytest

from hobsync.controller.errors import ControllerError
from hobsync.controller.runtime.sensors import (
    DriveInputToothGapSensor,
    SimulatedToothGapProbe,
    ToothGapMeasurement,
)

PITCH = 12.0


def sweep(probe: SimulatedToothGapProbe, start: float, step: float, n: int) -> ToothGapMeasurement:
    m = ToothGapMeasurement(probe.pitch_deg, probe.gaps)
    for i in range(n):
        c = start + i * step
        m.add(c, probe.sample(c))
        if m.complete:
            break
    return m


def test_probe_model_sees_gaps_at_the_precut_phase_minus_offset() -> None:
    p = SimulatedToothGapProbe(teeth=30, precut_phase_deg=5.0, offset_deg=2.0, gap_fraction=0.5)
    # gap centres at C = 3 (mod 12): gap within +-3 deg of them, tooth elsewhere
    assert p.sample(3.0) is False and p.sample(15.0) is False and p.sample(-9.0) is False
    assert p.sample(5.9) is False and p.sample(6.1) is True and p.sample(9.0) is True
    assert p.sample(0.1) is False and p.sample(-0.1) is True
    assert p.samples == 8
    with pytest.raises(ControllerError, match="gap_fraction"):
        SimulatedToothGapProbe(teeth=30, precut_phase_deg=0.0, gap_fraction=1.0)


@pytest.mark.parametrize("start", [0.0, 2.9, 3.05, 7.3, 11.99])
def test_phase_from_two_gaps_within_half_a_step(start: float) -> None:
    p = SimulatedToothGapProbe(teeth=30, precut_phase_deg=5.0, offset_deg=2.0)
    step = 0.048  # 24 deg/s at 2 ms
    m = sweep(p, start, step, 2000)
    assert m.complete and len(m.gaps) == 2 and not m.problems()
    for g in m.gaps:
        assert g.width_deg == pytest.approx(6.0, abs=step + 1e-9)
        assert (g.centre_deg - 3.0) % PITCH == pytest.approx(0.0, abs=step / 2) or (
            g.centre_deg - 3.0
        ) % PITCH == pytest.approx(PITCH, abs=step / 2)
    assert m.gaps[1].centre_deg - m.gaps[0].centre_deg == pytest.approx(PITCH, abs=step)
    got = m.phase_deg(2.0)
    d = (got - 5.0) % PITCH
    assert min(d, PITCH - d) <= step / 2
    assert 0.0 <= got < PITCH


def test_circular_mean_across_the_pitch_wrap() -> None:
    """Centres just below and just above a multiple of the pitch average to the multiple,
    not to half a pitch."""
    m = ToothGapMeasurement(PITCH, 2)
    samples = [(-3.01, True), (-2.99, False), (2.79, False), (2.81, True)]  # gap 1: -3.0 .. 2.8
    samples += [(9.09, True), (9.11, False), (15.09, False), (15.11, True)]  # gap 2: 9.1 .. 15.1
    for c, tooth in samples:
        m.add(c, tooth)
    assert [round(g.centre_deg, 9) for g in m.gaps] == [-0.1, 12.1]
    got = m.phase_deg(0.0)  # centres -0.1 and +0.1 (mod 12): the mean is 0, not 6
    assert min(got, PITCH - got) == pytest.approx(0.0, abs=1e-9)
    assert m.phase_deg(0.5) == pytest.approx(0.5, abs=1e-9)


def test_implausible_gaps_are_refused() -> None:
    m = ToothGapMeasurement(PITCH, 2)
    assert m.problems() == ["no whole tooth gap seen (wanted 2)"]
    # a narrow glitch (0.5 deg) and a second gap 7 deg later: a wrong gear or a dirty probe
    for c, tooth in ((0.0, True), (0.01, False), (0.5, False), (0.51, True)):
        m.add(c, tooth)
    for c, tooth in ((4.25, True), (4.26, False), (10.25, False), (10.26, True)):
        m.add(c, tooth)
    problems = m.problems()
    assert len(problems) == 2
    assert "gap 1 is 0.5000 deg wide" in problems[0]
    assert "gap 2 is 7.0000 deg from gap 1" in problems[1]
    with pytest.raises(ControllerError, match="pitch"):
        ToothGapMeasurement(0.0, 2)
    with pytest.raises(ControllerError, match="no gap"):
        ToothGapMeasurement(PITCH, 1).phase_deg(0.0)


def test_sensor_checks() -> None:
    ok = SimulatedToothGapProbe(teeth=30, precut_phase_deg=0.0)
    assert ok.check(30, 240.0) == []
    bad = SimulatedToothGapProbe(teeth=30, precut_phase_deg=0.0, speed_deg_per_s=0.0, gaps=0)
    bad.offset_deg = math.inf
    assert len(bad.check(30, 240.0)) == 3
    real = DriveInputToothGapSensor(input_bit=17)
    problems = real.check(30, 240.0)
    assert len(problems) == 1 and "0x60FD bit 17 of axis C: not wired" in problems[0]
    with pytest.raises(ControllerError, match="not wired"):
        real.sample(0.0)
