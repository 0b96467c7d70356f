"""The one exception tree of hobsync.

::

    HobsyncError
     +-- ProfileError            bad profile data: lists every problem (file, table.key, rule)
     +-- KinematicsError         a geometry that cannot mesh (Theorem A fails, base pitches differ)
     +-- DriveError              anything from a drive or a bus; never swallowed
     |    +-- DriverLoadError    a driver entry point that cannot be imported
     |    +-- DriveConfigError   a drive that refuses or mismatches its configuration
     |    +-- DriveFault         the drive reports a fault (EMCY, 0x603F, Modbus alarm)
     |    +-- DriveTimeout       no answer in time (SDO, TPDO age, heartbeat, Modbus)
     |    +-- BusError           the bus itself failed (bus-off, disconnect, send error)
     |    +-- CommandOwnershipError  a second writer tried to command an axis
     +-- ControllerError         the cyclic engine or the sequencer refused or aborted
     +-- UsageError              a command line that cannot be carried out

User mistakes (``ProfileError``, ``KinematicsError``, ``UsageError``) are printed by the CLI without a
traceback and give exit code 2.
"""

from __future__ import annotations

from dataclasses import dataclass


class HobsyncError(Exception):
    """Base of every error hobsync raises on purpose."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong in a profile."""

    file: str  #: path of the profile as the user named it
    key: str  #: dotted ``table.key``
    rule: str  #: the rule broken, in plain words

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.rule}"


class ProfileError(HobsyncError):
    """Every problem found in user input (profiles, drive maps, run records), reported together."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        n = len(self.problems)
        files = {p.file for p in self.problems}
        if files and all(f.endswith((".npz", ".jsonl", ".part", ".part.meta.json")) for f in files):
            kind = "records"
        elif files and all(f.startswith("(") for f in files):
            kind = "arguments"
        else:
            kind = "profiles"
        head = f"{n} problem{'s' if n != 1 else ''} in the {kind}:"
        super().__init__("\n".join([head, *(f"  - {p}" for p in self.problems)]))


class KinematicsError(HobsyncError):
    """A gear/hob/machine combination that cannot work geometrically."""


class DriveError(HobsyncError):
    """An error from a drive or a bus.  ``axis`` names the machine axis when known."""

    def __init__(self, message: str, *, axis: str | None = None, code: int | None = None):
        self.axis = axis
        self.code = code
        prefix = f"axis {axis}: " if axis else ""
        suffix = f" (code 0x{code:04X})" if code is not None else ""
        super().__init__(f"{prefix}{message}{suffix}")


class DriverLoadError(DriveError):
    """A driver named in a profile could not be found or imported."""


class DriveConfigError(DriveError):
    """A drive refused its configuration, or read-back did not match."""


class DriveFault(DriveError):
    """The drive reports a fault."""


class DriveTimeout(DriveError):
    """A drive or bus did not answer in time."""


class BusError(DriveError):
    """The bus failed (bus-off, disconnect, send or receive error)."""


class CommandOwnershipError(DriveError):
    """An axis command has exactly one writer; a second one tried to claim it."""


class ControllerError(HobsyncError):
    """The cyclic engine or the job sequencer refused to run or aborted."""


class UsageError(HobsyncError):
    """A command line that cannot be carried out (exit 2), found before anything moves."""
