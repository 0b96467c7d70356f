"""NMT, the heartbeat consumer and the own clock of a simulated CiA 402 drive.

:class:`NmtReactions` is the third half of :class:`~hobsync.simulators.cia402_node.SimNode`
(with its CANopen communication and :class:`~hobsync.simulators.cia402_device.Cia402Device`):
what a drive does when the master is lost or someone else commands it.

**NMT commands** (CiA 301; a frame that is not 2 bytes is ignored):

* *start*: OPERATIONAL (maps and options written by SDO are picked up);
* *stop*: STOPPED: no PDO, SDO or EMCY any more, the heartbeat goes on with STOPPED;
* *enter pre-operational*: PRE-OPERATIONAL: SDO, EMCY and heartbeat, no PDO;
* *reset communication*: the communication objects 0x1000..0x1FFF return to their
  EDS defaults (PDO mapping, 0x1006, 0x1016 consumer off, 0x1017 heartbeat off), then the
  boot-up message and PRE-OPERATIONAL;
* *reset node*: the same, and the application objects 0x2000..0x9FFF and the CiA 402 state
  machine return to their power-on state (SWITCH ON DISABLED) once the motor is at rest.

A node that leaves OPERATIONAL (stop, pre-operational, either reset) while its power stage
is on applies 0x6007 as CiA 402 says for "NMT stopped" and the resets (1: fault, so the
0x605E fault reaction; 2: disable voltage; 3: quick stop; 0, "no action", is taken as a
quick stop here: without PDOs nothing would ever stop the motor).  So the motor stops on
its quick-stop ramp 0x6085 (the shipped profiles: 0x6007 = 1, 0x605E = 2), it does not keep
turning.

**Heartbeat consumer** (0x1016): the master silent for longer than its time -> 0x6007 with
EMCY 0x8130.

**Own clock**: a drive keeps its time when no SYNC comes (the master died, the node is not
OPERATIONAL).  :meth:`NmtReactions.watchdog` (the simulator's watchdog thread every 5 ms on
``time.monotonic()``, or its pump in lockstep on the simulated clock) steps the model one
SYNC period at a time for every period that has passed since its last step, once the last
SYNC is older than :data:`OWN_CLOCK_AFTER_PERIODS` periods (after the simulator changed its
time base, lockstep on or off, only once a SYNC came on the new one).  A CSP drive in OPERATION
ENABLED then goes on at its last velocity (the target moves by the velocity offset
0x60B1), CSV / PV keep their target velocity, and the quick stop and the fault reaction run
to standstill, all without SYNC.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402 import sm

from .cia402_faults import NodeHost
from .drive_model import DriveModel

SState = sm.State

#: 0x6007 options (CiA 402): what the drive does when it loses the master
ABORT_NO_ACTION, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3
OWN_CLOCK_AFTER_PERIODS = 3  #: no SYNC for this many periods: the node steps on its own clock
OWN_STEPS_MAX = 5000  #: steps made up at once at most (a stalled thread does not block for long)
NMT_STATE_NAMES = {
    o.NMT_CMD_START: "OPERATIONAL",
    o.NMT_CMD_STOP: "STOPPED",
    o.NMT_CMD_ENTER_PRE_OPERATIONAL: "PRE-OPERATIONAL",
}
RESET_COMMANDS = (o.NMT_CMD_RESET_NODE, o.NMT_CMD_RESET_COMMUNICATION)
#: 0x1016 sub 1: master node id << 16 | time ms
CONSUMER_MASTER_SHIFT = 16


class NmtReactions:
    """NMT, heartbeat consumer and own clock of a simulated node.  See the module docstring."""

    # set up by SimNode.__init__
    sim: NodeHost
    node_id: int
    local: Any
    od: Any
    model: DriveModel
    state: SState
    silent: bool
    period_s: float
    master_lost: bool
    _consumer_ms: int
    _consumer_master: int
    _master_hb_s: float | None
    _master_sub: int | None
    _hb_cb: Callable[..., Any]
    _pdo_dirty: bool
    _config_dirty: bool
    _last_sync_s: float | None  #: simulator time of the last SYNC processed
    _last_step_s: float | None  #: simulator time the model has been stepped to
    _app_reset_pending: bool
    own_steps: int  #: model steps made on the own clock (no SYNC)

    if TYPE_CHECKING:  # provided by SimNode and Cia402Device

        def _od_int(self, index: int, sub: int = 0, default: int = 0) -> int: ...
        def _read_maps(self) -> None: ...
        def _configure_from_od(self) -> None: ...
        def _step(self, period_s: float, own_clock: bool = False) -> None: ...
        def _raise_fault(self, code: int, persistent: bool = False) -> None: ...
        def _emcy(self, code: int, register: int) -> None: ...
        def _set_state(self, state: SState, transition: int) -> None: ...
        def _reset_application(self) -> None: ...

    # -- heartbeat consumer --------------------------------------------------------------
    def _set_consumer(self, value: int) -> None:
        net = self.sim.network
        if self._master_sub is not None:
            net.unsubscribe(o.COB_HEARTBEAT + self._master_sub, self._hb_cb)
            self._master_sub = None
        self._consumer_ms = value & o.UINT16_MAX
        self._consumer_master = (value >> CONSUMER_MASTER_SHIFT) & o.NODE_ID_MASK
        self._master_hb_s = None
        self.master_lost = False
        if self._consumer_ms and self._consumer_master:
            self._master_sub = self._consumer_master
            net.subscribe(o.COB_HEARTBEAT + self._consumer_master, self._hb_cb)

    def _on_master_hb(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent or len(data) != o.HEARTBEAT_FRAME_BYTES:
            return  # a malformed heartbeat is not a sign of life
        self._master_hb_s = self.sim.now_s()
        self.master_lost = False

    def watchdog(self, now: float) -> None:
        """Heartbeat consumer and own clock (called by the simulator's watchdog thread, or
        by its pump in lockstep; lock held); ``now`` in s on the simulator's clock."""
        self._own_clock(now)
        if self.silent or not self._consumer_ms or self._master_hb_s is None or self.master_lost:
            return
        if (now - self._master_hb_s) * 1000.0 > self._consumer_ms:
            self.master_lost = True
            self._abort_connection(o.EMCY_HEARTBEAT)

    def restamp_clock(self, now: float) -> None:
        """The simulator changed its time base (lockstep on / off): the last master heartbeat
        and model step count as seen at ``now`` on the new clock, and no SYNC has come on
        it yet (the master's SYNC on the old clock says nothing about the new one)."""
        if self._master_hb_s is not None:
            self._master_hb_s = now
        self._last_sync_s = None
        if self._last_step_s is not None:
            self._last_step_s = now

    def _own_clock(self, now: float) -> None:
        """Step the model for every SYNC period since its last step once SYNCs have stopped
        (or are not processed: the node is not OPERATIONAL).  After a change of the time base
        and before the first SYNC on it, a drive in OPERATION ENABLED waits for that SYNC
        (the master changed clocks, it did not die); a stop in progress runs on."""
        last = self._last_step_s
        if last is None:
            return  # never stepped (no SYNC yet): the drive is at rest since power-on
        period = self.period_s
        operational = self.local.nmt.state == "OPERATIONAL"
        if self._last_sync_s is None:
            if operational and self.state is SState.OPERATION_ENABLED:
                self._last_step_s = now
                return
        elif operational and now - self._last_sync_s <= OWN_CLOCK_AFTER_PERIODS * period:
            return
        due = int((now - last) / period + 1e-9)
        if due <= 0:
            return
        steps = min(due, OWN_STEPS_MAX)
        for _ in range(steps):
            self._step(period, own_clock=True)
        self.own_steps += steps
        self._last_step_s = now if steps < due else last + steps * period

    def _abort_connection(self, code: int, *, must_stop: bool = False) -> None:
        """Apply 0x6007 (abort connection option) after a communication loss (``code``: the
        EMCY).  ``must_stop``: the node no longer takes PDOs, so option 0 stops it too."""
        option = self._od_int(o.ABORT_CONNECTION_OPTION, 0, 0)
        if must_stop and option == ABORT_NO_ACTION:
            option = ABORT_QUICK_STOP
        if self.state not in (SState.OPERATION_ENABLED, SState.QUICK_STOP_ACTIVE):
            if option == ABORT_FAULT and self.state not in (SState.FAULT, SState.FAULT_REACTION_ACTIVE):
                self._emcy(code, o.ERR_REG_COMMUNICATION)
            return
        if option == ABORT_FAULT:
            self._raise_fault(code)
        elif option == ABORT_DISABLE_VOLTAGE:
            self._emcy(code, o.ERR_REG_COMMUNICATION)
            self._set_state(SState.SWITCH_ON_DISABLED, 9)
        elif option == ABORT_QUICK_STOP:
            self._emcy(code, o.ERR_REG_COMMUNICATION)
            if self.state is SState.OPERATION_ENABLED:
                self._set_state(SState.QUICK_STOP_ACTIVE, 11)

    # -- NMT -----------------------------------------------------------------------------
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent or len(data) != o.NMT_FRAME_BYTES or data[1] not in (o.NMT_ALL_NODES, self.node_id):
            return  # CiA 301: an NMT frame of another length is not an NMT command
        with self.sim.lock:
            self._nmt_command(data[0])

    def _nmt_command(self, cmd: int) -> None:
        nmt = self.local.nmt
        if cmd in RESET_COMMANDS:
            self._reset(cmd)
            return
        if cmd not in NMT_STATE_NAMES:
            return  # not a CiA 301 command: ignored
        was_operational = nmt.state == "OPERATIONAL"
        nmt.send_command(cmd)
        if was_operational and cmd != o.NMT_CMD_START:
            self._abort_connection(o.EMCY_COMMUNICATION, must_stop=True)
        if self._pdo_dirty:
            self._read_maps()
        self._configure_from_od()
        self._config_dirty = False
        if getattr(nmt, "_send_task", None) is not None:  # canopen NmtSlave internals (2.4)
            nmt.start_heartbeat(nmt._heartbeat_time_ms)  # announce the new NMT state at once

    def _reset(self, cmd: int) -> None:
        """Reset communication / reset node (see the module docstring)."""
        nmt = self.local.nmt
        if self.state in (SState.OPERATION_ENABLED, SState.QUICK_STOP_ACTIVE):
            self._abort_connection(o.EMCY_COMMUNICATION, must_stop=True)  # EMCY while still up
        self._restore_defaults(*o.COMMUNICATION_AREA)
        self._set_consumer(self._od_int(o.CONSUMER_HEARTBEAT, 1, 0))
        self._read_maps()
        self._configure_from_od()
        self._config_dirty = False
        if cmd == o.NMT_CMD_RESET_NODE:
            self._app_reset_pending = True
            if not self.model.power_stage_on:
                self._reset_application()
        nmt.stop_heartbeat()
        nmt.send_command(o.NMT_CMD_RESET_NODE)  # INITIALISING: the boot-up message
        nmt.send_command(o.NMT_CMD_ENTER_PRE_OPERATIONAL)  # heartbeat per the reset 0x1017

    def _restore_defaults(self, first: int, last: int) -> None:
        """Objects ``first..last`` back to their EDS defaults (values written are forgotten)."""
        store = self.local.data_store
        for index in [i for i in store if first <= i <= last]:
            del store[index]
