"""The EDS of the hobsync reference CiA 402 drive, generated from a Python table.

Every index and code in the table is a name of :mod:`hobsync.drivers.cia402.objects`, the
same names the driver and the simulator use.

``profiles/drives/hobsync-cia402.eds`` is the output of :func:`render_eds`; a test checks
that the shipped file equals it.  Regenerate with::

    python -m hobsync.simulators.cia402_eds > profiles/drives/hobsync-cia402.eds

The default PDO mapping here equals the one in ``profiles/drives/hobsync-cia402.toml`` so
that a client which only reads the mapping (canopen's ``BaseNode402``) works unchanged:

========  ==========================================================  =====
PDO       objects                                                     bytes
========  ==========================================================  =====
RPDO1     controlword 0x6040 u16, target position 0x607A i32,          7
          modes of operation 0x6060 i8
RPDO2     target velocity 0x60FF i32, velocity offset 0x60B1 i32       8
TPDO1     statusword 0x6041 u16, position actual 0x6064 i32,           7
          modes of operation display 0x6061 i8
TPDO2     velocity actual 0x606C i32, error code 0x603F u16            6
========  ==========================================================  =====

All four are synchronous (transmission type 1: RPDOs applied and TPDOs sent on every
SYNC).  PDO 3 and 4 exist but are disabled (COB-ID bit 31).  The quick-stop deceleration
0x6085 (counts/s^2, PDO-mappable: the lean profile sends it in RPDO2) defaults to the drive
model's ramp (:data:`QUICK_STOP_DECELERATION_DEFAULT`).  The digital inputs 0x60FD
(UNSIGNED32, PDO-mappable; bit 16 the tooth-gap probe of a simulated pre-cut gear,
:mod:`hobsync.simulators.probe_gear`) are mapped by ``hobsync-cia402-probe.toml`` in TPDO3.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from hobsync.drivers.cia402 import objects as o

from .drive_params import DriveModelParams, decel_counts_per_s2

# CiA 301 data types
INT8, INT16, INT32 = o.INTEGER8, o.INTEGER16, o.INTEGER32
UINT8, UINT16, UINT32, VSTRING = o.UNSIGNED8, o.UNSIGNED16, o.UNSIGNED32, o.VISIBLE_STRING

#: 0x6085 default, counts/s^2: the drive model's quick-stop ramp at its encoder resolution
QUICK_STOP_DECELERATION_DEFAULT = decel_counts_per_s2(DriveModelParams())
VENDOR_ID = 0x00000E5C  #: unregistered, for the simulator only
PRODUCT_CODE = 0x00000402
REVISION = 0x00010000
#: 0x6502: PV, HM, CSP, CSV
SUPPORTED_MODES = sum(1 << bit for bit in o.MODE_SUPPORT_BIT.values())
PDO_COUNT = 4  #: RPDOs and TPDOs 1..4; 3 and 4 are disabled
PDO_ENABLED = 2  #: PDOs 1 and 2 are enabled
MAPPING_ENTRIES = 8  #: mapped-object sub-indices per mapping parameter


@dataclass(frozen=True)
class Var:
    name: str
    data_type: int
    access: str  # ro, rw, wo, const
    default: str = "0"
    pdo: bool = False


@dataclass(frozen=True)
class Obj:
    index: int
    name: str
    var: Var | None = None  #: a plain variable (ObjectType 7)
    subs: tuple[Var, ...] = ()  #: a record (ObjectType 9): sub 0 first
    mandatory: bool = False


def _comm(name: str, cob: str, trans: int, tpdo: bool) -> Obj:
    subs = [
        Var("Highest sub-index supported", UINT8, "const", "5" if tpdo else "2"),
        Var("COB-ID used by PDO", UINT32, "rw", cob),
        Var("Transmission type", UINT8, "rw", f"{trans}"),
    ]
    if tpdo:
        subs += [
            Var("Inhibit time", UINT16, "rw", "0"),
            Var("Reserved", UINT8, "rw", "0"),
            Var("Event timer", UINT16, "rw", "0"),
        ]
    return Obj(0, name, subs=tuple(subs))


def _mapping(name: str, entries: tuple[int, ...]) -> Obj:
    subs = [Var("Number of mapped objects", UINT8, "rw", f"{len(entries)}")]
    for i in range(MAPPING_ENTRIES):
        value = entries[i] if i < len(entries) else 0
        subs.append(Var(f"Mapped object {i + 1}", UINT32, "rw", f"0x{value:08X}"))
    return Obj(0, name, subs=tuple(subs))


def _entry(index: int, bits: int, sub: int = 0) -> int:
    return (index << 16) | (sub << 8) | bits


RPDO_MAPS = (
    (_entry(o.CONTROLWORD, 16), _entry(o.TARGET_POSITION, 32), _entry(o.MODES_OF_OPERATION, 8)),
    (_entry(o.TARGET_VELOCITY, 32), _entry(o.VELOCITY_OFFSET, 32)),
    (),
    (),
)
TPDO_MAPS = (
    (_entry(o.STATUSWORD, 16), _entry(o.POSITION_ACTUAL, 32), _entry(o.MODES_OF_OPERATION_DISPLAY, 8)),
    (_entry(o.VELOCITY_ACTUAL, 32), _entry(o.ERROR_CODE, 16)),
    (),
    (),
)


def _pdo_cob(base: int, n: int) -> str:
    """The EDS default COB-ID of PDO ``n + 1`` (0-based ``n``): node-relative, disabled
    beyond the enabled ones."""
    cob = base + o.COB_PDO_STEP * n
    return f"$NODEID+0x{cob if n < PDO_ENABLED else cob | o.PDO_INVALID:X}"


def _communication_objects() -> list[Obj]:
    """CiA 301 objects 0x1000..0x1018."""
    return [
        Obj(
            o.DEVICE_TYPE,
            "Device type",
            Var("Device type", UINT32, "ro", f"0x{o.DEVICE_TYPE_SERVO:08X}"),
            mandatory=True,
        ),
        Obj(o.ERROR_REGISTER, "Error register", Var("Error register", UINT8, "ro", "0"), mandatory=True),
        Obj(
            o.COB_ID_SYNC_OBJECT,
            "COB-ID SYNC message",
            Var("COB-ID SYNC message", UINT32, "rw", f"0x{o.COB_SYNC:08X}"),
        ),
        Obj(
            o.COMM_CYCLE_PERIOD,
            "Communication cycle period",
            Var("Communication cycle period", UINT32, "rw", "0"),
        ),
        Obj(
            o.MANUFACTURER_DEVICE_NAME,
            "Manufacturer device name",
            Var("Manufacturer device name", VSTRING, "const", "hobsync-cia402-sim"),
        ),
        Obj(
            o.COB_ID_EMCY_OBJECT, "COB-ID EMCY", Var("COB-ID EMCY", UINT32, "rw", f"$NODEID+0x{o.COB_EMCY:X}")
        ),
        Obj(
            o.CONSUMER_HEARTBEAT,
            "Consumer heartbeat time",
            subs=(
                Var("Highest sub-index supported", UINT8, "const", "1"),
                Var("Consumer heartbeat time 1", UINT32, "rw", "0"),
            ),
        ),
        Obj(
            o.PRODUCER_HEARTBEAT, "Producer heartbeat time", Var("Producer heartbeat time", UINT16, "rw", "0")
        ),
        Obj(
            o.IDENTITY,
            "Identity object",
            subs=(
                Var("Highest sub-index supported", UINT8, "const", "4"),
                Var("Vendor-ID", UINT32, "ro", f"0x{VENDOR_ID:08X}"),
                Var("Product code", UINT32, "ro", f"0x{PRODUCT_CODE:08X}"),
                Var("Revision number", UINT32, "ro", f"0x{REVISION:08X}"),
                Var("Serial number", UINT32, "ro", "0"),
            ),
            mandatory=True,
        ),
    ]


def _pdo_objects() -> list[Obj]:
    """The PDO communication and mapping parameters 0x1400..0x1A03."""
    objs: list[Obj] = []
    for n in range(PDO_COUNT):
        c = _comm(f"RPDO communication parameter {n + 1}", _pdo_cob(o.COB_RPDO1, n), 1, tpdo=False)
        objs.append(Obj(o.RPDO_COMM + n, c.name, subs=c.subs))
    for n in range(PDO_COUNT):
        c = _mapping(f"RPDO mapping parameter {n + 1}", RPDO_MAPS[n])
        objs.append(Obj(o.RPDO_MAPPING + n, c.name, subs=c.subs))
    for n in range(PDO_COUNT):
        c = _comm(f"TPDO communication parameter {n + 1}", _pdo_cob(o.COB_TPDO1, n), 1, tpdo=True)
        objs.append(Obj(o.TPDO_COMM + n, c.name, subs=c.subs))
    for n in range(PDO_COUNT):
        c = _mapping(f"TPDO mapping parameter {n + 1}", TPDO_MAPS[n])
        objs.append(Obj(o.TPDO_MAPPING + n, c.name, subs=c.subs))
    return objs


def _drive_objects() -> list[Obj]:
    """CiA 402 objects 0x6007..0x6502."""
    return [
        Obj(
            o.ABORT_CONNECTION_OPTION,
            "Abort connection option code",
            Var("Abort connection option code", INT16, "rw", "1"),
        ),
        Obj(o.ERROR_CODE, "Error code", Var("Error code", UINT16, "ro", "0", pdo=True)),
        Obj(o.CONTROLWORD, "Controlword", Var("Controlword", UINT16, "rw", "0", pdo=True)),
        Obj(o.STATUSWORD, "Statusword", Var("Statusword", UINT16, "ro", "0", pdo=True)),
        Obj(o.QUICK_STOP_OPTION, "Quick stop option code", Var("Quick stop option code", INT16, "rw", "2")),
        Obj(
            o.FAULT_REACTION_OPTION,
            "Fault reaction option code",
            Var("Fault reaction option code", INT16, "rw", "2"),
        ),
        Obj(o.MODES_OF_OPERATION, "Modes of operation", Var("Modes of operation", INT8, "rw", "8", pdo=True)),
        Obj(
            o.MODES_OF_OPERATION_DISPLAY,
            "Modes of operation display",
            Var("Modes of operation display", INT8, "ro", "0", pdo=True),
        ),
        Obj(
            o.POSITION_ACTUAL,
            "Position actual value",
            Var("Position actual value", INT32, "ro", "0", pdo=True),
        ),
        Obj(
            o.FOLLOWING_ERROR_WINDOW,
            "Following error window",
            Var("Following error window", UINT32, "rw", "524288"),
        ),
        Obj(
            o.VELOCITY_ACTUAL,
            "Velocity actual value",
            Var("Velocity actual value", INT32, "ro", "0", pdo=True),
        ),
        Obj(o.TARGET_POSITION, "Target position", Var("Target position", INT32, "rw", "0", pdo=True)),
        Obj(
            o.QUICK_STOP_DECELERATION,
            "Quick stop deceleration",
            Var("Quick stop deceleration", UINT32, "rw", f"{QUICK_STOP_DECELERATION_DEFAULT}", pdo=True),
        ),
        Obj(o.HOMING_METHOD, "Homing method", Var("Homing method", INT8, "rw", "35")),
        Obj(o.VELOCITY_OFFSET, "Velocity offset", Var("Velocity offset", INT32, "rw", "0", pdo=True)),
        Obj(
            o.INTERPOLATION_PERIOD,
            "Interpolation time period",
            subs=(
                Var("Highest sub-index supported", UINT8, "const", "2"),
                Var("Interpolation time period value", UINT8, "rw", "2"),
                Var("Interpolation time index", INT8, "rw", "-3"),
            ),
        ),
        Obj(
            o.FOLLOWING_ERROR_ACTUAL,
            "Following error actual value",
            Var("Following error actual value", INT32, "ro", "0", pdo=True),
        ),
        Obj(
            o.POSITION_DEMAND,
            "Position demand value",
            Var("Position demand value", INT32, "ro", "0", pdo=True),
        ),
        Obj(o.DIGITAL_INPUTS, "Digital inputs", Var("Digital inputs", UINT32, "ro", "0", pdo=True)),
        Obj(o.TARGET_VELOCITY, "Target velocity", Var("Target velocity", INT32, "rw", "0", pdo=True)),
        Obj(
            o.SUPPORTED_DRIVE_MODES,
            "Supported drive modes",
            Var("Supported drive modes", UINT32, "ro", f"0x{SUPPORTED_MODES:08X}"),
        ),
    ]


def objects() -> list[Obj]:
    """The object dictionary, in index order."""
    return _communication_objects() + _pdo_objects() + _drive_objects()


def _var_lines(v: Var) -> list[str]:
    return [
        f"ParameterName={v.name}",
        "ObjectType=0x7",
        f"DataType=0x{v.data_type:04X}",
        f"AccessType={v.access}",
        f"DefaultValue={v.default}",
        f"PDOMapping={1 if v.pdo else 0}",
    ]


def render_eds() -> str:
    """The EDS text (CiA 306), deterministic: no dates, no host data."""
    objs = objects()
    lines = [
        "; hobsync reference CiA 402 servo drive (simulated).  Generated by",
        "; `python -m hobsync.simulators.cia402_eds`; do not edit by hand.",
        "",
        "[FileInfo]",
        "FileName=hobsync-cia402.eds",
        "FileVersion=1",
        "FileRevision=0",
        "EDSVersion=4.0",
        "Description=hobsync reference CiA 402 drive for the simulator and tests",
        "CreatedBy=hobsync",
        "",
        "[DeviceInfo]",
        "VendorName=hobsync",
        f"VendorNumber=0x{VENDOR_ID:08X}",
        "ProductName=hobsync-cia402-sim",
        f"ProductNumber=0x{PRODUCT_CODE:08X}",
        "BaudRate_125=1",
        "BaudRate_250=1",
        "BaudRate_500=1",
        "BaudRate_1000=1",
        "SimpleBootUpSlave=1",
        "SimpleBootUpMaster=0",
        "Granularity=8",
        "DynamicChannelsSupported=0",
        "GroupMessaging=0",
        "LSS_Supported=0",
        "NrOfRXPDO=4",
        "NrOfTXPDO=4",
        "",
        "[DummyUsage]",
        "Dummy0001=0",
        "Dummy0002=0",
        "Dummy0003=0",
        "Dummy0004=0",
        "Dummy0005=0",
        "Dummy0006=0",
        "Dummy0007=0",
        "",
    ]
    mandatory = [obj for obj in objs if obj.mandatory]
    optional = [obj for obj in objs if not obj.mandatory]
    for title, group in (("MandatoryObjects", mandatory), ("OptionalObjects", optional)):
        lines.append(f"[{title}]")
        lines.append(f"SupportedObjects={len(group)}")
        lines += [f"{i + 1}=0x{obj.index:04X}" for i, obj in enumerate(group)]
        lines.append("")
    lines += ["[ManufacturerObjects]", "SupportedObjects=0", ""]
    for obj in objs:
        lines.append(f"[{obj.index:04X}]")
        if obj.var is not None:
            lines += _var_lines(obj.var)
            lines.append("")
            continue
        lines += [f"ParameterName={obj.name}", "ObjectType=0x9", f"SubNumber={len(obj.subs)}", ""]
        for sub, v in enumerate(obj.subs):
            lines.append(f"[{obj.index:04X}sub{sub}]")
            lines += _var_lines(v)
            lines.append("")
    return "\n".join(lines)


def main() -> int:
    sys.stdout.write(render_eds())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
