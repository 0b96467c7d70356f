"""One simulated CiA 402 drive on canopen's ``LocalNode``: its CANopen communication.

:class:`SimNode` adds what canopen's ``LocalNode`` lacks:

* RPDOs are latched on reception and applied at the next SYNC (transmission types
  1..240; types 254/255 apply at once); the model is stepped one SYNC period per SYNC
  (0x1006, or 0x60C2 when the EDS has no 0x1006), and the TPDOs are encoded from the model
  and sent on SYNC (every N-th SYNC for type N);
* SDO reads of statusword, actual values, mode display and error code come from the
  model; SDO writes of controlword, mode and targets act on it;
* a PDO remapping by SDO (0x1400..0x1BFF) is picked up by re-reading the maps;
* an NMT command restarts the heartbeat producer, so the new NMT state is announced at
  once (then every 0x1017 ms);
* a heartbeat consumer (0x1016) applying 0x6007 when the master goes silent: 0 nothing,
  1 fault 0x8130, 2 disable voltage, 3 quick stop; leaving NMT OPERATIONAL while the
  power stage is on disables it;
* every callback is wrapped: an exception is kept in the simulator's ``errors`` (canopen
  would only log it).

The CiA 402 application (state machine, modes, faults, statusword) is
:class:`~hobsync.simulators.cia402_device.Cia402Device`, fault injection
:class:`~hobsync.simulators.cia402_faults.FaultInjection`; both are halves of this class.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import canopen
from canopen.pdo.base import PdoMap
from canopen.sdo import SdoAbortedError

from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402 import sm
from hobsync.drivers.cia402.transport import PdoCodec, import_od

from .cia402_device import MODE_SUPPORT_BIT, Cia402Device
from .cia402_faults import FaultInjection, NodeHost
from .drive_model import DriveModel
from .drive_params import DriveModelParams

SState = sm.State

DEFAULT_PERIOD_S = 0.002  #: SYNC period used when neither 0x1006 nor 0x60C2 is set
RPDO_TIMEOUT_SYNCS = 20  #: SYNCs in OPERATION ENABLED without any RPDO -> fault 0x8250
TRANSMISSION_SYNC_MAX = 240  #: PDO transmission types 0..240 are SYNC-driven
QUICK_STOP_OPTION_DEFAULT = 2  #: 0x605A when the EDS does not say: slow down on the quick-stop ramp
FAULT_REACTION_DEFAULT = 2  #: 0x605E when the EDS does not say: slow down on the quick-stop ramp
FAULT_REACTION_COAST = 0  #: 0x605E option: disable the power stage at once
FOLLOWING_ERROR_OFF = o.UINT32_MAX  #: 0x6065 value that switches supervision off (CiA 402)
#: 0x6007 options (CiA 402): what the drive does when it loses the master
ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 1, 2, 3
#: objects whose SDO write changes the node's configuration (applied at the next SYNC / NMT)
CONFIG_OBJECTS = (
    o.COMM_CYCLE_PERIOD,
    o.INTERPOLATION_PERIOD,
    o.FOLLOWING_ERROR_WINDOW,
    o.FAULT_REACTION_OPTION,
)


class SimNode(Cia402Device, FaultInjection):
    """One simulated CiA 402 drive (node) of a :class:`Cia402Simulator`.  See the module docstring."""

    def __init__(self, sim: NodeHost, node_id: int, eds: str, params: DriveModelParams):
        self.sim = sim
        self.node_id = node_id
        self.local = canopen.LocalNode(node_id, import_od(eds, node_id))
        self.od = self.local.object_dictionary
        self.model = DriveModel(params)
        self.state = SState.NOT_READY_TO_SWITCH_ON
        self.transitions: list[int] = []  #: CiA 402 transition numbers taken, in order
        self.emcy_sent: list[int] = []  #: EMCY codes sent, in order
        self.sync_count = 0
        self.tpdos_sent = 0
        self.master_lost = False  #: the heartbeat consumer fired (0x6007 applied)
        self.period_s = DEFAULT_PERIOD_S
        self.mode_code = 0
        self.cw = 0
        self._last_cw = 0
        self._targets: dict[int, int] = {o.TARGET_POSITION: 0, o.TARGET_VELOCITY: 0, o.VELOCITY_OFFSET: 0}
        self._pending: dict[int, int] = {}
        self._pending_rpdo = False
        self._no_rpdo_syncs = 0
        self._pdo_dirty = False
        self._config_dirty = False
        self._fault_latched = 0  #: a sim-level fault code waiting for the fault reset
        self._persistent_fault = False
        self._tpdo_last: dict[int, bytes] = {}
        self._rpdo_codecs: dict[int, PdoCodec] = {}  #: id(RPDO map) -> codec (rebuilt on remap)
        self._tpdo_codecs: list[tuple[PdoMap, PdoCodec]] = []  #: enabled TPDOs (rebuilt on remap)
        self._rpdo_sync = False  #: an enabled RPDO is SYNC-driven (types 0..240): RPDO timeout armed
        self._qs_option = QUICK_STOP_OPTION_DEFAULT  #: 0x605A (kept current: SDO writes, config)
        self._consumer_ms = 0
        self._consumer_master = 0
        self._master_hb_s: float | None = None
        self._master_sub: int | None = None
        self._hb_cb = self._guard(self._on_master_hb)
        # injections
        self.silent = False
        self.heartbeat_stopped = False
        self.drop_tpdo_left = 0  #: -1: drop all
        self.drop_rpdo_left = 0
        self.drop_tpdo_cob: int | None = None  #: drop only this TPDO COB-ID (None: every TPDO)
        self.drop_rpdo_cob: int | None = None
        self.delay_tpdo_s = 0.0
        self.slow_sdo_s = 0.0
        modes = self.od.get(o.SUPPORTED_DRIVE_MODES)
        supported = modes.default if modes is not None else o.UINT32_MAX
        self.supported_modes = {code for code, bit in MODE_SUPPORT_BIT.items() if supported >> bit & 1}

    # -- setup -------------------------------------------------------------------------
    def attach(self, network: canopen.Network) -> None:
        network.add_node(self.local)
        self.local.add_read_callback(self._guard(self._on_sdo_read))
        self.local.add_write_callback(self._guard(self._on_sdo_write))
        network.unsubscribe(self.local.sdo.rx_cobid, self.local.sdo.on_request)
        network.subscribe(self.local.sdo.rx_cobid, self._guard(self._on_sdo_request))
        network.subscribe(o.COB_NMT, self._guard(self._on_nmt))
        network.subscribe(self._sync_cob_id(), self._guard(self._on_sync))
        self._read_maps()
        self._configure_from_od()

    def boot(self) -> None:
        """Power-on: boot-up message, PRE-OPERATIONAL, CiA 402 NOT READY -> SWITCH ON DISABLED."""
        with self.sim.lock:
            self.local.nmt.send_command(o.NMT_CMD_RESET_NODE)  # INITIALISING: sends the boot-up message
            self.local.nmt.send_command(o.NMT_CMD_ENTER_PRE_OPERATIONAL)  # starts the heartbeat per 0x1017
            self._set_state(SState.SWITCH_ON_DISABLED, 1)

    def _sync_cob_id(self) -> int:
        if o.COB_ID_SYNC_OBJECT not in self.od:
            return o.COB_SYNC
        return int(self.od[o.COB_ID_SYNC_OBJECT].default) & o.COB_ID_MASK

    def _od_int(self, index: int, sub: int = 0, default: int = 0) -> int:
        if index not in self.od:
            return default
        entry = self.od[index]
        is_var = isinstance(entry, canopen.objectdictionary.ODVariable)
        if not is_var and sub not in entry:
            return default
        try:
            obj = self.local.sdo[index] if is_var else self.local.sdo[index][sub]
            return int(obj.raw)
        except (SdoAbortedError, KeyError, TypeError, ValueError):
            return default

    def _configure_from_od(self) -> None:
        cycle_us = self._od_int(o.COMM_CYCLE_PERIOD, 0, 0)
        value, index = self._od_int(o.INTERPOLATION_PERIOD, 1, 0), self._od_int(o.INTERPOLATION_PERIOD, 2, 0)
        interp_s = value * 10.0**index if value else 0.0
        self.period_s = cycle_us / 1e6 if cycle_us else (interp_s or DEFAULT_PERIOD_S)
        self.model.set_interpolation_period_s(interp_s or self.period_s)
        window = self._od_int(o.FOLLOWING_ERROR_WINDOW, 0, 0)
        changes: dict[str, object] = {}
        if 0 < window < FOLLOWING_ERROR_OFF:
            changes["following_error_window_counts"] = window
        elif window == FOLLOWING_ERROR_OFF:
            changes["following_error_window_counts"] = 1 << 40  # CiA 402: supervision off
        reaction = self._od_int(o.FAULT_REACTION_OPTION, 0, FAULT_REACTION_DEFAULT)
        changes["fault_reaction"] = "coast" if reaction == FAULT_REACTION_COAST else "ramp"
        self.model.params = self.model.params.replace(**changes)
        self.mode_code = self._od_int(o.MODES_OF_OPERATION, 0, 0)
        self._qs_option = self._od_int(o.QUICK_STOP_OPTION, 0, QUICK_STOP_OPTION_DEFAULT)

    def _read_maps(self) -> None:
        """(Re-)read RPDO and TPDO maps from the object dictionary (a remapping by SDO)."""
        net = self.sim.network
        for m in self.local.rpdo.map.values():
            if m.enabled and m.cob_id in net.subscribers and m.on_message in net.subscribers[m.cob_id]:
                net.unsubscribe(m.cob_id, m.on_message)
        for maps in (self.local.rpdo.map, self.local.tpdo.map):
            for m in maps.values():
                m.read(from_od=False)
                if maps is self.local.tpdo.map and m.enabled:
                    net.unsubscribe(m.cob_id, m.on_message)  # a producer does not listen to itself
        for m in self.local.rpdo.map.values():
            if not m.callbacks:
                m.add_callback(self._guard(self._on_rpdo))
        self._rpdo_codecs = {id(m): PdoCodec(m) for m in self.local.rpdo.map.values()}
        self._tpdo_codecs = [
            (m, PdoCodec(m)) for m in self.local.tpdo.map.values() if m.enabled and m.trans_type is not None
        ]
        self._rpdo_sync = any(
            m.enabled and m.trans_type is not None and m.trans_type <= TRANSMISSION_SYNC_MAX
            for m in self.local.rpdo.map.values()
        )
        self._tpdo_last.clear()
        self._pdo_dirty = False

    def own_cob_ids(self) -> set[int]:
        cobs = {o.COB_SDO_TX + self.node_id, o.COB_EMCY + self.node_id, o.COB_HEARTBEAT + self.node_id}
        cobs |= {m.cob_id for m in self.local.tpdo.map.values() if m.cob_id}
        return cobs

    def _guard(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except SdoAbortedError:
                raise  # the SDO server turns it into an abort frame: the intended answer
            except Exception as exc:
                self.sim.record_error(exc, f"node {self.node_id} {fn.__name__}")
                return None

        wrapped.__name__ = fn.__name__
        return wrapped

    # -- SDO -----------------------------------------------------------------------------
    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent:
            return
        if self.slow_sdo_s > 0:
            self.sim.call_later(self.slow_sdo_s, self._guard(self._sdo_late), can_id, bytes(data), timestamp)
            return
        with self.sim.lock:
            self.local.sdo.on_request(can_id, data, timestamp)

    def _sdo_late(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self.sim.lock:
            if not self.silent and self.sim.running:
                self.local.sdo.on_request(can_id, bytearray(data), timestamp)

    def _on_sdo_read(self, index: int, subindex: int, od: Any) -> int | None:
        return self._live_value(index)

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data) if hasattr(od, "decode_raw") else None
        if index == o.MODES_OF_OPERATION:
            if int(value) not in self.supported_modes:
                raise SdoAbortedError(o.SDO_ABORT_VALUE_RANGE)
            self._set_mode(int(value))
        elif index == o.CONTROLWORD:
            self.cw = int(value)
            self._apply_controlword()
        elif index == o.QUICK_STOP_OPTION:
            self._qs_option = int(value)
        elif index in self._targets:
            self._targets[index] = int(value)
        elif index == o.CONSUMER_HEARTBEAT and subindex == 1:
            self._set_consumer(int(value))
        elif o.RPDO_COMM <= index <= o.PDO_PARAMETERS_LAST:
            self._pdo_dirty = True  # stored after this callback: re-read at the next SYNC / start
        elif index in CONFIG_OBJECTS:
            self._config_dirty = True  # stored after this callback: applied at the next SYNC / NMT

    # -- heartbeat consumer ----------------------------------------------------------------
    def _set_consumer(self, value: int) -> None:
        net = self.sim.network
        if self._master_sub is not None:
            net.unsubscribe(o.COB_HEARTBEAT + self._master_sub, self._hb_cb)
            self._master_sub = None
        self._consumer_ms = value & o.UINT16_MAX
        self._consumer_master = (value >> 16) & o.NODE_ID_MASK
        self._master_hb_s = None
        self.master_lost = False
        if self._consumer_ms and self._consumer_master:
            self._master_sub = self._consumer_master
            net.subscribe(o.COB_HEARTBEAT + self._consumer_master, self._hb_cb)

    def _on_master_hb(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent:
            return
        self._master_hb_s = self.sim.now_s()
        self.master_lost = False

    def watchdog(self, now: float) -> None:
        """Heartbeat consumer (called by the simulator's watchdog thread, or by its pump in
        lockstep; lock held); ``now`` in s on the simulator's clock."""
        if self.silent or not self._consumer_ms or self._master_hb_s is None or self.master_lost:
            return
        if (now - self._master_hb_s) * 1000.0 > self._consumer_ms:
            self.master_lost = True
            self._abort_connection(o.EMCY_HEARTBEAT)

    def _abort_connection(self, code: int) -> None:
        """Apply 0x6007 (abort connection option) after a communication loss."""
        option = self._od_int(o.ABORT_CONNECTION_OPTION, 0, 0)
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
        if self.silent or len(data) < 2 or data[1] not in (o.NMT_ALL_NODES, self.node_id):
            return
        with self.sim.lock:
            self._nmt_command(data[0])

    def _nmt_command(self, cmd: int) -> None:
        if cmd in (o.NMT_CMD_RESET_NODE, o.NMT_CMD_RESET_COMMUNICATION):  # boot again
            self.local.nmt.send_command(o.NMT_CMD_RESET_NODE)
            self.local.nmt.send_command(o.NMT_CMD_ENTER_PRE_OPERATIONAL)
            if self.state in (SState.OPERATION_ENABLED, SState.QUICK_STOP_ACTIVE):
                self._set_state(SState.SWITCH_ON_DISABLED, 9)
            return
        if self.local.nmt.state != "OPERATIONAL" and self.state in (
            SState.OPERATION_ENABLED,
            SState.QUICK_STOP_ACTIVE,
        ):
            self._set_state(SState.SWITCH_ON_DISABLED, 9)  # PDOs stopped: no setpoints any more
        if self._pdo_dirty:
            self._read_maps()
        self._configure_from_od()
        self._config_dirty = False
        nmt = self.local.nmt
        if getattr(nmt, "_send_task", None) is not None:  # canopen NmtSlave internals (2.4)
            nmt.start_heartbeat(nmt._heartbeat_time_ms)  # announce the new NMT state at once

    # -- RPDO / SYNC / TPDO ----------------------------------------------------------------
    def _on_rpdo(self, m: PdoMap) -> None:
        if self.silent or self.local.nmt.state != "OPERATIONAL":
            return
        if self.drop_rpdo_left and self.drop_rpdo_cob in (None, m.cob_id):
            if self.drop_rpdo_left > 0:
                self.drop_rpdo_left -= 1
            return
        codec = self._rpdo_codecs.get(id(m))
        values = codec.decode() if codec is not None else {v.index: int(v.raw) for v in m.map}
        with self.sim.lock:
            if m.trans_type is not None and m.trans_type <= TRANSMISSION_SYNC_MAX:
                self._pending.update(values)
                self._pending_rpdo = True
            else:
                self._apply_values(values)
                self._no_rpdo_syncs = 0

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent:
            return
        with self.sim.lock:
            if self._pdo_dirty:
                self._read_maps()
            if self._config_dirty:
                self._configure_from_od()
                self._config_dirty = False
            self.sync_count += 1
            if self.local.nmt.state != "OPERATIONAL":
                return
            if self._pending_rpdo:
                values, self._pending, self._pending_rpdo = self._pending, {}, False
                self._apply_values(values)
                self._no_rpdo_syncs = 0
            elif self.state is SState.OPERATION_ENABLED and self._rpdo_sync:
                self._no_rpdo_syncs += 1
                if self._no_rpdo_syncs > RPDO_TIMEOUT_SYNCS:
                    self._no_rpdo_syncs = 0
                    self._raise_fault(o.EMCY_RPDO_TIMEOUT)
            self._step(self.period_s)
            frames = self._encode_tpdos()
        for cob_id, payload in frames:
            self._send_tpdo(cob_id, payload)

    def _encode_tpdos(self) -> list[tuple[int, bytes]]:
        frames: list[tuple[int, bytes]] = []
        for m, codec in self._tpdo_codecs:
            t = m.trans_type
            assert t is not None
            cyclic = 1 <= t <= TRANSMISSION_SYNC_MAX
            if cyclic and self.sync_count % t:
                continue  # not due: nothing to encode
            values: dict[int, int] = {}
            for index, sub in codec.objects:
                live = self._live_value(index)
                values[index] = live if live is not None else self._od_int(index, sub, 0)
            codec.encode(values)
            payload = bytes(m.data)
            # 1..240: every t-th SYNC; 0, 254, 255: on change, evaluated at SYNC (values only
            # change at SYNC)
            due = cyclic or self._tpdo_last.get(m.cob_id) != payload
            if due:
                self._tpdo_last[m.cob_id] = payload
                frames.append((m.cob_id, payload))
        return frames

    def _send_tpdo(self, cob_id: int, payload: bytes) -> None:
        if self.drop_tpdo_left and self.drop_tpdo_cob in (None, cob_id):
            if self.drop_tpdo_left > 0:
                self.drop_tpdo_left -= 1
            return
        if self.delay_tpdo_s > 0:
            self.sim.call_later(self.delay_tpdo_s, self._guard(self._send_now), cob_id, payload)
            return
        self._send_now(cob_id, payload)

    def _send_now(self, cob_id: int, payload: bytes) -> None:
        if self.silent or not self.sim.running:
            return
        self.sim.network.send_message(cob_id, payload)
        self.tpdos_sent += 1
