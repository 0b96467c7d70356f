"""Bus specs and device ids of the Modbus driver, checked without opening anything.

Pure (no pymodbus)::

    tcp:HOST:PORT           e.g. tcp:127.0.0.1:5020 (a drive or a gateway; device ids pick the drive)
    rtu:DEVICE[:BAUD]       e.g. rtu:/dev/ttyUSB0:115200 or rtu:/dev/pts/5 (19200 baud default)
"""

from __future__ import annotations

from dataclasses import dataclass

from hobsync.controller.errors import DriveConfigError

from .objects import DEVICE_ID_MAX

DEFAULT_BAUDRATE = 19200  #: Modbus RTU default
PORT_MAX = 65535


@dataclass(frozen=True)
class BusAddress:
    """A parsed bus spec."""

    kind: str  #: "tcp" or "rtu"
    host: str = ""
    port: int = 0
    device: str = ""
    baudrate: int = DEFAULT_BAUDRATE


def _parse(spec: str, options: dict[str, object]) -> BusAddress | str:
    """The address ``spec`` names, or the rule it breaks."""
    kind, _, rest = spec.partition(":")
    if kind == "tcp":
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) <= PORT_MAX:
            return "expected tcp:HOST:PORT with PORT in 1..65535"
        return BusAddress("tcp", host=host, port=int(port))
    if kind == "rtu":
        device, baud = rest, DEFAULT_BAUDRATE
        head, sep, tail = rest.rpartition(":")
        if sep and tail.isdigit():
            device, baud = head, int(tail)
        if "baudrate" in options:
            opt = options["baudrate"]
            if not isinstance(opt, int) or isinstance(opt, bool):
                return f"option baudrate must be an integer, is {opt!r}"
            baud = opt
        if not device or baud <= 0:
            return "expected rtu:DEVICE[:BAUD] with BAUD > 0"
        return BusAddress("rtu", device=device, baudrate=baud)
    if not spec.strip():
        return "is empty: the modbus driver knows tcp:HOST:PORT and rtu:DEVICE[:BAUD]"
    hint = (
        f" ({kind!r} looks like a python-can interface: INTERFACE:CHANNEL is a CAN bus of the cia402 driver)"
        if kind and rest and kind.isidentifier()
        else ""
    )
    return f"the modbus driver knows tcp:HOST:PORT and rtu:DEVICE[:BAUD]{hint}"


def parse_bus_spec(spec: str, options: dict[str, object] | None = None) -> BusAddress:
    """``tcp:HOST:PORT`` or ``rtu:DEVICE[:BAUD]`` (a ``baudrate`` option overrides the
    spec's).  Raises :class:`DriveConfigError` naming the spec and the rule."""
    address = _parse(spec, options or {})
    if isinstance(address, str):
        raise DriveConfigError(f"bus spec {spec!r}: {address}")
    return address


def bus_spec_problem(spec: str) -> str | None:
    """Why ``spec`` is not a Modbus bus spec, or None."""
    address = _parse(spec, {}) if isinstance(spec, str) else "must be tcp:HOST:PORT or rtu:DEVICE[:BAUD]"
    return f"{address}, got {spec!r}" if isinstance(address, str) else None


def device_id_problem(address: object) -> str | None:
    """Why ``address`` is not a Modbus device id (1..247), or None."""
    if isinstance(address, int) and not isinstance(address, bool) and 1 <= address <= DEVICE_ID_MAX:
        return None
    return f"Modbus device id must be 1..247, is {address!r}"
