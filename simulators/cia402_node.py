"""One simulated CiA 402 drive on canopen's ``LocalNode``: its CANopen communication.

:class:`SimNode` adds what canopen's ``LocalNode`` lacks:

* RPDOs are latched on reception and applied at the next SYNC (transmission types
  1..240; types 254/255 apply at once); the model is stepped one SYNC period per SYNC
  (0x1006, or 0x60C2 when the EDS has no 0x1006) -- in lockstep the SYNCs of one pump (one
  simulated instant, e.g. a second master's burst and ours) are one step -- and the TPDOs are encoded
  from the model and sent on SYNC (every N-th SYNC for type N); a SYNC without a new CSP
  target moves the target on by the velocity offset; without SYNC the model keeps its own
  time (:mod:`hobsync.simulators.cia402_nmt`);
* malformed frames are ignored as a CiA 301 device ignores them, never raised: an RPDO
  shorter than its mapping (EMCY 0x8210; a longer one is used and reported with 0x8220), a
  SYNC of more than one byte (EMCY 0x8240), an SDO request that is not 8 bytes, an NMT
  frame that is not 2 bytes, a master heartbeat that is not 1 byte;
* 0x6085 (quick-stop deceleration, counts/s^2, by RPDO or SDO) is the model's quick-stop
  and fault-reaction ramp; a new value applies from the next stop on (a ramp in progress
  keeps its deceleration), 0 keeps the last one;
* SDO reads of statusword, actual values, mode display and error code come from the
  model; SDO writes of controlword, mode and targets act on it;
* a PDO remapping by SDO (0x1400..0x1BFF) is picked up by re-reading the maps;
* an NMT command restarts the heartbeat producer, so the new NMT state is announced at
  once (then every 0x1017 ms);
* NMT commands, the heartbeat consumer (0x1016) and 0x6007:
  :class:`~hobsync.simulators.cia402_nmt.NmtReactions`;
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
from .cia402_nmt import NmtReactions
from .drive_model import DriveModel
from .drive_params import DriveModelParams, decel_counts_per_s2, decel_rad_s2

SState = sm.State

DEFAULT_PERIOD_S = 0.002  #: SYNC period used when neither 0x1006 nor 0x60C2 is set
RPDO_TIMEOUT_SYNCS = 20  #: SYNCs in OPERATION ENABLED without any RPDO -> fault 0x8250
TRANSMISSION_SYNC_MAX = 240  #: PDO transmission types 0..240 are SYNC-driven
QUICK_STOP_OPTION_DEFAULT = 2  #: 0x605A when the EDS does not say: slow down on the quick-stop ramp
FAULT_REACTION_DEFAULT = 2  #: 0x605E when the EDS does not say: slow down on the quick-stop ramp
FAULT_REACTION_COAST = 0  #: 0x605E option: disable the power stage at once
FOLLOWING_ERROR_OFF = o.UINT32_MAX  #: 0x6065 value that switches supervision off (CiA 402)
FRAMES_IGNORED_MAX = 100  #: malformed frames remembered per node (for tests and benches)
#: objects whose SDO write changes the node's configuration (applied at the next SYNC / NMT)
CONFIG_OBJECTS = (
    o.COMM_CYCLE_PERIOD,
    o.INTERPOLATION_PERIOD,
    o.FOLLOWING_ERROR_WINDOW,
    o.FAULT_REACTION_OPTION,
)


class SimNode(Cia402Device, NmtReactions, FaultInjection):
    """One simulated CiA 402 drive (node) of a :class:`Cia402Simulator`.  See the module docstring."""

    def __init__(self, sim: NodeHost, node_id: int, eds: str, params: DriveModelParams):
        self.sim = sim
        self.node_id = node_id
        self.local = canopen.LocalNode(node_id, import_od(eds, node_id))
        self.od = self.local.object_dictionary
        self.model = DriveModel(params)
        self.precut_gear = None  #: a test or bench sets a PrecutGear (0x60FD probe input)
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
        self._last_sync_s: float | None = None
        self._last_step_s: float | None = None
        self._app_reset_pending = False
        self.own_steps = 0  #: model steps made on the own clock (no SYNC)
        self.syncs_at_once = 0  #: lockstep: SYNCs beyond the first of one instant (no step of their own)
        self._syncs_pending = 0  #: lockstep: SYNCs of this pump, stepped once by flush_syncs()
        self._power_on_decel = decel_counts_per_s2(params)  #: 0x6085 at power-on, counts/s^2
        self._stop_decel = self._power_on_decel  #: 0x6085 latched from RPDO / SDO, counts/s^2
        self.frames_ignored: list[str] = []  #: malformed frames ignored, why (bounded)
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
        network.unsubscribe(o.COB_NMT, self.local.nmt.on_command)  # ours checks the frame first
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

    # -- quick-stop deceleration 0x6085 ---------------------------------------------------
    def _set_stop_decel(self, counts_per_s2: int) -> None:
        """0x6085 received (RPDO or SDO); 0 is no deceleration: the last one is kept."""
        if counts_per_s2 > 0:
            self._stop_decel = counts_per_s2
            self._apply_stop_decel()

    def _apply_stop_decel(self) -> None:
        """The latched 0x6085 as the model's ramp, unless a stop is in progress (it keeps
        the deceleration it started with: the stop time is meant from its start)."""
        m = self.model
        if m.fault_reaction_active or (m.mode == "quick_stop" and m.power_stage_on):
            return
        decel = decel_rad_s2(self._stop_decel, m.params.counts_per_rev)
        if decel != m.params.quick_stop_decel_rad_s2:
            m.update_params(quick_stop_decel_rad_s2=decel)

    def _reset_application(self) -> None:
        """NMT reset node, application part: objects 0x2000..0x9FFF and the CiA 402
        application back to their power-on state (SWITCH ON DISABLED, no fault)."""
        self._app_reset_pending = False
        self._restore_defaults(*o.APPLICATION_AREA)
        self._stop_decel = self._power_on_decel
        self.model.clear_fault()
        self._fault_latched = 0
        self._persistent_fault = False
        self._targets = dict.fromkeys(self._targets, 0)
        self._pending, self._pending_rpdo = {}, False
        self.cw = self._last_cw = 0
        self._configure_from_od()
        self._apply_stop_decel()
        self.state = SState.NOT_READY_TO_SWITCH_ON
        self._set_state(SState.SWITCH_ON_DISABLED, 1)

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
    def _ignore(self, why: str) -> None:
        if len(self.frames_ignored) < FRAMES_IGNORED_MAX:
            self.frames_ignored.append(why)

    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent or self.local.nmt.state == "STOPPED":
            return  # CiA 301: no SDO in STOPPED
        if len(data) != o.SDO_FRAME_BYTES:
            self._ignore(f"SDO request of {len(data)} bytes: {bytes(data).hex()}")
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
        elif index == o.QUICK_STOP_DECELERATION:
            self._set_stop_decel(int(value))
        elif index in self._targets:
            self._targets[index] = int(value)
        elif index == o.CONSUMER_HEARTBEAT and subindex == 1:
            self._set_consumer(int(value))
        elif o.RPDO_COMM <= index <= o.PDO_PARAMETERS_LAST:
            self._pdo_dirty = True  # stored after this callback: re-read at the next SYNC / start
        elif index in CONFIG_OBJECTS:
            self._config_dirty = True  # stored after this callback: applied at the next SYNC / NMT

    # -- RPDO / SYNC / TPDO ----------------------------------------------------------------
    def _on_rpdo(self, m: PdoMap) -> None:
        if self.silent or self.local.nmt.state != "OPERATIONAL":
            return
        if self.drop_rpdo_left and self.drop_rpdo_cob in (None, m.cob_id):
            if self.drop_rpdo_left > 0:
                self.drop_rpdo_left -= 1
            return
        codec = self._rpdo_codecs.get(id(m))
        if codec is not None and len(m.data) != codec.bytes_needed and self._rpdo_length_error(m, codec):
            return
        values = codec.decode() if codec is not None else {v.index: int(v.raw) for v in m.map}
        with self.sim.lock:
            if m.trans_type is not None and m.trans_type <= TRANSMISSION_SYNC_MAX:
                self._pending.update(values)
                self._pending_rpdo = True
            else:
                self._apply_values(values)
                self._no_rpdo_syncs = 0

    def _rpdo_length_error(self, m: PdoMap, codec: PdoCodec) -> bool:
        """An RPDO of the wrong length (CiA 301): shorter than the mapping -> not processed,
        EMCY 0x8210 (True); longer -> the first bytes are used, EMCY 0x8220 (False)."""
        n = len(m.data)
        short = n < codec.bytes_needed
        self._ignore(
            f"RPDO 0x{m.cob_id:03X} of {n} bytes, mapping {codec.bytes_needed}: {bytes(m.data).hex()}"
        )
        with self.sim.lock:
            self._emcy(o.EMCY_PDO_LENGTH if short else o.EMCY_PDO_LENGTH_EXCEEDED, o.ERR_REG_COMMUNICATION)
        return short

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent:
            return
        with self.sim.lock:
            if self._pdo_dirty:
                self._read_maps()
            if self._config_dirty:
                self._configure_from_od()
                self._config_dirty = False
            if self.local.nmt.state != "OPERATIONAL":
                return  # no SYNC processing: the node keeps its own time (watchdog)
            if len(data) > o.SYNC_FRAME_BYTES_MAX:
                self._ignore(f"SYNC of {len(data)} bytes: {bytes(data).hex()}")
                self._emcy(o.EMCY_SYNC_LENGTH, o.ERR_REG_COMMUNICATION)
                return
            self.sync_count += 1
            self._last_sync_s = self._last_step_s = self.sim.now_s()
            if self.sim.lockstep:  # one simulated instant per pump: flush_syncs() steps once
                self._syncs_pending += 1
                return
            frames = self._sync_cycle()
        for cob_id, payload in frames:
            self.send_tpdo(cob_id, payload)

    def flush_syncs(self) -> list[tuple[int, bytes]]:
        """(lock held; lockstep, the end of the simulator's pump) The SYNCs of this instant
        as one cycle of the application: a second master's burst is one step, not several
        periods the clock never had.  Returns the TPDO frames to send (after the lock)."""
        n, self._syncs_pending = self._syncs_pending, 0
        if not n:
            return []
        self.syncs_at_once += n - 1
        return self._sync_cycle()

    def _sync_cycle(self) -> list[tuple[int, bytes]]:
        """(lock held) One SYNC cycle: the latched RPDOs applied, the model stepped one
        period, the TPDOs due encoded."""
        new_target = False
        if self._pending_rpdo:
            values, self._pending, self._pending_rpdo = self._pending, {}, False
            new_target = o.TARGET_POSITION in values
            self._apply_values(values)
            self._no_rpdo_syncs = 0
        elif self.state is SState.OPERATION_ENABLED and self._rpdo_sync:
            self._no_rpdo_syncs += 1
            if self._no_rpdo_syncs > RPDO_TIMEOUT_SYNCS:
                self._no_rpdo_syncs = 0
                self._raise_fault(o.EMCY_RPDO_TIMEOUT)
        # a SYNC without a new CSP target (a lost RPDO): the target moves on by the velocity
        # offset, as if the master had sent it
        self._step(self.period_s, own_clock=not new_target)
        return self._encode_tpdos()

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

    def send_tpdo(self, cob_id: int, payload: bytes) -> None:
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
