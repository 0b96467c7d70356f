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
* :class:`DriveInputToothGapSensor`: the probe on a digital input of a drive (CiA 402
  0x60FD, bit ``input_bit`` of 16..31), read every cycle from the drive's TPDO with the
  position of the same SYNC (:attr:`hobsync.drivers.base.Actuals.digital_inputs`).  Made
  for a machine by :meth:`DriveInputToothGapSensor.for_machine`; a drive profile that maps
  no ``digital_inputs`` refuses the run before any motion.  The embedded simulator has
  the same input (:mod:`hobsync.simulators.probe_gear`).  A touch-probe latch
  (0x60B8..0x60BB, an edge position exact to the drive's own sample) is not implemented:
  the midpoint rule above bounds the error.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hobsync.controller.errors import ControllerError

if TYPE_CHECKING:
    from hobsync.controller.config.model import Machine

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

    def bind(self, axes: dict[str, Any]) -> None:
        """The open machine's axes (letter -> :class:`~hobsync.controller.runtime.machine.Axis`),
        given by the runner before the job starts; a sensor that reads a drive keeps its axis."""
        return None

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
    """A probe on digital input ``input_bit`` of ``axis``'s drive (CiA 402 0x60FD, bits
    16..31 the manufacturer inputs; bit set = tooth in front of the probe).

    Made with :meth:`for_machine`, which reads the axis's drive profile: the run is
    refused before any motion (:meth:`check`) unless that profile maps ``digital_inputs``
    (0x60FD) in a TPDO with ``transmission = 1``, so every cycle's input arrives with the
    position of the same SYNC (``profiles/drives/hobsync-cia402-probe.toml`` does).  The
    runner binds it to the open machine's axes (:meth:`bind`); :meth:`sample` then reads
    :attr:`hobsync.drivers.base.Actuals.digital_inputs` of that axis.  A sample of data
    that did not arrive this cycle (``age_cycles > 0``, the engine estimates the
    position) is the input of an older SYNC: the edge error bound grows by one cycle's
    travel per cycle of age (the drive profile's ``monitor.tpdo_stale_cycles`` ends the
    run beyond that)."""

    axis: str = "C"
    input_bit: int = 16  #: 0x60FD bit (16..31 are manufacturer inputs)
    offset_deg: float = 0.0
    speed_deg_per_s: float = 12.0
    gaps: int = 2
    #: the axis's drive profile (display path) and whether it maps 0x60FD every SYNC; None:
    #: not made for a machine (:meth:`for_machine`)
    profile: str | None = None
    maps_inputs: bool = False
    samples: int = field(default=0, init=False)  #: how often the input was read
    _axis: Any = field(default=None, init=False, repr=False)

    @classmethod
    def for_machine(cls, machine: Machine, **kw: Any) -> DriveInputToothGapSensor:
        """The sensor of ``machine``'s ``[probe]`` table (axis, input_bit, offset_deg,
        speed_deg_per_s, gaps; without one: the class defaults, axis C bit 16); ``kw``
        replaces any of them (a test, a bench)."""
        from hobsync.controller.config.loader import display
        from hobsync.controller.config.profiles import load_drive_profile

        settings = {**(machine.probe or {}), **kw}
        cfg = machine.axes.get(settings.get("axis", cls.axis))
        if cfg is None:
            return cls(**settings, profile=f"(no axis {settings['axis']})")
        prof = load_drive_profile(cfg.drive)
        maps = bool(getattr(prof, "maps_digital_inputs", False))
        return cls(**settings, profile=display(Path(cfg.drive)), maps_inputs=maps)

    @property
    def _name(self) -> str:
        return f"tooth-gap sensor on drive input 0x60FD bit {self.input_bit} of axis {self.axis}"

    def check(self, teeth: int, table_max_deg_per_s: float) -> list[str]:
        out = super().check(teeth, table_max_deg_per_s)
        if not (isinstance(self.input_bit, int) and 16 <= self.input_bit <= 31):
            out.append(f"{self._name}: input_bit must be a manufacturer input 16..31 of 0x60FD")
        if self.profile is None:
            out.append(
                f"{self._name}: not wired to a drive profile (make it with "
                "DriveInputToothGapSensor.for_machine); use a stored phase (job.phase_deg) otherwise"
            )
        elif not self.maps_inputs:
            out.append(
                f"{self._name}: the drive profile {self.profile} maps no digital_inputs (0x60FD) in a "
                "[[tpdo]] with transmission = 1 (key tpdo.objects); use a profile that does, e.g. "
                "hobsync-cia402-probe, or a stored phase (job.phase_deg)"
            )
        return out

    def bind(self, axes: dict[str, Any]) -> None:
        self._axis = axes.get(self.axis)

    def sample(self, table_deg: float) -> bool:
        a = self._axis
        actuals = a.actuals if a is not None else None
        if actuals is None or actuals.digital_inputs is None:
            raise ControllerError(f"{self._name} is not wired: no digital inputs from the drive")
        self.samples += 1
        return bool(actuals.digital_inputs >> self.input_bit & 1)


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
