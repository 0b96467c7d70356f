"""The electronic-gearbox coupling: leaders hob B, shift Y and feed Z -> follower table C.

All coupling arithmetic is in integer **machine-frame counts**: an axis's unwrapped
drive counts plus the integer offset fixed when it was referenced (``0`` = the machine
zero of that axis), with the drive's direction flag included (the sign of
:class:`~hobsync.controller.kinematics.egb.AxisScale`).  The follower command is, every
cycle, a pure function of the leaders' *absolute* counts (never a running sum)::

    C_cmd = gearbox.follower_counts(B, Y, Z) + offset(t)

* ``gearbox`` is the exact :class:`~hobsync.controller.kinematics.egb.ElectronicGearbox`,
  referenced at engage so that ``C_cmd`` starts at the table's present command.
* ``offset(t)`` is non-zero only while synchronising (state SYNCING): a jerk-limited
  ``ruckig`` trajectory, planned once at engage, that takes the difference between the
  table's own motion and the coupled motion from its present value, velocity and
  acceleration to an **integer** end value at zero relative velocity.  The end value is
  then folded into the gearbox reference (``c_ref``), so ENGAGED is exact in counts.
  The end value lies a little (:data:`SYNC_MARGIN`) beyond where braking the relative
  velocity alone would end, so the offset never reverses.
* Phase: with ``phase_counts`` (tooth-gap alignment of a pre-cut gear) the end value is
  chosen so that the coupled law at leaders ``B = Y = Z = 0`` gives ``C = phase_counts``
  modulo one tooth pitch (``counts per table rev / teeth``): the first such value beyond
  the braking end (at most one pitch more).  Without it the end value is simply
  that velocity-only end, rounded.  :attr:`Coupling.phase_counts` reports the phase
  actually obtained, to store for a later re-cut.

Leader source (``LeaderSource``): SETPOINT couples on the leaders' commands of this cycle
(FANUC/Siemens "setpoint coupling"); ACTUAL couples on their measured positions,
extrapolated by ``lead_s`` with their measured velocity (the command sent now is reached
one period later, the actuals are a period old).  The synchronized stop always switches
to ACTUAL so that the table follows the hob's *actual* position while it decelerates.

Feed-forward: :meth:`Coupling.update` returns the follower velocity in counts/s, the
gearbox's velocity form plus the offset's velocity.

Disengaging (:meth:`Coupling.disengage`) is refused while :attr:`Coupling.locked` is set:
the sequencer locks the coupling whenever the hob may be in the part.

The synchronising offset is a :class:`~hobsync.controller.runtime.motion.JerkLimitedMove`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from fractions import Fraction

from hobsync.controller.errors import ControllerError
from hobsync.controller.kinematics.egb import ElectronicGearbox

from .motion import JerkLimitedMove

SYNC_MARGIN = 0.02  #: the synchronising offset ends this fraction beyond the pure braking distance
SYNC_MARGIN_COUNTS = 1000  #: ... and at least this many counts beyond it


class CouplingState(enum.Enum):
    DISENGAGED = 0
    SYNCING = 1
    ENGAGED = 2


class LeaderSource(enum.Enum):
    SETPOINT = "setpoint"
    ACTUAL = "actual"


@dataclass(frozen=True)
class Leaders:
    """Leader positions in machine-frame counts and velocities in counts/s."""

    b: int
    y: int
    z: int
    vb: float = 0.0
    vy: float = 0.0
    vz: float = 0.0


# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SyncLimits:
    """Limits of the synchronising offset trajectory, in table counts."""

    max_velocity_counts_per_s: float
    max_acceleration_counts_per_s2: float
    max_jerk_counts_per_s3: float


class Coupling:
    """B, Y, Z -> C in exact counts; see the module docstring.

    :param gearbox: the unreferenced gearbox (coefficients only)
    :param c_counts_per_rev: table counts per table revolution (exact)
    :param teeth: number of teeth of the gear (one tooth pitch = ``c_counts_per_rev / teeth``)
    :param limits: limits of the synchronising offset
    :param source: leader source while ENGAGED (the stop overrides it with ACTUAL)
    :param lead_s: extrapolation of actual leader positions (ACTUAL source), s
    """

    def __init__(
        self,
        gearbox: ElectronicGearbox,
        *,
        c_counts_per_rev: Fraction,
        teeth: int,
        limits: SyncLimits,
        source: LeaderSource = LeaderSource.SETPOINT,
        lead_s: float = 0.0,
    ):
        self.gearbox = gearbox
        self.pitch_counts = Fraction(c_counts_per_rev) / teeth
        self.limits = limits
        self.source = source
        self.lead_s = lead_s
        self.state = CouplingState.DISENGAGED
        self.locked = False  #: set by the sequencer while the hob may be in the part
        self._ref = gearbox
        self._coef = (float(gearbox.a), float(gearbox.b), float(gearbox.c))
        self._sync: JerkLimitedMove | None = None
        self._sync_t0 = 0.0
        self._sync_end = 0
        self._offset = 0.0
        self._offset_v = 0.0
        self.engaged_at_s: float | None = None

    # -- engage / disengage -------------------------------------------------------------
    def engage(
        self,
        t_s: float,
        c_cmd: int,
        c_vel: float,
        c_acc: float,
        leaders: Leaders,
        *,
        phase_counts: Fraction | int | None = None,
    ) -> float:
        """Start synchronising at ``t_s`` from the table's present command state
        (``c_cmd`` counts, ``c_vel`` counts/s, ``c_acc`` counts/s^2).  Returns the duration
        of the synchronisation, s."""
        if self.state is not CouplingState.DISENGAGED:
            raise ControllerError(f"engage refused: coupling is {self.state.name.lower()}")
        self._ref = self.gearbox.referenced(c=c_cmd, b=leaders.b, y=leaders.y, z=leaders.z)
        v_star = self._ref.follower_velocity(leaders.vb, leaders.vy, leaders.vz)
        lim = self.limits
        free = JerkLimitedMove(
            0.0,
            c_vel - v_star,
            c_acc,
            target_position=None,
            max_velocity=lim.max_velocity_counts_per_s,
            max_acceleration=lim.max_acceleration_counts_per_s2,
            max_jerk=lim.max_jerk_counts_per_s3,
        )
        # the end a little beyond where braking the relative velocity alone would end
        # (exactly there is a knife-edge for the position planner)
        direction = 1.0 if free.end_position >= 0 else -1.0
        end = free.end_position + direction * max(SYNC_MARGIN * abs(free.end_position), SYNC_MARGIN_COUNTS)
        if phase_counts is not None:
            c0 = self._law_at_zero()  # the coupled C at B = Y = Z = 0, exact
            # want c0 + end = phase (mod pitch): the first such end at or beyond ``end``
            k_float = (Fraction(end) + c0 - Fraction(phase_counts)) / self.pitch_counts
            k = math.ceil(k_float) if direction > 0 else math.floor(k_float)
            end = float(Fraction(phase_counts) - c0 + k * self.pitch_counts)
        self._sync_end = round(end)
        self._sync = JerkLimitedMove(
            0.0,
            c_vel - v_star,
            c_acc,
            target_position=float(self._sync_end),
            max_velocity=lim.max_velocity_counts_per_s,
            max_acceleration=lim.max_acceleration_counts_per_s2,
            max_jerk=lim.max_jerk_counts_per_s3,
        )
        self._sync_t0 = t_s
        self.state = CouplingState.SYNCING
        return self._sync.duration_s

    def disengage(self) -> None:
        """Release the table.  Refused while :attr:`locked` (hob possibly in the part)."""
        if self.locked:
            raise ControllerError("disengage refused: the coupling is locked (the hob may be in the part)")
        self.state = CouplingState.DISENGAGED
        self._sync = None
        self._offset = 0.0
        self._offset_v = 0.0

    # -- every cycle --------------------------------------------------------------------
    def update(self, t_s: float, leaders: Leaders) -> tuple[int, float] | None:
        """The follower command ``(counts, velocity counts/s)`` for this cycle, or None
        when disengaged.  ``leaders`` must already be the chosen source (see
        :meth:`leaders_from_actuals`)."""
        if self.state is CouplingState.DISENGAGED:
            return None
        ref = self._ref
        base = ref.follower_counts(leaders.b, leaders.y, leaders.z)
        ff = ref.follower_velocity(leaders.vb, leaders.vy, leaders.vz)
        if self.state is CouplingState.SYNCING:
            assert self._sync is not None
            t = t_s - self._sync_t0
            o, ov, _ = self._sync.sample(t)
            if self._sync.done(t):
                self._ref = ref.referenced(
                    c=ref.c_ref + self._sync_end, b=ref.b_ref, y=ref.y_ref, z=ref.z_ref
                )
                self.state = CouplingState.ENGAGED
                self.engaged_at_s = t_s
                self._offset = 0.0
                self._offset_v = 0.0
                return self._ref.follower_counts(leaders.b, leaders.y, leaders.z), ff
            self._offset, self._offset_v = o, ov
            return base + round(o), ff + ov
        return base, ff

    def leaders_from_actuals(self, b: int, y: int, z: int, vb: float, vy: float, vz: float) -> Leaders:
        """Actual leader positions extrapolated by :attr:`lead_s` (rounded to counts)."""
        ls = self.lead_s
        return Leaders(round(b + vb * ls), round(y + vy * ls), round(z + vz * ls), vb, vy, vz)

    def inverse_b(self, c: float, y: int, z: int, vc: float, vy: float, vz: float) -> tuple[float, float]:
        """The hob position (counts, float) and velocity (counts/s) that put the law at
        table position ``c`` for shift ``y`` and feed ``z``: the stop where the table leads."""
        r = self._ref
        ka, kb, kc = self._coef
        b = r.b_ref + (c - r.c_ref - kb * (y - r.y_ref) - kc * (z - r.z_ref)) / ka
        return b, (vc - kb * vy - kc * vz) / ka

    # -- diagnostics ----------------------------------------------------------------------
    def error_counts(self, c_act: int, b_act: int, y_act: int, z_act: int) -> float:
        """Table position minus where the coupling law puts it for the given actual leader
        positions (the synchronising offset included), counts.  0.0 when disengaged."""
        if self.state is CouplingState.DISENGAGED:
            return 0.0
        r = self._ref
        ka, kb, kc = self._coef
        ideal = r.c_ref + ka * (b_act - r.b_ref) + kb * (y_act - r.y_ref) + kc * (z_act - r.z_ref)
        if self.state is CouplingState.SYNCING:
            ideal += self._offset
        return c_act - ideal

    @property
    def reference(self) -> ElectronicGearbox:
        """The gearbox with the present reference positions."""
        return self._ref

    def _law_at_zero(self) -> Fraction:
        r = self._ref
        return r.c_ref - r.a * r.b_ref - r.b * r.y_ref - r.c * r.z_ref

    @property
    def phase_counts(self) -> Fraction | None:
        """The coupled C at leaders B = Y = Z = 0, modulo one tooth pitch (ENGAGED only)."""
        if self.state is not CouplingState.ENGAGED:
            return None
        return self._law_at_zero() % self.pitch_counts
