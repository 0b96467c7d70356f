"""One Modbus transaction: the request, the checks of its answer, the typed errors.

Pure (the pymodbus client is passed in, never imported here).  An answer is checked three
times: :func:`mismatch` says whether it can be the answer to this request at all (on RTU a
late answer to an earlier request can arrive during the next one); :func:`echo_mismatch`
whether a write's echo names the register (FC06: address and value, FC16: address and
count) that was written -- if not, the answer is garbled; :func:`check_response` turns
a matching answer into registers, or an exception response into the matching
:class:`DriveError` subclass:

=========================  ===================================
exception code             error
=========================  ===================================
01, 02, 03                 :class:`DriveConfigError`
04, 08                     :class:`DriveFault`
0A (gateway path)          :class:`BusError`
0B (gateway target)        :class:`DriveTimeout`
others (05, 06, ...)       :class:`DriveError`
=========================  ===================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hobsync.controller.errors import BusError, DriveConfigError, DriveError, DriveFault, DriveTimeout
from hobsync.drivers.base import DriveEvent

from . import objects as mb
from .regmap import ReadBlock

#: exception code -> the error it raises (others: DriveError)
EXCEPTION_ERRORS: dict[int, type[DriveError]] = {
    mb.EXC_ILLEGAL_FUNCTION: DriveConfigError,
    mb.EXC_ILLEGAL_ADDRESS: DriveConfigError,
    mb.EXC_ILLEGAL_VALUE: DriveConfigError,
    mb.EXC_DEVICE_FAILURE: DriveFault,
    mb.EXC_MEMORY_PARITY: DriveFault,
    mb.EXC_GATEWAY_PATH: BusError,
    mb.EXC_GATEWAY_TARGET: DriveTimeout,
}


@dataclass
class Request:
    """One Modbus transaction of one drive."""

    fc: int
    address: int
    label: str  #: what it is, for messages ("read status..alarm", "write velocity_target")
    count: int = 0  #: words to read
    values: list[int] = field(default_factory=list)  #: words to write
    retryable: bool = True
    block: ReadBlock | None = None


@dataclass
class Result:
    """What one drive's part of a cycle batch produced (delivered in the engine thread)."""

    feedback: dict[str, float | int] | None = None
    error: DriveError | None = None
    events: list[DriveEvent] = field(default_factory=list)
    sent: list[Request] = field(default_factory=list)


def call(client: Any, device_id: int, op: Request) -> Any:
    """Send ``op`` with a pymodbus client; returns its response object."""
    if op.fc == mb.FC_READ_HOLDING:
        return client.read_holding_registers(op.address, count=op.count, device_id=device_id)
    if op.fc == mb.FC_WRITE_MULTIPLE:
        return client.write_registers(op.address, op.values, device_id=device_id)
    return client.write_register(op.address, op.values[0], device_id=device_id)


def mismatch(response: Any, op: Request) -> str | None:
    """Why ``response`` cannot be the answer to ``op`` (None when it can)."""
    if response is None:
        return "no response object"
    fc = int(getattr(response, "function_code", -1)) & mb.FUNCTION_CODE_MASK
    if fc != op.fc:
        return f"function code {fc}, expected {op.fc}"
    if op.fc == mb.FC_READ_HOLDING and not response.isError():
        n = len(getattr(response, "registers", []) or [])
        if n != op.count:
            return f"{n} registers, expected {op.count}"
    return None


def echo_mismatch(response: Any, op: Request) -> str | None:
    """How the echo of a write (FC06 / FC16, not an exception response) differs from the
    request: the address, the FC06 value or the FC16 count (None when it is the echo)."""
    if op.fc not in (mb.FC_WRITE_SINGLE, mb.FC_WRITE_MULTIPLE) or response.isError():
        return None
    address = int(getattr(response, "address", -1))
    problems = []
    if address != op.address:
        problems.append(f"address 0x{address:04X}, written 0x{op.address:04X}")
    if op.fc == mb.FC_WRITE_SINGLE:
        registers = list(getattr(response, "registers", []) or [])
        value = registers[0] if registers else None
        if value != op.values[0]:
            problems.append(f"value {value}, written {op.values[0]}")
    else:
        count = int(getattr(response, "count", -1))
        if count != len(op.values):
            problems.append(f"count {count}, written {len(op.values)}")
    return "the write echo names " + " and ".join(problems) if problems else None


def check_response(response: Any, device_id: int, axis: str, op: Request) -> list[int]:
    """Turn a matching answer into registers, or raise the matching DriveError."""
    if response.isError():
        code = int(getattr(response, "exception_code", 0) or 0)
        text = f"device {device_id}: {op.label} at 0x{op.address:04X}: Modbus {mb.describe_exception(code)}"
        raise EXCEPTION_ERRORS.get(code, DriveError)(text, axis=axis, code=code)
    if op.fc == mb.FC_READ_HOLDING:
        return list(response.registers)
    return []
