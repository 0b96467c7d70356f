"""A CiA 402 servo-drive simulator on canopen's ``LocalNode`` and the shared :class:`DriveModel`.

Run in-process (tests)::

    with Cia402Simulator("virtual:t1", [1, 2]) as sim:
        node = sim.nodes[1]          # .model (DriveModel), .inject(name, ...), .state

or as its own process (one process, one bus, any number of nodes)::

    python -m hobsync.simulators.cia402 --bus udp_multicast:239.74.163.2 --node 1 --node 2 [--eds PATH]

It prints ``READY <node ids>`` on stdout once every node has booted, and stops on SIGTERM.
Each node is a :class:`~hobsync.simulators.cia402_node.SimNode`: what canopen's
``LocalNode`` lacks (RPDOs latched until SYNC, the model stepped per SYNC, TPDOs encoded
from the model, remapping by SDO, the heartbeat consumer and 0x6007), the full CiA 402
state machine (:mod:`hobsync.drivers.cia402.sm`, in
:class:`~hobsync.simulators.cia402_device.Cia402Device`) with the quick-stop reaction of
0x605A and the fault reaction of 0x605E, EMCY on every fault.  Every callback is wrapped:
an exception is kept in ``errors`` and raised by :meth:`Cia402Simulator.check` (canopen
would only log it).

**Lockstep** (:meth:`Cia402Simulator.enter_lockstep`, used by a master
:class:`~hobsync.drivers.cia402.bus.Cia402Bus` on the same ``virtual`` channel when the
engine runs on a simulated clock): the receive thread and the watchdog thread stop; the
master's thread calls :meth:`Cia402Simulator.pump`, which reads every frame waiting on the
simulator's python-can bus and dispatches it through canopen exactly as the receive
thread would (so a SYNC steps the drives and sends their TPDOs), then runs what is due on
the simulator's clock: the heartbeat producers (canopen's NMT heartbeat, its periodic task
scheduled on that clock instead of a python-can thread), the heartbeat consumers (0x1016),
the nodes' own clocks (no SYNC) and the time-based injections (``bus_off``, ``delay_tpdo``,
``slow_sdo``).  Time is then the master's clock, ``now_s()``; otherwise it is
``time.monotonic()``.  The SYNCs of one pump came at one simulated instant (a second
master's burst and ours): each node steps once for them.

Fault injection, :meth:`SimNode.inject <hobsync.simulators.cia402_faults.FaultInjection.inject>`:
``fault`` (any code, optionally persistent), ``drop_tpdo``/``drop_rpdo`` (next N frames, or
all; of every PDO or of one PDO number), ``delay_tpdo`` (send TPDOs late),
``stop_heartbeat``/``start_heartbeat``, ``bus_off`` (silent for a while, then EMCY 0x8140),
``disconnect`` (silent for good), ``slow_sdo`` (answer SDO late), ``error_frame`` (put a
CAN error frame on the bus: bus-off or error passive), ``clear`` (end all injections).

Robustness (:mod:`hobsync.simulators.cia402_node`, :mod:`hobsync.simulators.cia402_nmt`):
a malformed frame is ignored as a CiA 301 device ignores it (an RPDO of the wrong length
with EMCY 0x8210 / 0x8220, a SYNC too long with 0x8240), never raised; NMT commands from
anyone act as CiA 301 says (stop, pre-operational, reset node / communication with the
boot-up message and the object dictionary reset); a node that leaves OPERATIONAL with its
power stage on applies 0x6007, so its motor stops on its 0x6085 ramp; and a node keeps its
own time when SYNC stops (the watchdog thread, or the pump in lockstep, steps it), so its
fault reaction runs to standstill after the master died.

**Embedded** (:func:`embedded`, the ``cia402`` driver's
:attr:`~hobsync.drivers.base.DriverFactory.simulator`): the simulator of a machine
profile's bus with ``simulate = true``, one node per present axis; it injects every
:data:`~hobsync.drivers.base.FAULT_KINDS` kind (:mod:`hobsync.simulators.cia402_inject`).
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import can
import canopen

from hobsync.drivers.base import Fault, LockstepPeer, SimAxis
from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402.busspec import parse_bus_spec
from hobsync.drivers.cia402.transport import (
    ECHO,
    NOTIFIER_POLL_S,
    PASS,
    CobIdFilterListener,
    drain,
    pause_notifier,
    resume_notifier,
)

from .cia402_inject import KINDS, ThirdParty, inject
from .cia402_node import SimNode
from .drive_model import add_preset_option, params_for, preset_params
from .drive_params import DriveModelParams
from .embedded import ErrorLog, SimulatorAdapter

DEFAULT_EDS = str(Path(__file__).resolve().parent.parent / "profiles" / "drives" / "hobsync-cia402.eds")
WATCHDOG_POLL_S = 0.005  #: heartbeat-consumer poll period (wall clock)
#: heartbeat timeouts (wall clock, ms) given to the master's drives when an embedded
#: simulator is not in lockstep: a simulated-clock run has no real-time guarantee, so the
#: wall-clock watchdogs get a generous budget
SIM_HEARTBEAT_TIMEOUT_MS = 1000


class SimClockPeriodicTask:
    """A periodic frame on the simulator's clock (lockstep), standing in for canopen's
    thread-based ``PeriodicMessageTask`` (same ``stop``/``update`` interface, which is all
    canopen's NMT heartbeat producer uses).  The first frame goes out at once, as with
    python-can's cyclic task; after a stall the next one is due one period later (skipped,
    never burst)."""

    def __init__(self, sim: Cia402Simulator, can_id: int, data: bytes, period_s: float):
        self.msg = can.Message(is_extended_id=can_id > o.COB_ID_MASK, arbitration_id=can_id, data=data)
        self.period = period_s
        self.due_s = sim.now_s()
        self._sim = sim
        sim._periodic.append(self)

    def stop(self) -> None:
        if self in self._sim._periodic:
            self._sim._periodic.remove(self)

    def update(self, data: bytes) -> None:
        self.msg.data = bytearray(data)

    def fire_if_due(self, now_s: float) -> None:
        if now_s + 1e-9 < self.due_s:
            return
        bus = self._sim.network.bus
        assert bus is not None
        bus.send(self.msg)
        self.due_s += self.period
        if self.due_s <= now_s:
            self.due_s = now_s + self.period


class _SimNetwork(canopen.Network):
    """canopen ``Network`` whose periodic sends run on the simulator's clock in lockstep."""

    def __init__(self, sim: Cia402Simulator):
        super().__init__()
        self._sim = sim

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> Any:
        if self._sim.lockstep and not remote:
            return SimClockPeriodicTask(self._sim, can_id, bytes(data), period)
        return super().send_periodic(can_id, data, period, remote)


class Cia402Simulator(ErrorLog):
    """One bus with one or more simulated CiA 402 drives.  Context manager: opens the bus
    and boots every node on enter, stops everything on exit."""

    def __init__(
        self,
        bus_spec: str,
        node_ids: Iterable[int],
        eds: str | None = None,
        params: DriveModelParams | dict[int, DriveModelParams] | None = None,
    ):
        self.bus_spec = bus_spec
        self.interface, self.channel = parse_bus_spec(bus_spec)
        self.eds = eds or DEFAULT_EDS
        self.lock = threading.RLock()
        self.errors: list[tuple[str, BaseException]] = []
        self.running = False
        self.lockstep = False  #: True while a master's thread pumps this simulator
        self._now: Callable[[], float] = time.monotonic
        self._periodic: list[SimClockPeriodicTask] = []
        self._timers: list[tuple[float, int, Callable[..., Any], tuple[Any, ...]]] = []
        self._timer_seq = itertools.count()
        self.network = _SimNetwork(self)
        self.network.NOTIFIER_CYCLE = NOTIFIER_POLL_S  # receive-thread poll: bounds the time close() takes
        self.listener = CobIdFilterListener(self.network, self._screen, self._on_exception)
        self.network.listeners = [self.listener]
        ids = list(node_ids)
        if not ids or len(set(ids)) != len(ids) or not all(1 <= n <= o.NODE_ID_MASK for n in ids):
            raise ValueError(f"node ids must be distinct integers 1..127, are {ids!r}")
        self.nodes: dict[int, SimNode] = {}
        for n in ids:
            p = (
                params.get(n, DriveModelParams())
                if isinstance(params, dict)
                else (params or DriveModelParams())
            )
            self.nodes[n] = SimNode(self, n, self.eds, p)
        self._own: set[int] = set()
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None

    def _screen(self, msg: can.Message) -> str:
        """A frame on a COB-ID one of our nodes produces is its echo or someone else's:
        a drive does not listen to its own COB-IDs.  The rest goes to the nodes, which
        check each frame's length themselves."""
        return ECHO if msg.arbitration_id in self._own else PASS

    def refresh_own_cob_ids(self) -> None:
        own: set[int] = set()
        for n in self.nodes.values():
            own |= n.own_cob_ids()
        self._own = own

    def _on_exception(self, exc: BaseException, cob_id: int | None) -> None:
        self.record_error(exc, f"receive COB-ID 0x{cob_id:03X}" if cob_id is not None else "receive thread")

    # -- time ----------------------------------------------------------------------------
    def now_s(self) -> float:
        """The simulator's clock, s: ``time.monotonic()``, or the master's clock in lockstep."""
        return self._now()

    def call_later(self, delay_s: float, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` ``delay_s`` seconds from now on the simulator's clock: a
        daemon ``threading.Timer``, or in lockstep from the pump once due."""
        if self.lockstep:
            heapq.heappush(self._timers, (self.now_s() + delay_s, next(self._timer_seq), fn, args))
            return
        t = threading.Timer(delay_s, fn, args=args)
        t.daemon = True
        t.start()

    # -- lockstep ------------------------------------------------------------------------
    def enter_lockstep(self, now_s: Callable[[], float]) -> None:
        """Stop the receive and watchdog threads; from now on :meth:`pump` does their work
        on the clock ``now_s`` (s).  Heartbeat producers move onto that clock; the heartbeat
        consumers' last-seen times restart at ``now_s()``."""
        if self.lockstep:
            return
        self._stop_watchdog()
        pause_notifier(self.network)
        with self.lock:
            self._now = now_s
            self.lockstep = True
            self._move_heartbeats()
            self.refresh_own_cob_ids()

    def leave_lockstep(self) -> None:
        """Back to the receive and watchdog threads and the wall clock.  Timers still
        pending on the simulator's clock become wall-clock timers for the time they had left."""
        if not self.lockstep:
            return
        with self.lock:
            now = self.now_s()
            self.lockstep = False
            self._now = time.monotonic
            self._move_heartbeats()
            timers, self._timers = self._timers, []
        for due, _seq, fn, args in sorted(timers):
            self.call_later(max(0.0, due - now), fn, *args)
        if self.running:
            resume_notifier(self.network)
            self._start_watchdog()

    def _move_heartbeats(self) -> None:
        """(lock held) Restart every running heartbeat producer through ``send_periodic``,
        which picks the clock; restamp the consumers' last-seen times and the nodes' own
        clocks on the new clock (the time base changes: no time passes in the switch)."""
        now = self.now_s()
        for node in self.nodes.values():
            nmt = node.local.nmt
            if getattr(nmt, "_send_task", None) is not None:  # canopen NmtSlave internals (2.4)
                nmt.start_heartbeat(nmt._heartbeat_time_ms)
            node.restamp_clock(now)

    def pump(self) -> None:
        """Lockstep: dispatch every frame received so far (on this thread), then run the
        timers, heartbeat producers and consumers due at ``now_s()``."""
        drain(self.network, self.listener)
        with self.lock:  # the SYNCs of this instant: one step each node
            frames = [(node, node.flush_syncs()) for node in self.nodes.values()]
        for node, tpdos in frames:
            for cob_id, payload in tpdos:
                node.send_tpdo(cob_id, payload)
        now = self.now_s()
        timers = self._timers
        while timers and timers[0][0] <= now + 1e-9:
            _due, _seq, fn, args = heapq.heappop(timers)
            fn(*args)
        if self._periodic:
            with self.lock:
                for task in list(self._periodic):
                    if self.running:
                        task.fire_if_due(now)
        with self.lock:
            for node in self.nodes.values():
                node.watchdog(now)

    def start(self) -> None:
        bus = can.Bus(interface=self.interface, channel=self.channel)
        self.network.bus = bus
        for node in self.nodes.values():
            node.attach(self.network)
        self.refresh_own_cob_ids()
        self.network.connect()
        self.running = True
        for node in self.nodes.values():
            node.boot()
        self._start_watchdog()

    def _start_watchdog(self) -> None:
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name=f"cia402-sim {self.bus_spec}", daemon=True)
        self._watchdog.start()

    def _stop_watchdog(self) -> None:
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(timeout=1.0)
            self._watchdog = None

    def _watch(self) -> None:
        while not self._stop.wait(WATCHDOG_POLL_S):
            try:
                with self.lock:
                    now = time.monotonic()
                    for node in self.nodes.values():
                        node.watchdog(now)
                    self.refresh_own_cob_ids()
            except Exception as exc:  # kept for check(), not swallowed
                self.record_error(exc, "watchdog")

    def stop(self) -> None:
        if not self.running:
            return
        self._stop_watchdog()
        with self.lock:
            self.running = False
            for node in self.nodes.values():
                node.local.nmt.stop_heartbeat()
            self.lockstep = False
            self._now = time.monotonic
            self._timers.clear()
        self.network.disconnect()

    def __enter__(self) -> Cia402Simulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Cia402Embedded(SimulatorAdapter):
    """The embedded simulator of one ``cia402`` bus: a :class:`Cia402Simulator` with one
    node per present axis.  A ``virtual:NAME`` spec becomes ``virtual:NAME-RUN_ID`` (runs in
    one process never share a channel); other interfaces keep the profile's spec.

    :meth:`inject` takes every kind of :data:`~hobsync.drivers.base.FAULT_KINDS`
    (:mod:`hobsync.simulators.cia402_inject`); the frames "from someone else" come from a
    python-can bus object of the adapter's own on the same channel (:attr:`third_party`),
    opened by :meth:`start`."""

    fault_kinds = frozenset(KINDS)

    def __init__(self, profile_spec: str, axes: list[SimAxis], run_id: str):
        interface, channel = parse_bus_spec(profile_spec)
        self.spec = f"{interface}:{channel}-{run_id}" if interface == "virtual" else profile_spec
        params = {a.address: params_for(a) for a in axes}
        present = [a for a in axes if a.present]
        ids = [a.address for a in present]
        self.simulator: Cia402Simulator = Cia402Simulator(self.spec, ids, params=params)
        self.nodes: dict[str, Any] = {a.axis: self.simulator.nodes[a.address] for a in present}
        self.third_party = ThirdParty(self.simulator.interface, self.simulator.channel)

    def start(self) -> None:
        super().start()
        self.third_party.open()

    def stop(self) -> None:
        try:
            self.third_party.close()
        finally:
            super().stop()

    def inject(self, fault: Fault) -> None:
        """Inject ``fault`` now (:func:`hobsync.simulators.cia402_inject.inject`); ValueError
        for an unknown kind or parameter, a bad value or an address with no node."""
        inject(self.simulator, self.third_party, fault)

    @property
    def lockstep_peer(self) -> LockstepPeer:
        return self.simulator

    def drive_options(self, lockstep: bool) -> dict[str, object]:
        """Not in lockstep, the heartbeat watchdogs of both ends run on the wall clock
        while the run's clock is simulated: they get :data:`SIM_HEARTBEAT_TIMEOUT_MS`."""
        if lockstep:
            return {}
        return {"drive_consumer_ms": SIM_HEARTBEAT_TIMEOUT_MS, "master_consumer_ms": SIM_HEARTBEAT_TIMEOUT_MS}


def embedded(profile_spec: str, axes: list[SimAxis], run_id: str) -> Cia402Embedded:
    """The ``cia402`` driver's :data:`~hobsync.drivers.base.SimulatorFactory` (not started)."""
    return Cia402Embedded(profile_spec, axes, run_id)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m hobsync.simulators.cia402", description=__doc__.splitlines()[0]
    )
    ap.add_argument(
        "--bus", required=True, help="python-can INTERFACE:CHANNEL, e.g. udp_multicast:239.74.163.2"
    )
    ap.add_argument("--node", type=int, action="append", required=True, help="node id (repeatable)")
    ap.add_argument("--eds", default=None, help=f"EDS file (default {DEFAULT_EDS})")
    add_preset_option(ap)
    args = ap.parse_args(argv)
    params = preset_params(args.preset)
    sim = Cia402Simulator(args.bus, args.node, args.eds, params)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with sim:
        print("READY " + ",".join(str(n) for n in sim.nodes), flush=True)
        while not stop.wait(0.1):
            if sim.errors:
                break
    if sim.errors:
        for where, exc in sim.errors:
            print(f"error in {where}: {exc!r}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
