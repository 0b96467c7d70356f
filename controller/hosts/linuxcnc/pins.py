"""The pins of the ``hobsync`` HAL component and the codes it shows on them (docs/linuxcnc.md).

Import-light: no ``hal`` here (the types are names), so the CLI's checks and the docs' tests
need no LinuxCNC.  Units are in the names; HAL has no string pins, so texts (alarms, prompts)
go to the component's log and their codes to ``fault-code``.
"""

from __future__ import annotations

from fractions import Fraction
from typing import Any

#: ``state`` (s32): the controller's state (docs/control.md)
STATE_CODES: dict[str, int] = {
    "idle": 0,
    "homing": 1,
    "ready": 2,
    "running": 3,
    "hold": 4,
    "awaiting": 5,
    "stopping": 6,
    "fault": 7,
    "estop": 8,
}

#: ``fault-code`` (s32): the cause of the newest stop that the operator did not ask for:
#: the controller's alarm kinds (controller/runtime/monitors.py ``Alarm.kind``) ...
ALARM_CODES: dict[str, int] = {
    "sync_retract": 1,
    "sync_coarse": 2,
    "following_error": 3,
    "drive_fault": 4,
    "drive_event": 5,
    "data_age": 6,
    "overrun": 7,
    "stall": 8,
    "limit": 9,
    "timeout": 10,
    "homing": 11,
    "phase_sensor": 12,
    "dry_run": 13,
    "internal": 14,
    "fault": 15,
    "operator": 16,
}
ALARM_OTHER = 99  #: an alarm kind this table does not know yet
#: ... and the host's own causes
HOST_WATCHDOG = 100  #: ``watchdog-in`` did not toggle within TIMEOUT_WATCHDOG_S
HOST_ESTOP = 101  #: ``estop-ok`` fell
HOST_ENABLE = 102  #: ``enable`` fell while the machine moved

#: (name, type, direction) of every pin but the per-axis ones; types and directions are the
#: ``hal`` module's constant names without ``HAL_``
PINS: tuple[tuple[str, str, str], ...] = (
    ("enable", "BIT", "IN"),
    ("job-index", "S32", "IN"),
    ("cycle-start", "BIT", "IN"),
    ("feed-hold", "BIT", "IN"),
    ("cycle-stop", "BIT", "IN"),
    ("reset", "BIT", "IN"),
    ("confirm", "BIT", "IN"),
    ("feed-override", "FLOAT", "IN"),
    ("hob-override", "FLOAT", "IN"),
    ("estop-ok", "BIT", "IN"),
    ("watchdog-in", "BIT", "IN"),
    ("state", "S32", "OUT"),
    ("job-loaded", "S32", "OUT"),
    ("coupled", "BIT", "OUT"),
    ("in-sync", "BIT", "OUT"),
    ("sync-error-um", "FLOAT", "OUT"),
    ("sync-error-rms-um", "FLOAT", "OUT"),
    ("part", "S32", "OUT"),
    ("parts", "S32", "OUT"),
    ("progress", "FLOAT", "OUT"),
    ("time-left-s", "FLOAT", "OUT"),
    ("awaiting", "BIT", "OUT"),
    ("referenced", "BIT", "OUT"),
    ("fault", "BIT", "OUT"),
    ("fault-code", "S32", "OUT"),
    ("watchdog-ok", "BIT", "OUT"),
    ("refused", "S32", "OUT"),
    ("hob-rpm", "FLOAT", "OUT"),
    ("table-rpm", "FLOAT", "OUT"),
    ("updates", "S32", "OUT"),
)


def axis_pins(axes: dict[str, bool]) -> list[tuple[str, str, str, str, float]]:
    """Per axis (letter -> rotary): (pin, type, direction, status key, scale from the
    status's deg / deg/s / mm / mm/s): ``pos-b-deg``, ``vel-b-rpm``, ``pos-x-mm``,
    ``vel-x-mm-per-s``, ``enabled-x``."""
    out: list[tuple[str, str, str, str, float]] = []
    for letter, rotary in axes.items():
        low = letter.lower()
        if rotary:
            out += [(f"pos-{low}-deg", "FLOAT", "OUT", "position", 1.0)]
            out += [(f"vel-{low}-rpm", "FLOAT", "OUT", "velocity", 1.0 / 6.0)]
        else:
            out += [(f"pos-{low}-mm", "FLOAT", "OUT", "position", 1.0)]
            out += [(f"vel-{low}-mm-per-s", "FLOAT", "OUT", "velocity", 1.0)]
        out.append((f"enabled-{low}", "BIT", "OUT", "enabled", 1.0))
    return out


S32_MAX = (1 << 31) - 1
U32_MAX = (1 << 32) - 1


def ratio_params(k: Fraction) -> tuple[int, int, bool]:
    """``k`` as an s32 numerator and a u32 denominator: (num, den, exact).  A fraction that
    does not fit is the nearest one that does (a fixed gain error, never a drift)."""
    if abs(k.numerator) <= S32_MAX and k.denominator <= U32_MAX:
        return k.numerator, k.denominator, True
    best = k.limit_denominator(U32_MAX)
    den_cap = U32_MAX
    while abs(best.numerator) > S32_MAX and den_cap > 1:  # a large K: fewer denominator bits
        den_cap //= 2
        best = k.limit_denominator(den_cap)
    if abs(best.numerator) > S32_MAX:
        raise ValueError(f"the ratio {float(k):.6g} does not fit an s32 numerator")
    return best.numerator, best.denominator, best == k


def egb_params(gearbox: Any) -> dict[str, tuple[int, int, bool]]:
    """The ``hobsync_egb`` parameters of an
    :class:`~hobsync.controller.kinematics.egb.ElectronicGearbox`: ``kb``, ``ky``, ``kz`` ->
    (num, den, exact)."""
    return {"kb": ratio_params(gearbox.a), "ky": ratio_params(gearbox.b), "kz": ratio_params(gearbox.c)}
