"""A simulated pre-cut gear in front of an inductive probe wired to a drive's digital input.

The gear is clamped on the table, so its teeth are fixed to the table drive's *rotor*: the
model's true position in the **power-on encoder frame** (``position_exact_counts -
frame_shift_counts`` of :class:`~hobsync.simulators.drive_model.DriveModel`; homing shifts
the reported frame, not the gear).  The geometry is the one of
:class:`hobsync.controller.runtime.sensors.SimulatedToothGapProbe`, in motor counts:

* ``pitch_counts``: motor counts per tooth pitch (``counts_per_rev * reduction / teeth``;
  an integer for the reference table: 2^20 * 90 / 30 = 3 145 728);
* ``gap_centre_counts``: a motor position (power-on frame) at which a gap centre is in
  front of the probe; gap centres repeat every pitch;
* ``gap_fraction``: the part of the pitch that reads as gap at the probe's radius.

The probe reads "tooth" (metal) when the distance from the nearest gap centre is at least
``gap_fraction * pitch / 2``; the drive then sets bit ``input_bit`` (16..31, the
manufacturer-specific inputs of CiA 402 0x60FD) of its digital inputs.  The drive samples
the input at SYNC, after the model's step, from the same position it reports in 0x6064,
so a TPDO carrying 0x6064 and 0x60FD shows both for the same instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hobsync.drivers.cia402 import objects as o


@dataclass(frozen=True)
class PrecutGear:
    """The pre-cut gear and the probe of one simulated drive.  See the module docstring."""

    pitch_counts: float  #: motor counts per tooth pitch
    gap_centre_counts: float  #: a gap centre in front of the probe, power-on frame, counts
    gap_fraction: float = 0.5  #: of the pitch that reads as gap
    input_bit: int = o.DIGITAL_INPUT_FIRST_MANUFACTURER_BIT  #: 0x60FD bit of the probe

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pitch_counts) and self.pitch_counts > 0):
            raise ValueError(f"pre-cut gear: pitch_counts must be positive, is {self.pitch_counts!r}")
        if not math.isfinite(self.gap_centre_counts):
            raise ValueError(f"pre-cut gear: gap_centre_counts must be finite, is {self.gap_centre_counts!r}")
        if not (0.0 < self.gap_fraction < 1.0):
            raise ValueError(f"pre-cut gear: gap_fraction must be in (0, 1), is {self.gap_fraction!r}")
        lo, hi = o.DIGITAL_INPUT_FIRST_MANUFACTURER_BIT, o.DIGITAL_INPUT_LAST_BIT
        if not (isinstance(self.input_bit, int) and lo <= self.input_bit <= hi):
            raise ValueError(f"pre-cut gear: input_bit must be in {lo}..{hi}, is {self.input_bit!r}")

    def tooth(self, rotor_counts: float) -> bool:
        """True when a tooth is in front of the probe at this rotor position (power-on frame)."""
        p = self.pitch_counts
        d = (rotor_counts - self.gap_centre_counts) % p
        return min(d, p - d) >= self.gap_fraction * p / 2

    def inputs(self, rotor_counts: float) -> int:
        """The 0x60FD value: the probe's bit set while a tooth is in front of it."""
        return 1 << self.input_bit if self.tooth(rotor_counts) else 0


__all__ = ["PrecutGear"]
