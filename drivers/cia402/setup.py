"""Configuration of one CiA 402 node: the static checks, then SDO writes read back.

Before any traffic (:meth:`Cia402Drive.__init__
<hobsync.drivers.cia402.drive.Cia402Drive>`): the cycle must be representable in 0x1006
(whole µs) and 0x60C2 (:func:`interpolation_period`), and the EDS must hold every object
the driver and the profile need, PDO-mappable and of the profile's size
(:func:`load_eds`).

In :meth:`~hobsync.drivers.cia402.drive.Cia402Drive.configure` (blocking allowed there),
:class:`NodeSetup` reads and writes by SDO: every value written is read back (a mismatch
is a :class:`DriveConfigError` naming the object), 0x6502 is checked against the profile's
modes, and the profile's PDO mapping is written, the other PDOs disabled, and all read
back (a mismatch names the PDO and the objects).
"""

from __future__ import annotations

import math
from typing import Any

import can
import canopen
from canopen.pdo.base import PdoMap

from hobsync.controller.errors import BusError, DriveConfigError, DriveError, DriveTimeout
from hobsync.drivers.base import Mode

from . import objects as o
from .profile import Cia402Profile, PdoSpec
from .transport import import_od

#: Objects every CiA 402 drive must have for this driver (index -> what it is for).
REQUIRED_OBJECTS: dict[int, str] = {
    o.DEVICE_TYPE: "device type",
    o.COMM_CYCLE_PERIOD: "communication cycle period (SYNC period)",
    o.CONSUMER_HEARTBEAT: "consumer heartbeat time (the drive watches the master)",
    o.PRODUCER_HEARTBEAT: "producer heartbeat time",
    o.ABORT_CONNECTION_OPTION: "abort connection option code",
    o.CONTROLWORD: "controlword",
    o.STATUSWORD: "statusword",
    o.QUICK_STOP_OPTION: "quick stop option code",
    o.FAULT_REACTION_OPTION: "fault reaction option code",
    o.MODES_OF_OPERATION: "modes of operation",
    o.POSITION_ACTUAL: "position actual value",
    o.FOLLOWING_ERROR_WINDOW: "following error window",
    o.INTERPOLATION_PERIOD: "interpolation time period",
}
MODE_OBJECTS: dict[Mode, dict[int, str]] = {
    Mode.CSP: {o.TARGET_POSITION: "target position"},
    Mode.CSV: {o.TARGET_VELOCITY: "target velocity"},
    Mode.PROFILE_VELOCITY: {o.TARGET_VELOCITY: "target velocity"},
    Mode.HOMING: {o.HOMING_METHOD: "homing method"},
}
SDO_ERRORS = (canopen.SdoAbortedError, canopen.SdoCommunicationError, can.CanError)


def interpolation_period(cycle_s: float) -> tuple[int, int]:
    """0x60C2 (value, power-of-ten index) for ``cycle_s``: value 1..255, index 0..-6,
    e.g. 0.002 s -> (2, -3), 0.00125 s -> (125, -5).  Raises ValueError when ``cycle_s``
    is not representable so."""
    for exponent in range(0, -7, -1):
        value = cycle_s * 10.0 ** (-exponent)
        rounded = round(value)
        if 1 <= rounded <= 255 and math.isclose(value, rounded, rel_tol=1e-9, abs_tol=1e-9):
            return rounded, exponent
    raise ValueError(f"cycle {cycle_s!r} s is not value*10^index with value 1..255, index 0..-6")


def check_cycle(cycle_s: Any, profile: Cia402Profile, axis: str) -> tuple[tuple[int, int], int]:
    """(0x60C2 (value, index), 0x1006 µs) of the engine cycle ``cycle_s``, or a
    :class:`DriveConfigError` naming the rule."""
    c = cycle_s
    if not isinstance(c, int | float) or not math.isfinite(c) or c <= 0:
        raise DriveConfigError(f"cycle_s must be a positive number of seconds, is {c!r}", axis=axis)
    if c < profile.min_cycle_s:
        raise DriveConfigError(
            f"cycle {c} s is shorter than the drive's minimum {profile.min_cycle_s} s "
            f"({profile.path}: drive.min_cycle_s)",
            axis=axis,
        )
    try:
        interp = interpolation_period(c)
    except ValueError as exc:
        raise DriveConfigError(f"0x60C2 interpolation period: {exc}", axis=axis) from exc
    cycle_us = round(c * 1e6)
    if abs(cycle_us - c * 1e6) > 1e-6 or cycle_us > o.UINT32_MAX:
        raise DriveConfigError(f"cycle {c} s is not a whole number of µs for 0x1006", axis=axis)
    return interp, cycle_us


def setup_writes(
    profile: Cia402Profile, cycle_us: int, interp: tuple[int, int], first_mode: Mode
) -> list[tuple[int, int, int, str]]:
    """(index, sub-index, value, what) written by SDO and read back in configure():
    the cycle (0x1006, 0x60C2), the profile's options and the first mode."""
    p = profile
    value, index = interp
    writes: list[tuple[int, int, int, str]] = [
        (o.COMM_CYCLE_PERIOD, 0, cycle_us, "SYNC period [µs]"),
        (o.INTERPOLATION_PERIOD, 1, value, "interpolation period value"),
        (o.INTERPOLATION_PERIOD, 2, index, "interpolation period index (power of ten)"),
        (o.FOLLOWING_ERROR_WINDOW, 0, p.following_error_window_counts, "following error window [counts]"),
        (o.QUICK_STOP_OPTION, 0, p.quick_stop_option, "quick stop option code"),
        (o.FAULT_REACTION_OPTION, 0, p.fault_reaction_option, "fault reaction option code"),
        (o.ABORT_CONNECTION_OPTION, 0, p.abort_connection_option, "abort connection option code"),
    ]
    if Mode.HOMING in p.modes:
        writes.append((o.HOMING_METHOD, 0, p.homing_method, "homing method"))
    writes.append((o.MODES_OF_OPERATION, 0, first_mode.value, "modes of operation"))
    return writes


def load_eds(profile: Cia402Profile, node_id: int, axis: str) -> canopen.ObjectDictionary:
    """The profile's EDS as node ``node_id``, refused (naming every missing or unusable
    object) unless it holds what the driver and the profile need."""
    path = profile.eds_path
    try:
        od = import_od(path, node_id)
    except Exception as exc:
        raise DriveConfigError(f"EDS {path!r} cannot be loaded: {exc!r}", axis=axis) from exc
    need = dict(REQUIRED_OBJECTS)
    for mode in profile.modes:
        need.update(MODE_OBJECTS[mode])
    problems = [f"0x{i:04X} ({what})" for i, what in sorted(need.items()) if i not in od]
    for pdos, com, mapping in (
        (profile.rpdos, o.RPDO_COMM, o.RPDO_MAPPING),
        (profile.tpdos, o.TPDO_COMM, o.TPDO_MAPPING),
    ):
        for p in pdos:
            for base, what in ((com, "communication"), (mapping, "mapping")):
                if base + p.number - 1 not in od:
                    problems.append(f"0x{base + p.number - 1:04X} ({p.label} {what} parameter)")
            for obj in p.objects:
                problems += _mapping_problem(od, obj, p)
    if problems:
        raise DriveConfigError(
            f"EDS {path!r} cannot run profile {profile.path!r}: missing or unusable objects: "
            + "; ".join(problems),
            axis=axis,
        )
    return od


def _mapping_problem(od: canopen.ObjectDictionary, obj: Any, p: PdoSpec) -> list[str]:
    if obj.index not in od:
        return [f"0x{obj.index:04X} ({obj.name}, mapped in {p.label})"]
    entry = od[obj.index]
    if not isinstance(entry, canopen.objectdictionary.ODVariable):
        if obj.subindex not in entry:
            return [f"0x{obj.index:04X}:{obj.subindex:02X} ({obj.name}, mapped in {p.label})"]
        entry = entry[obj.subindex]
    out = []
    if not entry.pdo_mappable:
        out.append(f"0x{obj.index:04X} ({obj.name}) is not PDO-mappable in the EDS ({p.label})")
    if len(entry) != obj.bits:
        out.append(f"0x{obj.index:04X} ({obj.name}) is {len(entry)} bits in the EDS, {obj.bits} in {p.label}")
    return out


def sdo_error(what: str, exc: Exception, axis: str) -> DriveError:
    """The typed error of a failed SDO transfer: refused -> DriveConfigError, no answer ->
    DriveTimeout, anything else -> BusError."""
    if isinstance(exc, canopen.SdoAbortedError):
        err: DriveError = DriveConfigError(f"{what}: the drive refused: {exc}", axis=axis)
    elif isinstance(exc, canopen.SdoCommunicationError):
        err = DriveTimeout(f"{what}: no SDO answer ({exc})", axis=axis)
    else:
        err = BusError(f"{what}: {exc!r}", axis=axis)
    err.__cause__ = exc
    return err


class NodeSetup:
    """SDO access to one node during configuration (blocking), every write read back."""

    def __init__(self, node: canopen.RemoteNode, axis: str, bus_spec: str):
        self.node = node
        self.node_id: int = node.id
        self.axis = axis
        self.bus_spec = bus_spec

    def _var(self, index: int, sub: int) -> canopen.sdo.SdoVariable:
        entry = self.node.sdo[index]
        return entry if isinstance(entry, canopen.sdo.SdoVariable) else entry[sub]

    def read(self, index: int, sub: int, what: str, boot_check: bool = False) -> int:
        """Read ``index:sub``; with ``boot_check`` silence means the node is not there."""
        try:
            return int(self._var(index, sub).raw)
        except canopen.SdoCommunicationError as exc:
            if boot_check:
                raise DriveTimeout(
                    f"node {self.node_id} does not answer SDO ({what}): never booted, wrong node id, "
                    f"or not on bus {self.bus_spec!r}",
                    axis=self.axis,
                ) from exc
            raise sdo_error(f"reading {what}", exc, self.axis) from exc
        except (canopen.SdoAbortedError, can.CanError) as exc:
            raise sdo_error(f"reading {what}", exc, self.axis) from exc

    def write_verify(self, index: int, sub: int, value: int, what: str) -> None:
        """Write ``value`` and read it back."""
        label = f"0x{index:04X}:{sub:02X} {what} = {value}"
        try:
            obj = self._var(index, sub)
            obj.raw = value
            back = int(obj.raw)
        except SDO_ERRORS as exc:
            raise sdo_error(f"writing {label}", exc, self.axis) from exc
        if back != value:
            raise DriveConfigError(f"{label}: read back {back}", axis=self.axis)

    def setup_stop_decel(self, profile: Cia402Profile) -> int:
        """0x6085 at configure: the profile's (or drive option's)
        ``quick_stop_deceleration_counts_per_s2`` written and read back when set, else the
        drive's own value read (0 when its EDS has no 0x6085)."""
        value = profile.quick_stop_deceleration_counts_per_s2
        if value:
            self.write_verify(o.QUICK_STOP_DECELERATION, 0, value, "quick stop deceleration [counts/s^2]")
            return value
        if o.QUICK_STOP_DECELERATION not in self.node.object_dictionary:
            return 0
        return self.read(o.QUICK_STOP_DECELERATION, 0, "0x6085 quick stop deceleration")

    def check_supported_modes(self, profile: Cia402Profile) -> None:
        """0x6502 (when the EDS has it) must offer every mode of the profile."""
        if o.SUPPORTED_DRIVE_MODES not in self.node.object_dictionary:
            return
        bits = self.read(o.SUPPORTED_DRIVE_MODES, 0, "0x6502 supported drive modes")
        missing = [m.name for m in profile.modes if not bits >> o.MODE_SUPPORT_BIT[m] & 1]
        if missing:
            raise DriveConfigError(
                f"0x6502 supported drive modes 0x{bits:08X} lacks {', '.join(sorted(missing))} "
                f"(asked for by {profile.path})",
                axis=self.axis,
            )

    def map_pdos(self, profile: Cia402Profile) -> None:
        """Write the profile's PDO mapping, disable the other PDOs, read all back by SDO."""
        node = self.node
        wanted = {("rpdo", p.number): p for p in profile.rpdos}
        wanted |= {("tpdo", p.number): p for p in profile.tpdos}
        directions = (("rpdo", node.rpdo.map, o.rpdo_cob_id), ("tpdo", node.tpdo.map, o.tpdo_cob_id))
        try:
            for direction, maps, cob_id in directions:
                for number, m in maps.items():
                    spec = wanted.get((direction, number))
                    cob = cob_id(number, self.node_id)
                    if spec is None:
                        m.com_record[1].raw = cob | o.PDO_INVALID
                        continue
                    m.clear()
                    for obj in spec.objects:
                        m.add_variable(obj.index, obj.subindex, obj.bits)
                    m.cob_id = cob
                    m.trans_type = spec.transmission
                    m.enabled = True
                    m.save()
            for maps in (node.rpdo.map, node.tpdo.map):
                for m in maps.values():
                    m.read()
        except SDO_ERRORS as exc:
            raise sdo_error("writing the PDO mapping", exc, self.axis) from exc
        problems: list[str] = []
        for (direction, number), spec in sorted(wanted.items()):
            maps = node.rpdo.map if direction == "rpdo" else node.tpdo.map
            problems += _readback_problems(spec, maps[number])
        for direction, maps, _cob_id in directions:
            for number, m in maps.items():
                if (direction, number) not in wanted and m.enabled:
                    problems.append(f"{direction.upper()}{number} should be disabled but reads back enabled")
        if problems:
            raise DriveConfigError("PDO mapping read-back mismatch: " + "; ".join(problems), axis=self.axis)


def _readback_problems(spec: PdoSpec, m: PdoMap) -> list[str]:
    want = [(obj.index, obj.subindex, obj.bits) for obj in spec.objects]
    got = [(v.index, v.subindex, v.length) for v in m.map]
    out = []
    if got != want:

        def fmt(entries: list[tuple[int, int, int]]) -> str:
            return ", ".join(f"0x{i:04X}:{s:02X}/{b}" for i, s, b in entries)

        out.append(f"{spec.label} maps [{fmt(got)}] but the profile asks for [{fmt(want)}]")
    if not m.enabled:
        out.append(f"{spec.label} reads back disabled")
    if m.trans_type != spec.transmission:
        out.append(
            f"{spec.label} transmission type reads back {m.trans_type}, profile asks for {spec.transmission}"
        )
    return out
