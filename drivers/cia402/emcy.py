"""CANopen emergency (EMCY) error codes as readable messages.  Pure: no protocol library.

An EMCY frame (CiA 301) carries a 16-bit error code, the error register 0x1001 and five
manufacturer bytes.  The codes below are the ones a CiA 402 servo drive sends most
(CiA 301 table 21 and CiA 402 annex); everything else is described by its CiA 301 class
(the high nibble or byte), and 0xFF00..0xFFFF as "device specific (vendor)".

Each entry has a severity: ``"fault"`` codes mean the drive has left (or is leaving)
OPERATION ENABLED for FAULT; ``"warning"`` codes are reported as events and do not stop
the axis by themselves (the statusword still decides: a drive that faults on a warning
code shows FAULT in its statusword and the driver faults on that).
"""

from __future__ import annotations

from dataclasses import dataclass

from . import objects as o

FAULT = "fault"
WARNING = "warning"
VENDOR_CLASS = 0xFF00  #: codes 0xFF00..0xFFFF: device specific


@dataclass(frozen=True)
class EmcyInfo:
    code: int  #: the 16-bit EMCY / 0x603F error code
    message: str  #: plain-words description
    severity: str  #: ``"fault"`` or ``"warning"``

    def __str__(self) -> str:
        return f"0x{self.code:04X} {self.message}"


#: Known codes: code -> (message, severity).  Data, not logic: tests walk this table.
EMCY_CODES: dict[int, tuple[str, str]] = {
    o.EMCY_NO_ERROR: ("error reset / no error", WARNING),
    0x1000: ("generic error", FAULT),
    o.EMCY_OVERCURRENT: ("overcurrent (continuous output current too high)", FAULT),
    0x2320: ("short circuit / earth leakage at the motor output", FAULT),
    0x3210: ("DC-link overvoltage", FAULT),
    0x3220: ("DC-link undervoltage", FAULT),
    0x4210: ("device (heat sink) overtemperature", FAULT),
    0x4310: ("drive temperature too high", FAULT),
    0x5441: ("safe torque off (STO) active", FAULT),
    0x5442: ("limit switch / travel limit reached", FAULT),
    0x6010: ("software reset (watchdog)", FAULT),
    0x7121: ("motor blocked", FAULT),
    0x7305: ("incremental encoder / position sensor fault", FAULT),
    0x8110: ("CAN overrun (frames lost)", WARNING),
    o.EMCY_COMMUNICATION: ("communication error (e.g. the node left NMT OPERATIONAL)", FAULT),
    0x8120: ("CAN in error passive mode", WARNING),
    o.EMCY_HEARTBEAT: ("heartbeat or life guard error (the drive lost the master)", FAULT),
    o.EMCY_BUS_OFF_RECOVERED: ("recovered from CAN bus-off", WARNING),
    # the drive discarded (0x8210, 0x8240) or cut (0x8220) one frame and goes on; its
    # statusword says whether it faulted.  The driver reports these as PROTOCOL events.
    o.EMCY_PDO_LENGTH: ("PDO not processed: length error", WARNING),
    o.EMCY_PDO_LENGTH_EXCEEDED: ("PDO length exceeded", WARNING),
    o.EMCY_SYNC_LENGTH: ("unexpected SYNC data length", WARNING),
    o.EMCY_RPDO_TIMEOUT: ("RPDO timeout (no setpoints from the master)", FAULT),
    o.EMCY_FOLLOWING_ERROR: ("following error (position deviation above 0x6065 window)", FAULT),
    0x8612: ("reference limit", FAULT),
    0xFF00: ("device specific (vendor) error", FAULT),
}

#: CiA 301 error classes, (mask, value) -> description, most specific first.
EMCY_CLASSES: tuple[tuple[int, int, str], ...] = (
    (0xFF00, 0xFF00, "device specific (vendor) error"),
    (0xFF00, 0x1000, "generic error"),
    (0xF000, 0x2000, "current"),
    (0xF000, 0x3000, "voltage"),
    (0xF000, 0x4000, "temperature"),
    (0xFF00, 0x5000, "device hardware"),
    (0xF000, 0x5000, "device hardware"),
    (0xF000, 0x6000, "device software"),
    (0xFF00, 0x7000, "additional modules"),
    (0xF000, 0x7000, "additional modules"),
    (0xFF00, 0x8100, "communication"),
    (0xFF00, 0x8200, "protocol error"),
    (0xF000, 0x8000, "monitoring"),
    (0xFF00, 0x9000, "external error"),
    (0xFF00, 0xF000, "additional functions"),
)


def classify(code: int, register: int) -> EmcyInfo:
    """:func:`describe`, with the severity of a code that is not in :data:`EMCY_CODES` taken
    from the EMCY's error register (0x1001, byte 2 of the frame): a fault when the drive
    says an error is present (register non-zero), else a warning (the statusword still
    decides whether the drive faulted)."""
    info = describe(code)
    if code in EMCY_CODES or register:
        return info
    return EmcyInfo(code, info.message, WARNING)


def is_protocol_error(code: int) -> bool:
    """An EMCY of the CiA 301 protocol-error class (0x82xx): the drive discarded a frame."""
    return code & o.EMCY_CLASS_MASK == o.EMCY_CLASS_PROTOCOL


def describe(code: int) -> EmcyInfo:
    """A readable description of EMCY / 0x603F ``code`` (0..0xFFFF).

    Unknown codes are described by their CiA 301 class, e.g. ``0x2399`` ->
    ``"current error (code 0x2399)"``; unknown codes count as faults.
    """
    if not 0 <= code <= o.EMCY_CODE_MAX:
        raise ValueError(f"EMCY code must be 0..0xFFFF, is {code!r}")
    if code in EMCY_CODES:
        message, severity = EMCY_CODES[code]
        return EmcyInfo(code, message, severity)
    if code & VENDOR_CLASS == VENDOR_CLASS:
        return EmcyInfo(code, f"device specific (vendor) error 0x{code & ~VENDOR_CLASS:02X}", FAULT)
    for mask, value, text in EMCY_CLASSES:
        if code & mask == value:
            return EmcyInfo(code, f"{text} error (code 0x{code:04X})", FAULT)
    return EmcyInfo(code, f"unknown error (code 0x{code:04X})", FAULT)
