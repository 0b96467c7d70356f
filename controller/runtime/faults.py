"""Rehearsed faults: ``hobsync run JOB --fault SPEC[@WHEN]`` on the embedded simulators.

A bench operator rehearses what the machine does when a drive faults, a node vanishes or
a second master appears; a test drives the fault matrix from the command line.  Each
``SPEC`` names one :data:`~hobsync.drivers.base.FAULT_KINDS` kind (or ``stall``) and its
parameters; ``WHEN`` says when it is injected.

=========================================================  ====================================
spec                                                       what happens
=========================================================  ====================================
``drive-fault:node=N[+M],code=0xHHHH``                     the drive(s) fault with that code, in
                                                           the same cycle (a double fault)
``heartbeat-stop:node=N``                                  the node's heartbeat stops
``bus-off:node=N[,ms=T]``                                  the node goes bus-off for T ms (300)
``nmt:command=stop|preop|reset|reset-comm,node=N|all``     a foreign NMT command on the bus
``emcy-garbage:node=N``                                    a malformed (3-byte) EMCY
``short-pdo:node=N,pdo=rpdo1|rpdo2|tpdo1|tpdo2``           a 4-byte frame on that PDO's COB-ID
``foreign-sync[:count=K]``                                 K SYNC frames from a second master (3)
``stall:ms=T``                                             the controller stalls T ms
``drop-frames:node=N,count=K``                             the node drops its next K frames
=========================================================  ====================================

``WHEN`` is ``t:SECONDS`` (machine time since the start) or ``cut:FRACTION`` (a fraction of
the first cut's axial pass, 0..1); without it, ``cut:0.5``.  A spec that does not parse, a
node that is no axis of a simulated bus, or a kind the bus's simulator cannot inject, is
refused before anything moves (exit 2).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hobsync.controller.config.model import Machine
from hobsync.controller.errors import Problem, ProfileError
from hobsync.drivers.base import FAULT_KINDS, Fault

STALL = "stall"
KINDS = (*FAULT_KINDS, STALL)
#: the parameters of each kind: name -> required
PARAMS: dict[str, dict[str, bool]] = {
    "drive-fault": {"node": True, "code": False},
    "heartbeat-stop": {"node": True},
    "bus-off": {"node": True, "ms": False},
    "nmt": {"command": True, "node": True},
    "emcy-garbage": {"node": True},
    "short-pdo": {"node": True, "pdo": True},
    "foreign-sync": {"count": False},
    STALL: {"ms": True},
    "drop-frames": {"node": True, "count": True},
}
NMT_COMMANDS = ("stop", "preop", "reset", "reset-comm")
PDOS = ("rpdo1", "rpdo2", "tpdo1", "tpdo2")
DEFAULT_WHEN = ("cut", 0.5)
DEFAULT_CODE = 0x2310  #: overcurrent
_SPEC = re.compile(r"^(?P<kind>[a-z-]+)(?::(?P<params>[^@]*))?(?:@(?P<when>.+))?$")


@dataclass(frozen=True)
class ScheduledFault:
    """One ``--fault``: what, and when."""

    spec: str  #: as the user wrote it
    kind: str
    params: dict[str, Any] = field(default_factory=dict)
    nodes: tuple[int, ...] = ()
    all_nodes: bool = False
    when: tuple[str, float] = DEFAULT_WHEN  #: ("t", seconds) or ("cut", fraction)

    def fault(self) -> Fault:
        return Fault(self.kind, self.nodes, self.all_nodes, dict(self.params))

    def due(self, t_s: float, phase: str, cut_index: int, face_fraction: float) -> bool:
        what, value = self.when
        if what == "t":
            return t_s >= value
        return phase == "cut" and cut_index == 0 and face_fraction >= value


def _problem(spec: str, rule: str) -> Problem:
    return Problem("(arguments)", f"--fault {spec}", rule)


def _int(text: str) -> int:
    return int(text, 0)


def _parse_params(spec: str, kind: str, text: str, out: list[Problem]) -> dict[str, str]:
    raw: dict[str, str] = {}
    if text:
        for item in text.split(","):
            key, sep, value = item.partition("=")
            if not sep or not key or not value:
                out.append(_problem(spec, f"{item!r} is not KEY=VALUE"))
                continue
            raw[key.strip()] = value.strip()
    allowed = PARAMS[kind]
    for key in raw:
        if key not in allowed:
            out.append(_problem(spec, f"{kind} takes no {key!r} (known: {', '.join(allowed) or 'none'})"))
    for key, required in allowed.items():
        if required and key not in raw:
            out.append(_problem(spec, f"{kind} needs {key}="))
    return raw


def _parse_when(spec: str, text: str | None, out: list[Problem]) -> tuple[str, float]:
    if text is None:
        return DEFAULT_WHEN
    what, sep, value = text.partition(":")
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or what not in ("t", "cut") or not math.isfinite(v) or v < 0 or (what == "cut" and v > 1):
        out.append(_problem(spec, f"WHEN {text!r} must be t:SECONDS (>= 0) or cut:FRACTION (0..1)"))
        return DEFAULT_WHEN
    return what, v


def _typed(
    spec: str, kind: str, raw: dict[str, str], out: list[Problem]
) -> tuple[dict[str, Any], tuple[int, ...], bool]:
    """The parameters as values; the node addresses."""
    params: dict[str, Any] = {}
    nodes: tuple[int, ...] = ()
    all_nodes = False
    try:
        if "node" in raw:
            if raw["node"] == "all" and kind == "nmt":
                all_nodes = True
            else:
                nodes = tuple(_int(n) for n in raw["node"].split("+"))
                if any(n < 1 for n in nodes) or len(set(nodes)) != len(nodes):
                    raise ValueError(raw["node"])
        if "code" in raw:
            params["code"] = _int(raw["code"])
            if not 0 < params["code"] <= 0xFFFF:
                raise ValueError(raw["code"])
        elif kind == "drive-fault":
            params["code"] = DEFAULT_CODE
        for key in ("ms", "count"):
            if key in raw:
                params[key] = float(raw[key]) if key == "ms" else _int(raw[key])
                if not (math.isfinite(params[key]) and params[key] > 0):
                    raise ValueError(raw[key])
        if kind == "bus-off" and "ms" in params:  # the simulator takes whole milliseconds
            params["ms"] = max(round(params["ms"]), 1)
    except ValueError as exc:
        out.append(_problem(spec, f"bad value {exc} (node=N[+M], code=0xHHHH, ms= and count= positive)"))
    if kind == "nmt" and raw.get("command") not in NMT_COMMANDS:
        out.append(_problem(spec, f"command must be one of {', '.join(NMT_COMMANDS)}"))
    elif kind == "nmt":
        params["command"] = raw["command"]
    if kind == "short-pdo" and raw.get("pdo") not in PDOS:
        out.append(_problem(spec, f"pdo must be one of {', '.join(PDOS)}"))
    elif kind == "short-pdo":
        params["pdo"] = raw["pdo"]
    if len(nodes) > 1 and kind != "drive-fault":
        out.append(_problem(spec, "only drive-fault takes several nodes (node=N+M)"))
    return params, nodes, all_nodes


def parse_faults(specs: Iterable[str]) -> list[ScheduledFault]:
    """Parse every ``--fault`` spec; a ProfileError lists every problem (exit 2)."""
    out: list[ScheduledFault] = []
    problems: list[Problem] = []
    for spec in specs:
        m = _SPEC.match(spec.strip())
        if m is None or m.group("kind") not in KINDS:
            problems.append(_problem(spec, f"unknown fault (known: {', '.join(KINDS)})"))
            continue
        kind = m.group("kind")
        n0 = len(problems)
        raw = _parse_params(spec, kind, m.group("params") or "", problems)
        when = _parse_when(spec, m.group("when"), problems)
        params, nodes, all_nodes = _typed(spec, kind, raw, problems)
        if len(problems) == n0:
            out.append(ScheduledFault(spec, kind, params, nodes, all_nodes, when))
    if problems:
        raise ProfileError(problems)
    return out


def machine_problems(faults: Sequence[ScheduledFault], machine: Machine) -> list[Problem]:
    """Faults need embedded simulators, and their nodes must be axes of simulated buses."""
    out: list[Problem] = []
    simulated = {a.address: a for a in machine.axes.values() if machine.buses[a.bus].simulate}
    for f in faults:
        if f.kind == STALL:
            continue
        if not simulated:
            out.append(
                _problem(f.spec, f"needs embedded simulators: no bus of {machine.file} has simulate = true")
            )
        for n in f.nodes:
            if n not in simulated:
                known = ", ".join(f"{a.letter}={a.address}" for a in simulated.values()) or "none"
                out.append(_problem(f.spec, f"node {n} is no axis of a simulated bus (axes: {known})"))
    return out


class FaultSchedule:
    """Injects the run's faults when they are due (the runner asks every cycle)."""

    def __init__(self, faults: Sequence[ScheduledFault], machine: Machine):
        self.pending = list(faults)
        self.machine = machine

    def bus_of(self, node: int) -> str:
        for a in self.machine.axes.values():
            if a.address == node and self.machine.buses[a.bus].simulate:
                return a.bus
        raise ValueError(f"node {node} is on no simulated bus")

    def targets(self, f: ScheduledFault) -> list[tuple[str, Fault]]:
        """(bus name, fault) pairs: one per bus the fault's nodes are on."""
        fault = f.fault()
        if f.nodes:
            buses = sorted({self.bus_of(n) for n in f.nodes})
            return [
                (b, Fault(fault.kind, tuple(n for n in f.nodes if self.bus_of(n) == b), False, fault.params))
                for b in buses
            ]
        buses = [name for name, b in self.machine.buses.items() if b.simulate]
        return [(b, fault) for b in (buses if f.all_nodes else buses[:1])]

    def kind_problems(self, simulators: Mapping[str, Any]) -> list[Problem]:
        """Every fault can be injected by the simulator of its bus (checked before motion)."""
        out = []
        for f in self.pending:
            if f.kind == STALL:
                continue
            for bus, _fault in self.targets(f):
                kinds = simulators[bus].fault_kinds if bus in simulators else frozenset()
                if f.kind not in kinds:
                    known = ", ".join(sorted(kinds)) or "none"
                    out.append(_problem(f.spec, f"the simulator of bus {bus!r} injects {known}"))
        return out

    def inject_due(self, ctx: Any, simulators: Mapping[str, Any], clock: Any) -> None:
        """Inject every fault due now (``ctx``: the run's context, for the time and the pass)."""
        for f in self.due(ctx.t, ctx.phase, ctx.cut_index, ctx.face_fraction):
            ctx.event("fault_injected", f"--fault {f.spec}", fault_kind=f.kind)
            if f.kind == STALL:
                stall(clock, float(f.params["ms"]))
                continue
            for bus, fault in self.targets(f):
                simulators[bus].inject(fault)

    def due(self, t_s: float, phase: str, cut_index: int, face_fraction: float) -> list[ScheduledFault]:
        now = [f for f in self.pending if f.due(t_s, phase, cut_index, face_fraction)]
        self.pending = [f for f in self.pending if f not in now]
        return now


def stall(clock: Any, ms: float) -> None:
    """The controller stalls: simulated time passes at once, or the wall clock sleeps."""
    if clock.simulated:
        clock.advance(ms / 1000.0)
    else:
        time.sleep(ms / 1000.0)
