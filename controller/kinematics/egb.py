"""The exact electronic gearbox in encoder counts.

Every cycle the follower's (table C) command is computed from the leaders' *absolute*
positions in counts (hob B, shift Y, feed Z), never from a running sum::

    C_cmd = C_ref + round( a (B - B_ref) + b (Y - Y_ref) + c (Z - Z_ref) )

* ``a`` (B -> C) is an exact rational built from Python ints: teeth, starts, each axis's
  encoder counts per motor revolution, its mechanical reduction and direction flag.
* ``b`` (Y -> C) and ``c`` (Z -> C) involve cos(gamma) and sin(beta); they are taken as the
  exact binary rationals of their float64 values (``Fraction(float)``), so the sum is
  still evaluated in integers and is a pure function of the absolute counts: a wrong last
  bit in ``b`` or ``c`` is a fixed gain error of ~1e-16, never a drift.

**Rounding rule**: to the nearest count, ties towards +infinity
(``floor(x + 1/2)``), evaluated exactly as ``(2 num + den) // (2 den)``.

**Direction flags**: a drive count is ``direction * counts_per_unit * machine_value``;
the machine values follow docs/sign-conventions.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from fractions import Fraction

from hobsync.controller.errors import KinematicsError

from .hobbing import HobbingRelation

INT32_MODULUS = 1 << 32


def wrap_int32(counts: int) -> int:
    """Two's-complement wrap to a signed 32-bit value, as a drive's 0x607A / 0x6064."""
    return ((counts + (1 << 31)) % INT32_MODULUS) - (1 << 31)


@dataclass
class Unwrapper:
    """Turns a drive's wrapping INT32 position into an unbounded absolute count.

    Exact as long as the axis moves less than 2**31 counts between two reads.
    """

    bits: int = 32
    _last: int | None = None
    _absolute: int = 0

    def update(self, raw: int) -> int:
        if self._last is None:
            self._absolute = raw
        else:
            half = 1 << (self.bits - 1)
            self._absolute += ((raw - self._last + half) % (1 << self.bits)) - half
        self._last = raw
        return self._absolute

    @property
    def absolute(self) -> int:
        return self._absolute


@dataclass(frozen=True)
class AxisScale:
    """Counts per machine unit for one axis, exact.

    Rotary axes: counts per *revolution of the axis* =
    ``encoder_counts_per_motor_rev * motor_revs / axis_revs``.
    Linear axes: counts per mm = ``encoder_counts_per_motor_rev * motor_revs / (axis_revs * lead_mm)``.
    """

    counts_per_unit: Fraction  #: counts per axis revolution (rotary) or per mm (linear)
    direction: int = 1  #: +1 if drive counts grow with the machine's positive sense, else -1
    rotary: bool = True

    def __post_init__(self) -> None:
        if self.counts_per_unit <= 0:
            raise KinematicsError(f"counts per unit must be positive, got {self.counts_per_unit}")
        if self.direction not in (1, -1):
            raise KinematicsError(f"direction must be +1 or -1, got {self.direction}")

    @classmethod
    def rotary_axis(
        cls, counts_per_motor_rev: int, motor_revs: int = 1, axis_revs: int = 1, direction: int = 1
    ) -> AxisScale:
        return cls(Fraction(counts_per_motor_rev * motor_revs, axis_revs), direction, True)

    @classmethod
    def linear_axis(
        cls,
        counts_per_motor_rev: int,
        lead_mm: Fraction,
        motor_revs: int = 1,
        axis_revs: int = 1,
        direction: int = 1,
    ) -> AxisScale:
        return cls(
            Fraction(counts_per_motor_rev * motor_revs, axis_revs) / Fraction(lead_mm), direction, False
        )

    def to_counts(self, value: float) -> float:
        """Machine value (rad for rotary, mm for linear) to drive counts (float, for display)."""
        per = float(self.counts_per_unit) / (2 * math.pi) if self.rotary else float(self.counts_per_unit)
        return self.direction * per * value


@dataclass(frozen=True)
class ElectronicGearbox:
    """C counts from absolute B, Y, Z counts.  Build with :meth:`from_relation`."""

    a: Fraction  #: C counts per B count (exact)
    b: Fraction  #: C counts per Y count
    c: Fraction  #: C counts per Z count
    c_ref: int = 0
    b_ref: int = 0
    y_ref: int = 0
    z_ref: int = 0
    _den: int = field(init=False, repr=False, compare=False, default=1)
    _na: int = field(init=False, repr=False, compare=False, default=0)
    _nb: int = field(init=False, repr=False, compare=False, default=0)
    _nc: int = field(init=False, repr=False, compare=False, default=0)

    def __post_init__(self) -> None:
        den = math.lcm(self.a.denominator, self.b.denominator, self.c.denominator)
        object.__setattr__(self, "_den", den)
        object.__setattr__(self, "_na", self.a.numerator * (den // self.a.denominator))
        object.__setattr__(self, "_nb", self.b.numerator * (den // self.b.denominator))
        object.__setattr__(self, "_nc", self.c.numerator * (den // self.c.denominator))

    @classmethod
    def from_relation(
        cls, rel: HobbingRelation, *, b: AxisScale, c: AxisScale, y: AxisScale, z: AxisScale
    ) -> ElectronicGearbox:
        if not (b.rotary and c.rotary) or y.rotary or z.rotary:
            raise KinematicsError("B and C must be rotary axes, Y and Z linear")
        # a: C revs per B rev is K_B; counts: * cpu_C / cpu_B; directions multiply in.
        a = rel.k_b * c.counts_per_unit / b.counts_per_unit * (c.direction * b.direction)
        # b, c: rad per mm -> C revs per mm (/2pi) -> C counts per Y/Z count.
        ky_rev = Fraction(rel.k_y_rad_per_mm / (2 * math.pi))
        kz_rev = Fraction(rel.k_z_rad_per_mm / (2 * math.pi))
        bb = ky_rev * c.counts_per_unit / y.counts_per_unit * (c.direction * y.direction)
        cc = kz_rev * c.counts_per_unit / z.counts_per_unit * (c.direction * z.direction)
        return cls(a, bb, cc)

    def referenced(self, *, c: int, b: int, y: int, z: int) -> ElectronicGearbox:
        """The same gearbox with the coupling's reference positions (taken at engage)."""
        return replace(self, c_ref=c, b_ref=b, y_ref=y, z_ref=z)

    def exact(self, b: int, y: int, z: int) -> Fraction:
        """The unrounded command as an exact Fraction (for tests and diagnostics)."""
        return self.c_ref + self.a * (b - self.b_ref) + self.b * (y - self.y_ref) + self.c * (z - self.z_ref)

    def follower_counts(self, b: int, y: int, z: int) -> int:
        """The follower command for absolute leader counts; integer ops only."""
        den = self._den
        num = self._na * (b - self.b_ref) + self._nb * (y - self.y_ref) + self._nc * (z - self.z_ref)
        return self.c_ref + (2 * num + den) // (2 * den)

    def follower_velocity(self, b_per_s: float, y_per_s: float, z_per_s: float) -> float:
        """Velocity form in counts/s (feed-forward)."""
        return float(self.a) * b_per_s + float(self.b) * y_per_s + float(self.c) * z_per_s
