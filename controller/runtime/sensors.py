"""Tooth-gap sensors for re-cutting a pre-cut gear, and the measurement of the gap phase.

Re-cutting (finishing after heat treatment, a second cut on a re-chucked part) needs the
hob to enter the gaps that are already there.  The phase of those gaps is either stored
(``job.phase_deg``: the phase a previous run reported) or measured before engaging by a
sensor that sees the pre-cut teeth: an inductive probe at a fixed table angle, switching
when a tooth passes.

**The phase** (the convention of :attr:`hobsync.controller.runtime.coupling.Coupling.phase_counts`
and ``job.phase_deg``): the table angle C (machine frame, deg) that the coupling law
gives at leaders B = Y = Z = 0, modulo one tooth pitch ``360 / teeth``.  A gear cut with
phase ``P`` has its gaps where the hob was when the law put the table at ``P``.

**The sensor**: a binary input, ``True`` while a tooth (metal) is in front of the probe,
``False`` in a gap.  The probe sits at a fixed machine angle; the table angle from the
probe to the hob's cutting point is the calibration constant :attr:`ToothGapSensor.offset_deg`:
a gap whose centre is in front of the probe at table angle ``C_gap`` is cut by the hob
with phase ``P = C_gap + offset_deg`` (mod pitch).  To calibrate, cut a gear, note the
phase the run reports, measure that gear and set ``offset_deg = P - C_gap``.

**The measuring move** (:meth:`hobsync.controller.runtime.sequence.measure_phase` phase
``measure_phase``): with the hob stopped and X at clearance, C turns slowly (at
:attr:`ToothGapSensor.speed_deg_per_s`) in the positive sense; every cycle the input is
sampled with the table's actual position latched at the same SYNC.
:class:`ToothGapMeasurement` takes each edge at the midpoint between the last sample
before and the first sample after it (error at most ``v T / 2`` per edge, ``v`` the table
speed, ``T`` the cycle), a gap centre as the mean of its two edges, and the phase as the
circular mean of :attr:`ToothGapSensor.gaps` gap centres (plus the offset) modulo the
pitch.  Implausible gaps (width outside 10..90 % of a pitch, centres not a whole number
of pitches apart within 10 % of a pitch) are refused: a wrong gear, a dirty or misplaced
probe.

Implementations:

* :class:`SimulatedToothGapProbe`: the probe modelled from the table's actual position
  and the tooth phase of a simulated pre-cut gear (which a test sets);
* :class:`DriveInputToothGapSensor`: the real-hardware hook, a digital input read through
  a drive (CiA 402 0x60FD digital inputs, or a touch-probe latch 0x60B8..0x60BB for a
  position latched in the drive).  **Not wired yet**: no drive profile maps 0x60FD, so
  :meth:`DriveInputToothGapSensor.check` refuses the run before any motion.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from hobsync.controller.errors import ControllerError

MIN_GAP_FRACTION = 0.1  #: a measured gap narrower than this fraction of a pitch is refused
MAX_GAP_FRACTION = 0.9  #: ... and one wider than this
SPACING_TOLERANCE = 0.1  #: gap centres must be whole pitches apart within this fraction of a pitch


class ToothGapSensor(ABC):
    """A binary tooth/gap input and its calibration (see the module docstring)."""

    #: table angle from the probe to the hob's cutting point, deg (phase = C_gap + offset)
    offset_deg: float = 0.0
    #: table speed of the measuring move, deg/s (edge error <= speed x cycle / 2)
    speed_deg_per_s: float = 12.0
    #: whole gaps measured (their centres are averaged)
    gaps: int = 2

    def check(self, teeth: int, table_max_deg_per_s: float) -> list[str]:
        """Problems that forbid using this sensor for a gear of ``teeth`` teeth on a table
        that turns at most ``table_max_deg_per_s`` (checked before any motion)."""
        out: list[str] = []
        if not (math.isfinite(self.offset_deg)):
            out.append(f"tooth-gap sensor: offset_deg must be finite, is {self.offset_deg!r}")
        v = self.speed_deg_per_s
        if not (math.isfinite(v) and 0 < v <= table_max_deg_per_s):
            out.append(
                f"tooth-gap sensor: speed_deg_per_s must be in (0, {table_max_deg_per_s:g}] "
                f"(the table's max_speed), is {v!r}"
            )
        if not (isinstance(self.gaps, int) and 1 <= self.gaps <= teeth):
            out.append(f"tooth-gap sensor: gaps must be an integer in 1..{teeth}, is {self.gaps!r}")
        return out

    @abstractmethod
    def sample(self, table_deg: float) -> bool:
        """The input in this cycle: ``True`` = tooth in front of the probe.  ``table_deg``
        is the table's actual position latched at the same SYNC (machine frame, deg); a
        simulated probe models its switching from it, a real input ignores it."""


@dataclass
class SimulatedToothGapProbe(ToothGapSensor):
    """An inductive probe in front of a simulated pre-cut gear.

    The gear was cut with phase ``precut_phase_deg``; the probe sits ``offset_deg`` (table
    angle) before the hob's cutting point, so it sees a gap centre whenever the table's
    actual angle ``C`` satisfies ``C = precut_phase_deg - offset_deg`` (mod pitch).  It
    reads "gap" within ``gap_fraction / 2`` of a pitch on either side of a gap centre.
    """

    teeth: int
    precut_phase_deg: float
    offset_deg: float = 0.0
    gap_fraction: float = 0.5  #: fraction of the pitch that reads as gap at the probe's radius
    speed_deg_per_s: float = 12.0
    gaps: int = 2
    samples: int = field(default=0, init=False)  #: how often the input was read

    def __post_init__(self) -> None:
        if not (isinstance(self.teeth, int) and self.teeth > 0):
            raise ControllerError(f"simulated probe: teeth must be a positive integer, is {self.teeth!r}")
        if not (0.0 < self.gap_fraction < 1.0):
            raise ControllerError(
                f"simulated probe: gap_fraction must be in (0, 1), is {self.gap_fraction!r}"
            )

    @property
    def pitch_deg(self) -> float:
        return 360.0 / self.teeth

    def sample(self, table_deg: float) -> bool:
        self.samples += 1
        pitch = self.pitch_deg
        d = (table_deg - (self.precut_phase_deg - self.offset_deg)) % pitch
        d = min(d, pitch - d)  # distance from the nearest gap centre, deg
        return d >= self.gap_fraction * pitch / 2


@dataclass
class DriveInputToothGapSensor(ToothGapSensor):
    """The real-hardware hook: a probe on digital input ``input_bit`` of ``axis``'s drive
    (CiA 402 0x60FD; a touch-probe latch 0x60B8..0x60BB would give drive-latched edge
    positions).  **Not wired yet**: :meth:`check` refuses, so a run with it never moves."""

    axis: str = "C"
    input_bit: int = 16  #: 0x60FD bit (16..31 are manufacturer inputs)
    offset_deg: float = 0.0
    speed_deg_per_s: float = 12.0
    gaps: int = 2

    def check(self, teeth: int, table_max_deg_per_s: float) -> list[str]:
        return [
            *super().check(teeth, table_max_deg_per_s),
            f"tooth-gap sensor on drive input 0x60FD bit {self.input_bit} of axis {self.axis}: not wired "
            "yet (no drive profile maps 0x60FD digital inputs in a TPDO, and the Drive interface has no "
            "input field); use a stored phase (job.phase_deg) until it is",
        ]

    def sample(self, table_deg: float) -> bool:
        raise ControllerError(
            f"tooth-gap sensor on drive input 0x60FD bit {self.input_bit} of axis {self.axis} is not wired"
        )


@dataclass(frozen=True)
class Gap:
    """One measured gap, table angles in deg (machine frame)."""

    start_deg: float  #: edge tooth -> gap
    end_deg: float  #: edge gap -> tooth

    @property
    def centre_deg(self) -> float:
        return (self.start_deg + self.end_deg) / 2

    @property
    def width_deg(self) -> float:
        return abs(self.end_deg - self.start_deg)


class ToothGapMeasurement:
    """Edges and gaps from per-cycle samples ``(table_deg, tooth)``; see the module
    docstring.  Pure: no clock, no I/O."""

    def __init__(self, pitch_deg: float, gaps: int):
        if not (math.isfinite(pitch_deg) and pitch_deg > 0):
            raise ControllerError(f"tooth-gap measurement: pitch must be positive, is {pitch_deg!r}")
        self.pitch_deg = pitch_deg
        self.wanted = gaps
        self.gaps: list[Gap] = []
        self._last: tuple[float, bool] | None = None
        self._gap_start: float | None = None

    def add(self, table_deg: float, tooth: bool) -> None:
        """One sample; edges are taken at the midpoint of the two samples around them."""
        last = self._last
        self._last = (table_deg, tooth)
        if last is None or last[1] == tooth:
            return
        edge = (last[0] + table_deg) / 2
        if not tooth:
            self._gap_start = edge  # entering a gap
        elif self._gap_start is not None:
            self.gaps.append(Gap(self._gap_start, edge))
            self._gap_start = None

    @property
    def complete(self) -> bool:
        return len(self.gaps) >= self.wanted

    def problems(self) -> list[str]:
        """Why the gaps seen so far are not plausible (empty when they are)."""
        p = self.pitch_deg
        out: list[str] = []
        if not self.gaps:
            return [f"no whole tooth gap seen (wanted {self.wanted})"]
        for i, g in enumerate(self.gaps):
            if not MIN_GAP_FRACTION * p <= g.width_deg <= MAX_GAP_FRACTION * p:
                out.append(
                    f"gap {i + 1} is {g.width_deg:.4f} deg wide, outside "
                    f"{MIN_GAP_FRACTION:g}..{MAX_GAP_FRACTION:g} of the pitch {p:.4f} deg"
                )
        c0 = self.gaps[0].centre_deg
        for i, g in enumerate(self.gaps[1:], 2):
            k = (g.centre_deg - c0) / p
            if abs(k - round(k)) > SPACING_TOLERANCE or round(k) == 0:
                out.append(
                    f"gap {i} is {g.centre_deg - c0:.4f} deg from gap 1: not a whole number of pitches"
                )
        return out

    def phase_deg(self, offset_deg: float) -> float:
        """The circular mean of ``centre + offset`` over the gaps, modulo the pitch, in
        ``[0, pitch)``."""
        if not self.gaps:
            raise ControllerError("tooth-gap measurement: no gap measured")
        p = self.pitch_deg
        s = sum(math.sin(2 * math.pi * (g.centre_deg + offset_deg) / p) for g in self.gaps)
        c = sum(math.cos(2 * math.pi * (g.centre_deg + offset_deg) / p) for g in self.gaps)
        return (math.atan2(s, c) / (2 * math.pi) * p) % p


__all__ = [
    "DriveInputToothGapSensor",
    "Gap",
    "SimulatedToothGapProbe",
    "ToothGapMeasurement",
    "ToothGapSensor",
]
