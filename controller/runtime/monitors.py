"""Monitors: sync error, following errors, drive faults and events, data age, loop timing,
soft limits.  Each cycle :meth:`Monitors.check` returns the new :class:`Alarm` objects; the
runtime reacts to any alarm with ``stop=True`` by a synchronized stop.

**Sync error at the pitch circle** (from *actual* positions, every cycle while coupled)::

    e_um     = r_p * (C_act - C_law(B_act, Y_act, Z_act)) [rad] * 1000
    e_arcsec = (C_act - C_law) [deg] * 3600

``r_p`` is the gear's transverse pitch radius, mm; ``C_law`` the coupling law with its
present reference (the synchronising offset included).  Positive: the table is ahead of
where the law puts it (in the table's positive sense).

Windows (``[monitor]`` of the machine profile): *fine* (in sync: the sequencer feeds only
after ``IN_SYNC_CYCLES`` cycles inside it), *coarse* (leaving it while cutting stops the
machine; during a stop it is what the stop must hold), *retract* (beyond it: stop at
once, in any phase while coupled).

**Following error** (machine units, from the command sent one cycle before: the drive
reaches a CSP target one SYNC period after it latched it): hob B and table C are
compared at the pitch circle (C directly, B through the ratio) against half the coarse
window; X, Y, Z and A against the machine profile's ``following_error_mm`` (0.2 by default).

**Drives**: every FAULT / HEARTBEAT_LOST / STALE_DATA event and every error raised by
``read()``/``write()`` is an alarm that stops; ``Actuals.age_cycles`` beyond
``max_data_age_cycles`` too.  **Loop**: more than ``max_overruns`` consecutive overruns,
or a stall that skipped more than ``max_overruns`` periods at once.  **Limits**: an actual
position outside ``min_position``/``max_position``, supervised once the axes are referenced
(before that the machine frame does not exist).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

IN_SYNC_CYCLES = 25  #: cycles inside the fine window that count as "in sync"
LIMIT_TOLERANCE_MM = 0.01  #: an actual this far beyond a soft limit is an alarm


@dataclass(frozen=True)
class Alarm:
    #: sync_retract, sync_coarse, following_error, drive_fault, drive_event, data_age, overrun,
    #: stall, limit, operator, timeout, homing (a drive's homing error), phase_sensor (an
    #: implausible tooth-gap measurement), dry_run (X inside the clearance in a dry run),
    #: internal (an exception inside the run), fault (an injected fault, ``--fault``)
    kind: str
    message: str
    axis: str | None = None
    code: int | None = None
    stop: bool = True  #: triggers the synchronized stop


class Monitors:
    """Per-cycle checks.  ``windows`` is the machine profile's ``[monitor]`` table."""

    def __init__(self, windows: dict[str, Any], pitch_radius_mm: float):
        self.fine_um = float(windows["sync_fine_um"])
        self.coarse_um = float(windows["sync_coarse_um"])
        self.retract_um = float(windows["sync_retract_um"])
        self.max_age = int(windows["max_data_age_cycles"])
        self.max_overruns = int(windows["max_overruns"])
        self.following_limit = float(windows["following_error_mm"])  #: X, Y, Z, A (mm or deg)
        self.r_p_mm = pitch_radius_mm
        self.in_sync_cycles = 0  #: consecutive cycles inside the fine window
        self.max_stop_error_um = 0.0  #: largest |e| during a synchronized stop (while coupled)
        self.max_engaged_error_um = 0.0  #: largest |e| while engaged (stop included)
        self.coarse_exceeded_in_stop = 0  #: cycles outside the coarse window during a stop
        self._reported: set[tuple[str, str | None]] = set()

    def um_per_table_deg(self) -> float:
        return self.r_p_mm * math.pi / 180.0 * 1000.0

    def sync_error(
        self, err_table_deg: float, *, engaged: bool, cutting: bool, stopping: bool
    ) -> list[Alarm]:
        """Check one cycle's sync error (table degrees); returns the alarms."""
        e_um = err_table_deg * self.um_per_table_deg()
        a = abs(e_um)
        out: list[Alarm] = []
        if a <= self.fine_um:
            self.in_sync_cycles += 1
        else:
            self.in_sync_cycles = 0
        if engaged:
            self.max_engaged_error_um = max(self.max_engaged_error_um, a)
        if stopping:
            self.max_stop_error_um = max(self.max_stop_error_um, a)
            if a > self.coarse_um:
                self.coarse_exceeded_in_stop += 1
        if a > self.retract_um and not stopping:
            out.append(
                Alarm(
                    "sync_retract",
                    f"sync error {e_um:+.2f} µm beyond the retract window {self.retract_um:g} µm",
                )
            )
        elif a > self.coarse_um and cutting and not stopping:
            out.append(
                Alarm(
                    "sync_coarse", f"sync error {e_um:+.2f} µm left the coarse window {self.coarse_um:g} µm"
                )
            )
        return out

    @property
    def in_sync(self) -> bool:
        return self.in_sync_cycles >= IN_SYNC_CYCLES

    def following(self, axis: str, error_units: float, limit_units: float, unit: str) -> list[Alarm]:
        if abs(error_units) > limit_units:
            return [
                Alarm(
                    "following_error",
                    f"following error {error_units:+.4g} {unit} beyond {limit_units:.4g} {unit}",
                    axis,
                )
            ]
        return []

    def data_age(self, axis: str, age_cycles: int) -> list[Alarm]:
        if age_cycles > self.max_age:
            return self._once(
                Alarm("data_age", f"actuals {age_cycles} cycles old (limit {self.max_age})", axis)
            )
        return []

    def loop(self, consecutive_overruns: int, skipped: int) -> list[Alarm]:
        out: list[Alarm] = []
        if consecutive_overruns > self.max_overruns:
            out += self._once(
                Alarm(
                    "overrun", f"{consecutive_overruns} consecutive loop overruns (limit {self.max_overruns})"
                )
            )
        if skipped > self.max_overruns:
            out.append(
                Alarm("stall", f"loop stalled: {skipped} periods skipped at once (limit {self.max_overruns})")
            )
        return out

    def limits(self, axis: str, value: float, lo: float | None, hi: float | None, unit: str) -> list[Alarm]:
        if lo is not None and value < lo - LIMIT_TOLERANCE_MM:
            return self._once(
                Alarm("limit", f"actual {value:.4f} {unit} below the soft limit {lo:g} {unit}", axis)
            )
        if hi is not None and value > hi + LIMIT_TOLERANCE_MM:
            return self._once(
                Alarm("limit", f"actual {value:.4f} {unit} above the soft limit {hi:g} {unit}", axis)
            )
        return []

    def _once(self, alarm: Alarm) -> list[Alarm]:
        key = (alarm.kind, alarm.axis)
        if key in self._reported:
            return []
        self._reported.add(key)
        return [alarm]
