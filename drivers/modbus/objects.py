"""Every Modbus number hobsync uses, named once: function codes, exception codes and
their texts, register types, and the register roles of a drive profile.

Pure data (Modbus Application Protocol V1.1b3; Modbus over serial line V1.0).  The
driver (:mod:`hobsync.drivers.modbus`), the register-map loader
(:mod:`hobsync.drivers.modbus.regmap`) and the simulator (:mod:`hobsync.simulators.modbus`)
use these names.
"""

from __future__ import annotations

#: Function codes the driver knows (all on holding registers).
FC_READ_HOLDING = 3
FC_WRITE_SINGLE = 6
FC_WRITE_MULTIPLE = 16
KNOWN_FUNCTION_CODES = frozenset({FC_READ_HOLDING, FC_WRITE_SINGLE, FC_WRITE_MULTIPLE})
FUNCTION_CODE_MASK = 0x7F  #: the function code without bit 7 (set in an exception response)

#: Modbus exception codes (section 7) by name
EXC_ILLEGAL_FUNCTION = 0x01
EXC_ILLEGAL_ADDRESS = 0x02
EXC_ILLEGAL_VALUE = 0x03
EXC_DEVICE_FAILURE = 0x04
EXC_ACKNOWLEDGE = 0x05
EXC_DEVICE_BUSY = 0x06
EXC_MEMORY_PARITY = 0x08
EXC_GATEWAY_PATH = 0x0A
EXC_GATEWAY_TARGET = 0x0B

#: Modbus exception codes (section 7) in plain words.
EXCEPTION_CODES: dict[int, str] = {
    EXC_ILLEGAL_FUNCTION: "illegal function: the drive does not support this function code",
    EXC_ILLEGAL_ADDRESS: "illegal data address: the register does not exist or may not be accessed this way",
    EXC_ILLEGAL_VALUE: "illegal data value: the value or the register count is not accepted",
    EXC_DEVICE_FAILURE: "server device failure: the drive failed while performing the request",
    EXC_ACKNOWLEDGE: "acknowledge: the drive accepted a long request and is still working on it",
    EXC_DEVICE_BUSY: "server device busy: the drive is busy with a long request, try again later",
    EXC_MEMORY_PARITY: "memory parity error: the drive found a parity error in its memory",
    EXC_GATEWAY_PATH: "gateway path unavailable: the gateway has no path to the addressed device",
    EXC_GATEWAY_TARGET: (
        "gateway target device failed to respond: no answer from the device behind the gateway"
    ),
}

#: Modbus limits per request (protocol, not drive): FC03 125 words, FC16 123 words.
PROTOCOL_MAX_READ_WORDS = 125
PROTOCOL_MAX_WRITE_WORDS = 123
ADDRESS_MAX = 0xFFFF  #: last protocol address of a holding register
WORD_MAX = 0xFFFF
DWORD_MAX = 0xFFFFFFFF
DEVICE_ID_MAX = 247  #: device ids 1..247 (0 is broadcast, 248..255 reserved)

#: register type -> words
TYPES: dict[str, int] = {"u16": 1, "i16": 1, "u32": 2, "i32": 2, "f32": 2}
WORD_ORDERS = ("high_first", "low_first")

#: register roles of ``[control]``: required ones, optional ones, and those the driver writes
CONTROL_REGISTER_ROLES = ("control", "status", "velocity_target", "position_actual")
CONTROL_OPTIONAL_ROLES = ("alarm", "mode", "velocity_actual")
CONTROL_WRITTEN_ROLES = ("control", "mode", "velocity_target")
#: values of ``[control]``: required and optional
CONTROL_VALUES = ("enable_value", "disable_value", "fault_reset_value", "enabled_mask")
CONTROL_OPTIONAL_VALUES = ("fault_mask", "quick_stop_value")


def describe_exception(code: int) -> str:
    """Readable text for a Modbus exception code (unknown codes are named as such)."""
    text = EXCEPTION_CODES.get(code)
    return (
        f"exception {code:02X} {text}"
        if text
        else f"exception {code:02X} (not a standard Modbus exception code)"
    )
