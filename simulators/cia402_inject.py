"""The faults ``hobsync run --fault`` injects into an embedded CiA 402 simulator.

:func:`inject` maps each :class:`~hobsync.drivers.base.Fault` kind
(:data:`~hobsync.drivers.base.FAULT_KINDS`, all eight here) onto the simulator:

==================  ==========================================================================
kind                what happens
==================  ==========================================================================
``drive-fault``     ``code`` (1..0xFFFF): every node of ``nodes`` faults with it, in the same
                    cycle (EMCY, 0x605E fault reaction)
``heartbeat-stop``  the nodes stop their heartbeat
``bus-off``         the nodes go silent for ``ms`` (default 300), then EMCY 0x8140
``nmt``             ``command`` = stop | preop | reset | reset-comm: a real NMT frame from a
                    third party, to each node of ``nodes`` or (``all_nodes``) to node 0
``emcy-garbage``    a real 3-byte frame on 0x080 + node from a third party
``short-pdo``       ``pdo`` = rpdo1 | rpdo2 | tpdo1 | tpdo2: a real 4-byte frame on that
                    COB-ID of the node (predefined connection set) from a third party
``foreign-sync``    ``count`` (default 3) real SYNC frames from a third party
``drop-frames``     ``count``: the nodes drop that many of their TPDOs
==================  ==========================================================================

The third party (:class:`ThirdParty`) is a python-can bus object of its own on the
simulator's channel: its frames really cross the bus and reach both the simulated nodes
and the master's receive path (in lockstep they wait in both ``virtual`` queues until the
next pump, so the master sees them in its next ``begin_cycle``).  An unknown kind or
parameter, a bad value, or an address with no node is a ValueError, before anything is sent.
"""

from __future__ import annotations

import threading
from typing import Any, Protocol

import can

from hobsync.drivers.base import Fault
from hobsync.drivers.cia402 import objects as o

from .cia402_node import SimNode

#: kind -> (parameters it takes with their defaults (None: required), whether it needs nodes)
KINDS: dict[str, tuple[dict[str, Any], bool]] = {
    "drive-fault": ({"code": None}, True),
    "heartbeat-stop": ({}, True),
    "bus-off": ({"ms": 300}, True),
    "nmt": ({"command": None}, True),
    "emcy-garbage": ({}, True),
    "short-pdo": ({"pdo": None}, True),
    "foreign-sync": ({"count": 3}, False),
    "drop-frames": ({"count": None}, True),
}
NMT_COMMANDS = {
    "stop": o.NMT_CMD_STOP,
    "preop": o.NMT_CMD_ENTER_PRE_OPERATIONAL,
    "reset": o.NMT_CMD_RESET_NODE,
    "reset-comm": o.NMT_CMD_RESET_COMMUNICATION,
}
#: pdo parameter -> COB-ID of that PDO of node n (predefined connection set)
PDOS = {
    "rpdo1": lambda n: o.rpdo_cob_id(1, n),
    "rpdo2": lambda n: o.rpdo_cob_id(2, n),
    "tpdo1": lambda n: o.tpdo_cob_id(1, n),
    "tpdo2": lambda n: o.tpdo_cob_id(2, n),
}
#: 3 bytes: the start of an overcurrent EMCY (code, error register), cut off
GARBAGE_EMCY = o.EMCY_OVERCURRENT.to_bytes(2, "little") + bytes([o.ERR_REG_GENERIC])
SHORT_PDO_BYTES = 4
MS_PER_S = 1000.0


class Simulator(Protocol):
    """What :func:`inject` needs of a :class:`~hobsync.simulators.cia402.Cia402Simulator`."""

    lock: threading.RLock
    nodes: dict[int, SimNode]


class ThirdParty:
    """Someone else on the bus: a python-can bus object of its own on the simulator's
    channel, opened with :meth:`open` and closed with :meth:`close`."""

    def __init__(self, interface: str, channel: str):
        self.interface = interface
        self.channel = channel
        self.bus: can.BusABC | None = None
        self.sent: list[tuple[int, bytes]] = []  #: every frame sent, in order

    def open(self) -> None:
        if self.bus is None:
            self.bus = can.Bus(interface=self.interface, channel=self.channel)

    def close(self) -> None:
        if self.bus is not None:
            bus, self.bus = self.bus, None
            bus.shutdown()

    def send(self, cob_id: int, data: bytes) -> None:
        if self.bus is None:
            raise RuntimeError("the third-party bus is not open (start the simulator first)")
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        self.sent.append((cob_id, bytes(data)))


def check(fault: Fault, node_ids: list[int]) -> tuple[dict[str, Any], list[int]]:
    """(parameters with defaults filled in, node ids addressed) of ``fault``, or ValueError."""
    if fault.kind not in KINDS:
        raise ValueError(f"unknown fault kind {fault.kind!r} (known: {', '.join(KINDS)})")
    defaults, needs_nodes = KINDS[fault.kind]
    unknown = sorted(set(fault.params) - set(defaults))
    if unknown:
        known = ", ".join(defaults) or "none"
        raise ValueError(f"fault {fault.kind}: unknown parameter(s) {unknown} (known: {known})")
    params = {k: fault.params.get(k, v) for k, v in defaults.items()}
    missing = sorted(k for k, v in params.items() if v is None)
    if missing:
        raise ValueError(f"fault {fault.kind}: parameter(s) {missing} required")
    _check_values(fault.kind, params)
    if not needs_nodes:
        if fault.nodes or fault.all_nodes:
            raise ValueError(f"fault {fault.kind} is a fault of the bus: it takes no node")
        return params, []
    if fault.all_nodes:
        return params, list(node_ids)
    if not fault.nodes:
        raise ValueError(f"fault {fault.kind} needs a node (or all nodes)")
    absent = [n for n in fault.nodes if n not in node_ids]
    if absent:
        raise ValueError(f"fault {fault.kind}: no simulated node at address(es) {absent} (nodes: {node_ids})")
    return params, list(dict.fromkeys(fault.nodes))


def _positive_int(kind: str, key: str, value: object, hi: int | None = None) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0 or (hi is not None and value > hi):
        limit = f"1..{hi:#x}" if hi is not None else "a positive integer"
        raise ValueError(f"fault {kind}: {key} must be {limit}, is {value!r}")


def _check_values(kind: str, params: dict[str, Any]) -> None:
    if kind == "drive-fault":
        _positive_int(kind, "code", params["code"], o.EMCY_CODE_MAX)
    elif kind == "nmt" and params["command"] not in NMT_COMMANDS:
        raise ValueError(
            f"fault nmt: command must be one of {', '.join(NMT_COMMANDS)}, is {params['command']!r}"
        )
    elif kind == "short-pdo" and params["pdo"] not in PDOS:
        raise ValueError(f"fault short-pdo: pdo must be one of {', '.join(PDOS)}, is {params['pdo']!r}")
    for key in ("count", "ms"):
        if key in params:
            _positive_int(kind, key, params[key])


def inject(sim: Simulator, third: ThirdParty, fault: Fault) -> None:
    """Inject ``fault`` now (see the module docstring)."""
    params, nodes = check(fault, list(sim.nodes))
    kind = fault.kind
    if kind == "nmt":
        cmd = NMT_COMMANDS[params["command"]]
        for target in [o.NMT_ALL_NODES] if fault.all_nodes else nodes:
            third.send(o.COB_NMT, bytes((cmd, target)))
    elif kind == "emcy-garbage":
        for n in nodes:
            third.send(o.COB_EMCY + n, GARBAGE_EMCY)
    elif kind == "short-pdo":
        for n in nodes:
            third.send(PDOS[params["pdo"]](n), bytes(SHORT_PDO_BYTES))
    elif kind == "foreign-sync":
        for _ in range(params["count"]):
            third.send(o.COB_SYNC, b"")
    else:
        with sim.lock:  # every node in the same instant: the same cycle
            for n in nodes:
                node = sim.nodes[n]
                if kind == "drive-fault":
                    node.inject("fault", code=params["code"])
                elif kind == "heartbeat-stop":
                    node.inject("stop_heartbeat")
                elif kind == "bus-off":
                    node.inject("bus_off", duration_s=params["ms"] / MS_PER_S)
                else:  # drop-frames
                    node.inject("drop_tpdo", count=params["count"])
