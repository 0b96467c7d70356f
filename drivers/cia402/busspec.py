"""Bus specs and node ids of the CiA 402 driver, checked without opening anything.

Pure (python-can is imported only to list its interfaces): the checks a profile loader
runs before any traffic (:func:`bus_spec_problem`, :func:`node_id_problem`) and the
parser the bus and the simulator use (:func:`parse_bus_spec`).
"""

from __future__ import annotations

from hobsync.controller.errors import DriveConfigError

from .objects import NODE_ID_MASK

SPEC_RULE = (
    "must be INTERFACE:CHANNEL for python-can, e.g. virtual:axes, "
    "socketcan:can0, pcan:PCAN_USBBUS1, udp_multicast:239.74.163.2"
)


def split_bus_spec(spec: str) -> tuple[str, str] | None:
    """``"INTERFACE:CHANNEL"`` -> (interface, channel), or None; only the first colon
    splits (the channel may itself contain colons, e.g. an IPv6 group)."""
    interface, sep, channel = spec.partition(":")
    if not sep or not interface or not channel:
        return None
    return interface, channel


def parse_bus_spec(spec: str) -> tuple[str, str]:
    """As :func:`split_bus_spec`; raises :class:`DriveConfigError` for a malformed spec."""
    parts = split_bus_spec(spec)
    if parts is None:
        raise DriveConfigError(f"bus spec {spec!r}: {SPEC_RULE}")
    return parts


#: spec prefixes of the Modbus driver: named in the problem when given to this one
MODBUS_KINDS = ("tcp", "rtu")


def bus_spec_problem(spec: str) -> str | None:
    """Why ``spec`` is not a python-can bus spec with an installed interface, or None."""
    if isinstance(spec, str) and not spec.strip():
        return f"is empty: it {SPEC_RULE}, got {spec!r}"
    parts = split_bus_spec(spec) if isinstance(spec, str) else None
    if parts is None:
        return f"{SPEC_RULE}, got {spec!r}"
    from can.interfaces import BACKENDS  # python-can only, not canopen: cheap enough for a check

    if parts[0] not in BACKENDS:
        known = ", ".join(sorted(BACKENDS))
        hint = (
            ' (a Modbus spec: the cia402 driver needs a CAN bus; use driver = "modbus" for it)'
            if parts[0] in MODBUS_KINDS
            else ""
        )
        return f"python-can has no interface {parts[0]!r}{hint} (known: {known}), got {spec!r}"
    return None


def node_id_problem(address: object) -> str | None:
    """Why ``address`` is not a CANopen node id (1..127), or None."""
    if isinstance(address, int) and not isinstance(address, bool) and 1 <= address <= NODE_ID_MASK:
        return None
    return f"CANopen node id must be 1..127, is {address!r}"
