"""Fault injection of a simulated CiA 402 drive (:meth:`SimNode.inject
<hobsync.simulators.cia402_node.SimNode.inject>`).

:class:`FaultInjection` is the injection half of
:class:`~hobsync.simulators.cia402_node.SimNode`: it sets the injection fields the node's
communication code obeys (silence, dropped or delayed PDOs, slow SDO, a stopped
heartbeat) and raises faults through the node's CiA 402 application.  All durations are
on the simulator's clock: the wall clock, or the simulated clock in lockstep.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import canopen

from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402 import sm
from hobsync.drivers.cia402.transport import error_frame

SState = sm.State

#: injections SimNode.inject understands
INJECTIONS = (
    "fault",
    "drop_tpdo",
    "drop_rpdo",
    "delay_tpdo",
    "stop_heartbeat",
    "start_heartbeat",
    "bus_off",
    "disconnect",
    "slow_sdo",
    "error_frame",
    "clear",
)
ABORT_CONNECTION_FAULT = 1  #: 0x6007 option: a communication loss faults the drive


class NodeHost(Protocol):
    """What a node needs of the :class:`~hobsync.simulators.cia402.Cia402Simulator` it
    belongs to."""

    lock: threading.RLock
    running: bool
    lockstep: bool  #: a master's thread pumps the simulator on a simulated clock

    @property
    def network(self) -> canopen.Network: ...

    def now_s(self) -> float: ...
    def call_later(self, delay_s: float, fn: Callable[..., Any], *args: Any) -> None: ...
    def record_error(self, exc: BaseException, where: str) -> None: ...


class FaultInjection:
    """The fault-injection half of a simulated node.  See the module docstring."""

    # set up by SimNode.__init__
    sim: NodeHost
    node_id: int
    local: Any
    state: SState
    silent: bool
    heartbeat_stopped: bool
    drop_tpdo_left: int  #: -1: drop all
    drop_rpdo_left: int
    drop_tpdo_cob: int | None  #: drop only this TPDO COB-ID (None: every TPDO)
    drop_rpdo_cob: int | None
    delay_tpdo_s: float
    slow_sdo_s: float
    _persistent_fault: bool

    if TYPE_CHECKING:  # provided by SimNode and Cia402Device

        def _od_int(self, index: int, sub: int = 0, default: int = 0) -> int: ...
        def _guard(self, fn: Callable[..., Any]) -> Callable[..., Any]: ...
        def _raise_fault(self, code: int, persistent: bool = False) -> None: ...
        def _emcy(self, code: int, register: int) -> None: ...

    def inject(self, name: str, **kw: Any) -> None:
        """Inject a fault; see :data:`INJECTIONS`.

        * ``fault(code=0x2310, persistent=False)``: raise ``code`` (any 16-bit EMCY code);
          ``persistent`` keeps the cause so a fault reset is refused until ``clear``;
        * ``drop_tpdo(count=-1, number=None)`` / ``drop_rpdo(count=-1, number=None)``: drop
          the next ``count`` frames (-1: all until ``clear``), of every PDO or only of PDO
          ``number`` (1..4, predefined-connection-set COB-ID);
        * ``delay_tpdo(delay_s=0.1)``: send every TPDO ``delay_s`` late (all durations here
          are on the simulator's clock: the wall clock, or the simulated clock in lockstep);
        * ``stop_heartbeat`` / ``start_heartbeat``;
        * ``bus_off(duration_s=0.2)``: silent (no TX, no RX) for ``duration_s``, then
          EMCY 0x8140 and the 0x6007 reaction;
        * ``disconnect``: silent until ``clear``;
        * ``slow_sdo(delay_s=0.5)``: answer every SDO request ``delay_s`` late;
        * ``error_frame(kind="bus_off" | "error_passive")``: send a CAN error frame;
        * ``clear``: end every injection (a persistent fault becomes resettable).
        """
        if name not in INJECTIONS:
            raise ValueError(f"unknown injection {name!r} (known: {', '.join(INJECTIONS)})")
        with self.sim.lock:
            getattr(self, f"_inject_{name}")(**kw)

    def _inject_fault(self, code: int = o.EMCY_OVERCURRENT, persistent: bool = False) -> None:
        if not 0 < code <= o.EMCY_CODE_MAX:
            raise ValueError(f"fault code must be 1..0xFFFF, is {code!r}")
        self._raise_fault(code, persistent)

    def _inject_drop_tpdo(self, count: int = -1, number: int | None = None) -> None:
        self.drop_tpdo_left = count
        self.drop_tpdo_cob = None if number is None else self._pdo_cob_id(o.tpdo_cob_id, number)

    def _inject_drop_rpdo(self, count: int = -1, number: int | None = None) -> None:
        self.drop_rpdo_left = count
        self.drop_rpdo_cob = None if number is None else self._pdo_cob_id(o.rpdo_cob_id, number)

    def _pdo_cob_id(self, cob_id: Callable[[int, int], int], number: int) -> int:
        if number not in o.PDO_NUMBERS:
            raise ValueError(f"PDO number must be 1..4, is {number!r}")
        return cob_id(number, self.node_id)

    def _inject_delay_tpdo(self, delay_s: float = 0.1) -> None:
        self.delay_tpdo_s = delay_s

    def _inject_stop_heartbeat(self) -> None:
        self.heartbeat_stopped = True
        self.local.nmt.stop_heartbeat()

    def _inject_start_heartbeat(self) -> None:
        self.heartbeat_stopped = False
        period = self._od_int(o.PRODUCER_HEARTBEAT, 0, 0)
        if period:
            self.local.nmt.start_heartbeat(period)

    def _inject_bus_off(self, duration_s: float = 0.2) -> None:
        self._go_silent()
        self.sim.call_later(duration_s, self._guard(self._recover_bus_off))

    def _recover_bus_off(self) -> None:
        with self.sim.lock:
            if not self.sim.running:
                return
            self.silent = False
            self._inject_start_heartbeat()
            if self._od_int(o.ABORT_CONNECTION_OPTION, 0, 0) == ABORT_CONNECTION_FAULT and self.state in (
                SState.OPERATION_ENABLED,
                SState.QUICK_STOP_ACTIVE,
            ):
                self._raise_fault(o.EMCY_BUS_OFF_RECOVERED)
            else:
                self._emcy(o.EMCY_BUS_OFF_RECOVERED, o.ERR_REG_COMMUNICATION)

    def _inject_disconnect(self) -> None:
        self._go_silent()

    def _go_silent(self) -> None:
        self.silent = True
        self.local.nmt.stop_heartbeat()

    def _inject_slow_sdo(self, delay_s: float = 0.5) -> None:
        self.slow_sdo_s = delay_s

    def _inject_error_frame(self, kind: str = "bus_off") -> None:
        msg = error_frame(kind)
        bus = self.sim.network.bus
        assert bus is not None
        bus.send(msg)

    def _inject_clear(self) -> None:
        was_silent = self.silent
        self.silent = False
        self.drop_tpdo_left = self.drop_rpdo_left = 0
        self.drop_tpdo_cob = self.drop_rpdo_cob = None
        self.delay_tpdo_s = self.slow_sdo_s = 0.0
        self._persistent_fault = False
        if was_silent or self.heartbeat_stopped:
            self._inject_start_heartbeat()
