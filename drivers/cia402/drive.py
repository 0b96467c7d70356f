"""One CiA 402 axis on a :class:`~hobsync.drivers.cia402.bus.Cia402Bus`.

**Configuration** by SDO in :meth:`Cia402Drive.configure` only (blocking allowed there,
:mod:`hobsync.drivers.cia402.setup`): NMT PRE-OPERATIONAL; 0x1006 SYNC period and 0x60C2
interpolation period (= the engine cycle), 0x6065, 0x605A, 0x605E, 0x6007, 0x6098, 0x6060;
the PDO mapping of the drive profile, written and then read back (a mismatch raises
:class:`DriveConfigError` naming the PDO and the objects); 0x1016 (the drive watches the
master's heartbeat) and 0x1017 (its own heartbeat); NMT OPERATIONAL; then the first
heartbeat in OPERATIONAL is awaited (a node that never sends one is reported as such).

Afterwards everything is non-blocking: the CiA 402 state machine
(:mod:`hobsync.drivers.cia402.sm`) picks one controlword per cycle from the statusword.

**Drive-side stop ramp** (0x6085): when the profile maps ``quick_stop_deceleration`` in an
RPDO, ``Capabilities.stop_ramp`` is True and the latest
``Setpoint.stop_decel_counts_per_s2`` (clamped to UINT32; None keeps the last) goes out in
it, so the drive's own quick stop and fault reaction ramp at it.  Until the first setpoint
carries one the RPDO repeats the drive's own 0x6085 (read at configure).  When it is not
mapped, the drive option ``quick_stop_deceleration_counts_per_s2`` (if set) is written by
SDO at configure: a static ramp.

PDO rates follow the drive profile (:mod:`hobsync.drivers.cia402.tx`):

* an RPDO with ``send = "cycle"`` goes out every cycle; one with ``send = "on_change"``
  in the cycle its encoded content differs from the last frame sent, and otherwise again
  after ``refresh_cycles`` cycles (so a lost frame heals within that time);
* a TPDO with transmission type N arrives every N-th SYNC.  The drive sends it in a phase
  of its own, so the driver locks onto the SYNC count of its last arrival and waits for it
  only in the cycles it is due (:mod:`hobsync.drivers.cia402.rx`).  ``Actuals`` values the
  TPDO carries keep their last received value in between; ``Actuals.age_cycles`` is the
  age of the every-SYNC TPDOs (statusword and position are always in one: the profile
  loader insists).

Units and signs: positions in encoder counts, velocities in counts/s, both as the drive
reports them.  ``Actuals.position_counts`` is the raw INT32 0x6064: it wraps from
2**31 - 1 to -2**31; unwrapping (shortest difference) belongs to the controller.

Monitoring (:mod:`hobsync.drivers.cia402.monitor`), all surfaced as events and typed errors,
never swallowed:

* EMCY -> :func:`hobsync.drivers.cia402.emcy.classify`; fault codes fault the axis
  (DriveFault); a malformed EMCY, heartbeat, SDO answer or TPDO (dropped by the bus's
  screen, :mod:`hobsync.drivers.cia402.screen`) and a foreign frame on one of the bus's
  COB-IDs are PROTOCOL events (an alarm, not a fault: the drive can still be commanded);
* master-side heartbeat consumer (canopen has none): silence longer than
  ``master_consumer_ms`` -> HEARTBEAT_LOST + DriveTimeout; a boot-up or an NMT state other
  than OPERATIONAL -> DriveFault.  A node that **rebooted** (boot-up message) has lost its
  PDO mapping and options: the driver sends it no RPDO any more, :meth:`reset_fault`
  refuses it (as it does a node that is not OPERATIONAL), and only a new
  :meth:`Cia402Drive.configure` (allowed in FAULT for such a node; it stays in FAULT) and
  then ``reset_fault()`` bring it back;
* TPDO age: ``Actuals.age_cycles``; beyond ``tpdo_stale_cycles`` -> STALE_DATA +
  DriveTimeout.  A TPDO with transmission type N is aged in units of its own period: stale
  when older than ``tpdo_stale_cycles`` x N cycles;
* bus errors (:mod:`hobsync.drivers.cia402.bus`) fault every drive on the bus;
* an exception inside any receive callback (canopen would only log it) is stored and
  re-raised from the next ``read()``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import can
import canopen

from hobsync.controller.errors import BusError, DriveConfigError, DriveError, DriveFault, DriveTimeout
from hobsync.drivers.base import (
    Actuals,
    Capabilities,
    Drive,
    DriveEvent,
    DriveSpec,
    EventKind,
    Lifecycle,
    Mode,
    Setpoint,
)

from . import objects as o
from . import sm
from .bus import Cia402Bus
from .busspec import node_id_problem
from .emcy import describe
from .monitor import Monitors
from .profile import Cia402Profile, load_drive_profile, mapped_modes, unsupported_reason
from .rx import Receiver, Snapshot
from .setup import NodeSetup, check_cycle, load_eds, setup_writes
from .tx import RpdoSender

TIMEOUT_FAULT_RESET_CYCLES = 20  #: cycles a fault reset may take before it counts as refused

#: Profile fields a DriveSpec may override through ``options`` (e.g. looser test timeouts).
OVERRIDABLE = (
    "drive_producer_ms",
    "drive_consumer_ms",
    "master_producer_ms",
    "master_consumer_ms",
    "tpdo_stale_cycles",
    "enable_timeout_s",
    "boot_timeout_s",
    "abort_connection_option",
    "quick_stop_option",
    "fault_reaction_option",
    "following_error_window_counts",
    "quick_stop_deceleration_counts_per_s2",
)


class Cia402Drive(Drive):
    """One CiA 402 axis on a :class:`Cia402Bus`.  See the module docstring."""

    driver_name = "cia402"

    def __init__(self, spec: DriveSpec, bus: Cia402Bus):
        super().__init__(spec.axis)
        problem = node_id_problem(spec.address)
        if problem is not None:
            raise DriveConfigError(problem, axis=spec.axis)
        self.spec = spec
        self.bus = bus
        self.node_id: int = spec.address
        self.cycle_s = spec.cycle_s
        self.profile = _apply_options(load_drive_profile(spec.profile_path), spec)
        self._interp, self._cycle_us = check_cycle(self.cycle_s, self.profile, self.axis)
        self.node = canopen.RemoteNode(self.node_id, load_eds(self.profile, self.node_id, self.axis))
        self.configured = False
        self._capabilities = Capabilities(
            modes=mapped_modes(self.profile),
            min_cycle_s=self.profile.min_cycle_s,
            velocity_feedforward=o.VELOCITY_OFFSET in self.profile.mapped("rpdo"),
            position_bits=self.profile.position_bits,
            stop_ramp=o.QUICK_STOP_DECELERATION in self.profile.mapped("rpdo"),
            report_cycles=max((p.transmission for p in self.profile.tpdos), default=1),
        )
        self._mode_display_mapped = o.MODES_OF_OPERATION_DISPLAY in self.profile.mapped("tpdo")
        self._mode_shown: int | None = None  #: 0x6061 as of the last begin_cycle
        self._rx = Receiver(bus, self.node_id)  #: receive-thread state (guarded by bus.cond)
        # cycle-thread state
        self._tx = RpdoSender()
        #: 0x6085 sent in the RPDO, counts/s^2 (the drive's own until a setpoint sets it)
        self._stop_decel = 0
        self._callbacks_added = False
        self._cia_state = sm.State.UNKNOWN
        self._wanted = sm.State.READY_TO_SWITCH_ON
        self._cw = o.CW_DISABLE_VOLTAGE
        self._mode: Mode | None = None
        self._quick_stop = False
        self._reset_cycles: int | None = None
        self._activate_cycles: int | None = None
        self._was_enabled = False
        self._sp: Setpoint | None = None
        self._target_counts = 0
        self._monitors = Monitors(self)
        self._error_code_slow = any(
            obj.index == o.ERROR_CODE for p in self.profile.tpdos if p.transmission > 1 for obj in p.objects
        )
        self._actuals: Actuals | None = None
        bus.register(self)

    # -- Drive interface ---------------------------------------------------------------
    @property
    def capabilities(self) -> Capabilities:
        return self._capabilities

    @property
    def is_enabled(self) -> bool:
        return (
            self.state is Lifecycle.ACTIVE
            and self._cia_state is sm.State.OPERATION_ENABLED
            and not self._quick_stop
            and self._mode_confirmed()
        )

    @property
    def cia402_state(self) -> sm.State:
        """The power state from the last statusword."""
        return self._cia_state

    @property
    def homing_attained(self) -> bool:
        """Homing mode: statusword bits 12 (attained) and 10 (target reached) both set."""
        sw = self._actuals.status_bits if self._actuals else 0
        return self._mode is Mode.HOMING and bool(sw & o.SW_MODE_BIT12) and bool(sw & o.SW_TARGET_REACHED)

    def activate(self, mode: Mode) -> None:
        """As :meth:`Drive.activate`; a mode the profile's mapping cannot drive is refused
        with a :class:`DriveError` naming the object that would have to be mapped."""
        self._require(Lifecycle.INACTIVE)
        if mode not in self.capabilities.modes:
            raise DriveError(
                f"mode {mode.name} not supported by {self.driver_name} with profile {self.profile.path}: "
                + unsupported_reason(self.profile, mode),
                axis=self.axis,
            )
        super().activate(mode)

    def configure(self) -> None:
        """As :meth:`Drive.configure`; also allowed in FAULT for a node that rebooted or left
        NMT OPERATIONAL since its last configuration (:meth:`reset_fault` refuses those):
        the node is set up again and stays in FAULT until ``reset_fault()``."""
        if self.state is Lifecycle.FAULT and self._monitors.not_resettable() is not None:
            self.configured = False
            self._on_configure()
            return
        super().configure()

    def reset_fault(self) -> None:
        """As :meth:`Drive.reset_fault`; refused with a :class:`DriveError` for a node that
        rebooted since ``configure()`` or is not NMT OPERATIONAL (its configuration or its
        PDOs are gone: ``configure()`` it again first)."""
        why = self._monitors.not_resettable() if self.state is Lifecycle.FAULT else None
        if why is not None:
            raise DriveError(f"fault reset refused: {why}", axis=self.axis)
        super().reset_fault()

    def read(self) -> Actuals:
        self.raise_pending()
        if self._actuals is None:
            raise DriveError("no actuals yet: configure() first", axis=self.axis)
        return self._actuals

    def _write(self, setpoint: Setpoint) -> None:
        if self._mode is Mode.CSP and setpoint.position_counts is None and not setpoint.quick_stop:
            raise DriveError("CSP needs Setpoint.position_counts", axis=self.axis)
        for name, v in (
            ("position_counts", setpoint.position_counts),
            ("velocity", setpoint.velocity_counts_per_s),
        ):
            if v is not None and not o.INT32_MIN <= v <= o.INT32_MAX:
                raise DriveError(f"setpoint {name} {v} does not fit INT32", axis=self.axis)
        self._sp = setpoint
        if setpoint.stop_decel_counts_per_s2 is not None:
            self._stop_decel = min(max(int(setpoint.stop_decel_counts_per_s2), 0), o.UINT32_MAX)
        if setpoint.quick_stop and not self._quick_stop:
            self._quick_stop = True
            if self.state is Lifecycle.ACTIVE:  # out in this cycle's RPDO (_coasting_target)
                self._cw = self._next_controlword(self._cia_state)

    # -- lifecycle hooks -----------------------------------------------------------------
    def _on_configure(self) -> None:
        if not self.bus.is_open:
            raise BusError(f"bus {self.bus.spec!r} is not open", axis=self.axis)
        if self.bus.lockstep:
            raise DriveError(
                f"configure() needs blocking SDO and so the receive thread: bus {self.bus.spec!r} is in "
                "lockstep (leave_lockstep() first)",
                axis=self.axis,
            )
        p = self.profile
        sdo = NodeSetup(self.node, self.axis, self.bus.spec)
        device_type = sdo.read(o.DEVICE_TYPE, 0, "0x1000 device type", boot_check=True)
        if device_type & o.DEVICE_PROFILE_MASK != o.DEVICE_PROFILE_DRIVE:
            raise DriveConfigError(
                f"node {self.node_id} is not a CiA 402 drive (0x1000 device type 0x{device_type:08X})",
                axis=self.axis,
            )
        self._add_callbacks()
        self.node.nmt.state = "PRE-OPERATIONAL"
        first_mode = Mode.CSP if Mode.CSP in p.modes else sorted(p.modes, key=lambda m: m.value)[0]
        for idx, sub, v, what in setup_writes(p, self._cycle_us, self._interp, first_mode):
            sdo.write_verify(idx, sub, v, what)
        sdo.check_supported_modes(p)
        self._stop_decel = sdo.setup_stop_decel(p)
        sdo.map_pdos(p)
        self._tx.set_maps(p.rpdos, [self.node.rpdo.map[spec.number] for spec in p.rpdos])
        self._rx.set_tpdos(p, [self.node.tpdo.map[spec.number] for spec in p.tpdos])
        consumer = (self.bus.master_node_id << 16) | p.drive_consumer_ms
        sdo.write_verify(o.CONSUMER_HEARTBEAT, 1, consumer, "consumer heartbeat time (master id << 16 | ms)")
        self._rx.expect_heartbeat()
        sdo.write_verify(o.PRODUCER_HEARTBEAT, 0, p.drive_producer_ms, "producer heartbeat time [ms]")
        sw = sdo.read(o.STATUSWORD, 0, "0x6041 statusword")
        pos = sdo.read(o.POSITION_ACTUAL, 0, "0x6064 position actual")
        self._target_counts = pos
        self._cia_state = sm.decode_state(sw)
        self._actuals = Actuals(pos, 0, self._cia_state.value, 0, 0, 0, None, sw)
        self._mode = first_mode
        self.node.nmt.state = "OPERATIONAL"
        self._rx.start()
        self._rx.await_operational(p.boot_timeout_s, p.drive_producer_ms, self.axis)
        self._monitors.configured()
        self.configured = True

    def _on_activate(self, mode: Mode) -> None:
        self._mode = mode
        self._quick_stop = False
        self._was_enabled = False
        self._activate_cycles = 0
        self._sp = None
        self._wanted = sm.State.OPERATION_ENABLED
        if self._actuals is not None:
            self._target_counts = self._actuals.position_counts

    def _on_deactivate(self) -> None:
        self._wanted = sm.State.READY_TO_SWITCH_ON
        self._quick_stop = False
        self._activate_cycles = None
        self._was_enabled = False
        self._sp = None

    def _on_reset_fault(self) -> None:
        self._reset_cycles = 0
        self._wanted = sm.State.READY_TO_SWITCH_ON
        self._quick_stop = False
        self._activate_cycles = None
        self._was_enabled = False
        self._monitors.reset()
        self._rx.reset_fault()

    def _on_shutdown(self) -> None:
        """NMT PRE-OPERATIONAL (one frame, non-blocking): the drive stops processing PDOs
        and applies its own reaction; the master heartbeat stops with the bus."""
        was = self.configured
        self.configured = False
        if was and self.bus.is_open:
            try:
                self.node.nmt.state = "PRE-OPERATIONAL"
            except (can.CanError, OSError) as exc:
                raise BusError(
                    f"NMT PRE-OPERATIONAL to node {self.node_id} failed: {exc}", axis=self.axis
                ) from exc

    # -- configuration helpers ---------------------------------------------------------
    def _add_callbacks(self) -> None:
        if self._callbacks_added:
            return
        self._callbacks_added = True
        for p in self.profile.tpdos:
            self.node.tpdo.map[p.number].add_callback(self._guard(self._rx.on_tpdo))
        self.node.emcy.add_callback(self._guard(self._rx.on_emcy))
        self.bus.network.subscribe(o.COB_HEARTBEAT + self.node_id, self._guard(self._rx.on_heartbeat))

    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        return guarded(fn, self.store_error, self.axis)

    # -- called by the bus ----------------------------------------------------------------
    def fresh_locked(self) -> bool:
        """(bus.cond held) True when nothing is awaited from this drive for the last SYNC."""
        if not self.configured:
            return True
        gone = self.state in (Lifecycle.FAULT, Lifecycle.FINALIZED) and self._monitors.comm_lost
        return self._rx.fresh_locked(gone)

    def now_s(self) -> float:
        """The bus's clock (monotonic, or the engine's in lockstep), s."""
        return self.bus.now_s()

    def restart_heartbeat_clock(self, now: float) -> None:
        """(bus.cond held) The bus changed its clock: heartbeat ages restart at ``now``."""
        self._rx.restart_heartbeat_clock(now)

    def on_bus_event(self, text: str, fatal: bool, cause: BaseException | None, cycle: int) -> None:
        if not self.configured:
            return
        if fatal:
            err = BusError(text, axis=self.axis)
            if cause is not None:
                err.__cause__ = cause
            self.emit(DriveEvent(EventKind.BUS, self.axis, text, None, cycle, err))
            self.enter_fault(err, cycle)
        else:
            self.emit(DriveEvent(EventKind.BUS, self.axis, text, None, cycle))

    def on_protocol(self, text: str, cycle: int) -> None:
        """A protocol problem of the bus (a foreign frame on one of its COB-IDs): a
        PROTOCOL event, never a fault."""
        if self.configured:
            self.emit(
                DriveEvent(EventKind.PROTOCOL, self.axis, text, None, cycle, DriveError(text, axis=self.axis))
            )

    def note_protocol_locked(self, key: str, text: str) -> None:
        """(bus.cond held, receive thread) A malformed frame of this drive, for the next cycle."""
        self._rx.note_protocol_locked(key, text)

    def note_nmt_locked(self, text: str) -> None:
        """(bus.cond held, receive thread) A foreign NMT command addressed to this node."""
        self._rx.note_nmt_locked(text)

    def cycle_update(self, cycle: int) -> None:
        """One cycle's monitors, state machine and actuals, from what arrived."""
        if not self.configured:
            return
        snap = self._rx.snapshot()
        self._mode_shown = snap.values.get(o.MODES_OF_OPERATION_DISPLAY)
        self._monitors.run(snap, self._rx.slow, cycle)
        self._update_actuals(snap, cycle)

    def _update_actuals(self, snap: Snapshot, cycle: int) -> None:
        rx, prev = snap.values, self._actuals
        sw = rx.get(o.STATUSWORD, prev.status_bits if prev else 0)
        state = sm.decode_state(sw)
        if state is not self._cia_state:
            self.emit(
                DriveEvent(EventKind.STATE, self.axis, f"CiA 402 {self._cia_state.value} -> {state.value}")
            )
            self._cia_state = state
        error_code = rx.get(o.ERROR_CODE, 0)
        if (
            not error_code
            and self._error_code_slow
            and state in (sm.State.FAULT, sm.State.FAULT_REACTION_ACTIVE)
        ):
            error_code = self._monitors.emcy_fault_code  # 0x603F's slower TPDO has not caught up yet
        self._supervise_state(state, error_code, cycle)
        pos = rx.get(o.POSITION_ACTUAL, prev.position_counts if prev else 0)
        self._actuals = Actuals(
            position_counts=pos,
            velocity_counts_per_s=rx.get(o.VELOCITY_ACTUAL, 0),
            state=state.value,
            error_code=error_code,
            cycle=cycle,
            age_cycles=snap.age,
            following_error_counts=rx.get(o.FOLLOWING_ERROR_ACTUAL),
            status_bits=sw,
            digital_inputs=rx.get(o.DIGITAL_INPUTS),
        )
        if not self.is_enabled and not (self.state is Lifecycle.ACTIVE and self._was_enabled):
            self._target_counts = pos  # until enabled, CSP targets follow the actual position
        self._cw = self._next_controlword(state)

    def _supervise_state(self, state: sm.State, error_code: int, cycle: int) -> None:
        lifecycle = self.state
        faulted = state in (sm.State.FAULT, sm.State.FAULT_REACTION_ACTIVE)
        if self._reset_cycles is not None:
            if not faulted:
                self._reset_cycles = None
            else:
                self._reset_cycles += 1
                if self._reset_cycles > TIMEOUT_FAULT_RESET_CYCLES:
                    self._reset_cycles = None
                    self.enter_fault(
                        DriveFault(
                            f"fault reset refused: drive still in {state.value}: {describe(error_code)}",
                            axis=self.axis,
                            code=error_code or None,
                        ),
                        cycle,
                    )
                return
        if faulted and lifecycle is not Lifecycle.FAULT:
            self.enter_fault(
                DriveFault(
                    f"drive reports {state.value}: {describe(error_code)}",
                    axis=self.axis,
                    code=error_code or None,
                ),
                cycle,
            )
            return
        if lifecycle is not Lifecycle.ACTIVE:
            return
        enabled = state is sm.State.OPERATION_ENABLED and self._mode_confirmed()
        if enabled:
            self._was_enabled = True
        elif self._was_enabled and not self._quick_stop:
            self.enter_fault(
                DriveFault(
                    f"drive left OPERATION ENABLED without a command: now {state.value}", axis=self.axis
                ),
                cycle,
            )
        elif self._activate_cycles is not None and not self._was_enabled:
            self._activate_cycles += 1
            if self._activate_cycles * self.cycle_s > self.profile.enable_timeout_s:
                self._activate_cycles = None
                self.enter_fault(
                    DriveTimeout(
                        f"not OPERATION ENABLED in mode {self._mode.name if self._mode else '?'} within "
                        f"{self.profile.enable_timeout_s} s (state {state.value})",
                        axis=self.axis,
                    ),
                    cycle,
                )

    def _mode_confirmed(self) -> bool:
        """The drive shows the commanded mode (0x6061, as of the last begin_cycle), or 0x6061
        is not mapped."""
        mode = self._mode
        if mode is None or not self._mode_display_mapped:
            return True
        return self._mode_shown == mode.value

    def _next_controlword(self, state: sm.State) -> int:
        lifecycle = self.state
        if lifecycle is Lifecycle.ACTIVE:
            wanted = sm.State.QUICK_STOP_ACTIVE if self._quick_stop else sm.State.OPERATION_ENABLED
        elif lifecycle is Lifecycle.FAULT:
            wanted = sm.State.QUICK_STOP_ACTIVE  # stop on the drive's own quick-stop ramp
        else:
            wanted = self._wanted
        cw = sm.master_controlword(
            state, wanted, reset_fault=self._reset_cycles is not None, last_cw=self._cw
        )
        if (
            lifecycle is Lifecycle.ACTIVE
            and self._mode is Mode.HOMING
            and state is sm.State.OPERATION_ENABLED
            and self._mode_confirmed()
        ):
            cw |= o.CW_HOMING_START  # rising edge once enabled in homing mode starts homing
        return cw

    def transmit_rpdos(self) -> None:
        """Encode and send this drive's RPDOs (called by the bus before its SYNC; rates:
        :mod:`hobsync.drivers.cia402.tx`).  Nothing goes to a node that rebooted since
        configure(): its mapping is no longer ours."""
        if not self.configured or self.state is Lifecycle.FINALIZED or self._monitors.rebooted:
            return
        mode = self._mode
        sp = self._sp
        active = self.state is Lifecycle.ACTIVE and not self._quick_stop
        velocity = 0
        if active and sp is not None:
            if sp.position_counts is not None:
                self._target_counts = sp.position_counts
            velocity = sp.velocity_counts_per_s
        elif self._quick_stop and self._cia_state is sm.State.OPERATION_ENABLED and self._actuals:
            self._target_counts, velocity = _coasting_target(self._actuals, self.cycle_s)
            active = True
        values = {
            o.CONTROLWORD: self._cw,
            o.MODES_OF_OPERATION: mode.value if mode else 0,
            o.TARGET_POSITION: self._target_counts,
            o.VELOCITY_OFFSET: velocity if active and mode is Mode.CSP else 0,
            o.TARGET_VELOCITY: velocity if active and mode in (Mode.CSV, Mode.PROFILE_VELOCITY) else 0,
            o.QUICK_STOP_DECELERATION: self._stop_decel,
        }
        self._tx.transmit(values, self.bus.sync_seq)


def _coasting_target(act: Actuals, cycle_s: float) -> tuple[int, int]:
    """The CSP target and velocity offset of a quick stop's RPDOs until the drive shows
    QUICK STOP ACTIVE: where the drive goes anyway (its actual one period on), so that
    nothing brakes it before its own ramp (0x6085).  The quick stop's controlword goes out
    in the RPDO of the cycle it is asked in; a stale target in that RPDO (or one cycle
    earlier, behind a controlword still saying "enabled") made the drive brake in one or
    two cycles and broke the ratio of an emergency stop: 10.9 mm at the pitch circle."""
    ahead = act.position_counts + round(act.velocity_counts_per_s * cycle_s)
    return (ahead - o.INT32_MIN) % 2**32 + o.INT32_MIN, act.velocity_counts_per_s


def guarded(fn: Callable[..., None], store: Callable[[DriveError], None], axis: str) -> Callable[..., None]:
    """``fn`` for a receive callback: an exception is given to ``store`` (and so re-raised
    from read()), never lost in the receive thread."""

    def wrapped(*args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # stored and re-raised from read(), not swallowed
            err = DriveError(f"receive callback {fn.__name__} failed: {exc!r}", axis=axis)
            err.__cause__ = exc
            store(err)

    wrapped.__name__ = f"guarded_{fn.__name__}"
    return wrapped


def _apply_options(profile: Cia402Profile, spec: DriveSpec) -> Cia402Profile:
    changes: dict[str, Any] = {}
    for key, value in spec.options.items():
        if key not in OVERRIDABLE:
            raise DriveConfigError(
                f"unknown drive option {key!r} (known: {', '.join(OVERRIDABLE)})", axis=spec.axis
            )
        current = getattr(profile, key)
        if type(value) is not type(current) and not (isinstance(current, float) and isinstance(value, int)):
            raise DriveConfigError(f"drive option {key!r} must be a {type(current).__name__}", axis=spec.axis)
        changes[key] = value
    return dataclasses.replace(profile, **changes) if changes else profile
