"""The CiA 402 application of a simulated drive: power state machine, modes, targets,
faults and the objects read from the drive model.

:class:`Cia402Device` is one half of :class:`~hobsync.simulators.cia402_node.SimNode`
(the other half is its CANopen communication; fault injection is
:class:`~hobsync.simulators.cia402_faults.FaultInjection`): it turns controlwords into
CiA 402 transitions (:func:`hobsync.drivers.cia402.sm.device_step`), applies 0x605A's
quick-stop reaction and 0x605E's fault reaction on the
:class:`~hobsync.simulators.drive_model.DriveModel`, sends an EMCY on every fault, and
builds the statusword.  It holds no communication state of its own: the node sets up the
fields it declares.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hobsync.drivers.base import Mode
from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402 import sm

from .drive_model import DriveModel
from .probe_gear import PrecutGear

SState = sm.State

#: 0x6060 mode code -> drive-model mode
MODE_NAMES = {
    Mode.CSP.value: "csp",
    Mode.CSV.value: "csv",
    Mode.PROFILE_VELOCITY.value: "pv",
    Mode.HOMING.value: "homing",
}
#: 0x6502 bit of each mode code
MODE_SUPPORT_BIT = {mode.value: bit for mode, bit in o.MODE_SUPPORT_BIT.items()}
#: the CiA 402 transition taken automatically when a quick stop ends (0x605A 0..4)
TRANSITION_QUICK_STOP_DONE = 12


class Cia402Device:
    """The CiA 402 application half of a simulated node.  See the module docstring."""

    # set up by SimNode.__init__
    model: DriveModel
    local: Any  #: the node's canopen LocalNode (EMCY producer)
    state: SState
    transitions: list[int]  #: CiA 402 transition numbers taken, in order
    emcy_sent: list[int]  #: EMCY codes sent, in order
    mode_code: int
    cw: int
    silent: bool
    supported_modes: set[int]
    _last_cw: int
    _targets: dict[int, int]
    _qs_option: int
    _fault_latched: int
    _persistent_fault: bool
    _no_rpdo_syncs: int
    _stop_decel: int  #: 0x6085 latched, counts/s^2
    _app_reset_pending: bool
    #: a pre-cut gear in front of a probe on a digital input (0x60FD); None: inputs all 0
    precut_gear: PrecutGear | None

    if TYPE_CHECKING:  # provided by SimNode

        def _set_stop_decel(self, counts_per_s2: int) -> None: ...
        def _apply_stop_decel(self) -> None: ...
        def _reset_application(self) -> None: ...

    # -- objects the model provides ------------------------------------------------------
    def _live_value(self, index: int) -> int | None:
        m = self.model
        if index == o.STATUSWORD:
            return self.statusword()
        if index == o.MODES_OF_OPERATION_DISPLAY:
            return self.mode_code if self.mode_code in self.supported_modes else 0
        if index == o.POSITION_ACTUAL:
            return m.position_counts
        if index == o.VELOCITY_ACTUAL:
            return m.velocity_counts_per_s
        if index == o.ERROR_CODE:
            return self.error_code()
        if index == o.FOLLOWING_ERROR_ACTUAL:
            return m.following_error_counts
        if index == o.POSITION_DEMAND:
            return m.position_demand_counts
        if index == o.ERROR_REGISTER:
            return self.error_register()
        if index == o.QUICK_STOP_DECELERATION:
            return self._stop_decel
        if index == o.DIGITAL_INPUTS:
            return self.digital_inputs()
        return None

    def digital_inputs(self) -> int:
        """0x60FD: the probe of :attr:`precut_gear` from the rotor's power-on-frame position."""
        gear, m = self.precut_gear, self.model
        return 0 if gear is None else gear.inputs(m.position_exact_counts - m.frame_shift_counts)

    def error_code(self) -> int:
        return self.model.fault_code or self._fault_latched

    def error_register(self) -> int:
        return o.ERR_REG_GENERIC if self.error_code() else 0

    def statusword(self) -> int:
        sw = sm.STATE_STATUSWORD[self.state] | o.SW_REMOTE
        m = self.model
        if m.target_reached:
            sw |= o.SW_TARGET_REACHED
        mode = MODE_NAMES.get(self.mode_code)
        if self.state is SState.OPERATION_ENABLED:
            if mode in ("csp", "csv"):
                sw |= o.SW_MODE_BIT12  # drive follows the command value
            elif mode == "homing" and m.homing_attained:
                sw |= o.SW_MODE_BIT12
            elif mode == "pv" and m.at_standstill:
                sw |= o.SW_MODE_BIT12  # speed = 0
        if mode == "csp" and m.fault_code == o.EMCY_FOLLOWING_ERROR:
            sw |= o.SW_MODE_BIT13
        return sw

    # -- commands ------------------------------------------------------------------------
    def _apply_values(self, values: dict[int, int]) -> None:
        """Values received by RPDO: controlword, mode and targets."""
        for index, value in values.items():
            if index == o.CONTROLWORD:
                self.cw = value
            elif index == o.MODES_OF_OPERATION:
                if value in self.supported_modes:
                    self._set_mode(value)
            elif index in self._targets:
                self._targets[index] = value
            elif index == o.QUICK_STOP_DECELERATION:
                self._set_stop_decel(value)
        if o.CONTROLWORD in values:
            self._apply_controlword()

    def _apply_controlword(self) -> None:
        cw, last = self.cw, self._last_cw
        self._last_cw = cw
        qs_option = self._qs_option
        steps = sm.device_step(
            self.state, cw, last, quick_stop_option=qs_option, fault_active=self._persistent_fault
        )
        for new_state, number in steps:
            self._set_state(new_state, number)
        if (
            self.state is SState.OPERATION_ENABLED
            and MODE_NAMES.get(self.mode_code) == "homing"
            and cw & o.CW_HOMING_START
            and not last & o.CW_HOMING_START
        ):
            self.model.start_homing()

    def _set_mode(self, code: int) -> None:
        if code == self.mode_code:
            return
        self.mode_code = code
        if self.state is SState.OPERATION_ENABLED:
            self.model.set_mode(MODE_NAMES.get(code, "off"))

    def _step(self, period_s: float, own_clock: bool = False) -> None:
        """One SYNC period: targets to the model, state reactions, model step, faults.
        ``own_clock``: no new target for this period (no SYNC, or a SYNC without a new
        target): CSP goes on at its velocity offset, CSV / PV keep their target velocity."""
        m = self.model
        if self.state is SState.OPERATION_ENABLED:
            mode = MODE_NAMES.get(self.mode_code)
            if mode == "csp":
                if own_clock:
                    m.extrapolate_csp_target(period_s)
                else:
                    m.set_csp_target(self._targets[o.TARGET_POSITION], self._targets[o.VELOCITY_OFFSET])
            elif mode == "csv":
                m.set_csv_target(self._targets[o.TARGET_VELOCITY])
            elif mode == "pv":
                m.set_pv_target(self._targets[o.TARGET_VELOCITY])
        m.step(period_s)
        if m.fault_code and self.state not in (SState.FAULT_REACTION_ACTIVE, SState.FAULT):
            self._enter_fault_reaction(m.fault_code)
        stays = sm.quick_stop_stays_active(self._qs_option)
        if self.state is SState.QUICK_STOP_ACTIVE and m.target_reached and not stays:
            self._set_state(SState.SWITCH_ON_DISABLED, TRANSITION_QUICK_STOP_DONE)
        if self.state is SState.FAULT_REACTION_ACTIVE and not m.fault_reaction_active:
            self._set_state(SState.FAULT, 14)
        self._apply_stop_decel()
        if self._app_reset_pending and (
            not m.power_stage_on or (self.state is SState.QUICK_STOP_ACTIVE and m.target_reached)
        ):
            self._reset_application()

    # -- state machine -------------------------------------------------------------------
    def _set_state(self, state: SState, transition: int) -> None:
        m = self.model
        old = self.state
        self.state = state
        self.transitions.append(transition)
        if state is SState.OPERATION_ENABLED:
            m.set_mode(MODE_NAMES.get(self.mode_code, "off"))
            m.set_enabled(True)
            self._no_rpdo_syncs = 0
        elif state is SState.QUICK_STOP_ACTIVE:
            if self._qs_option == 0:
                m.set_enabled(False)
                self.state = SState.SWITCH_ON_DISABLED
                self.transitions.append(TRANSITION_QUICK_STOP_DONE)
            else:
                m.quick_stop()
        elif state is SState.FAULT_REACTION_ACTIVE:
            pass  # the model runs its own fault reaction (0x605E -> ramp or coast)
        elif state is SState.SWITCH_ON_DISABLED and old is SState.FAULT:
            m.clear_fault()
            self._fault_latched = 0
            self.local.emcy.reset(o.EMCY_NO_ERROR)
            self.emcy_sent.append(o.EMCY_NO_ERROR)
        else:
            m.set_enabled(False)

    def _raise_fault(self, code: int, persistent: bool = False) -> None:
        """A fault detected by the drive itself (not the model's physics)."""
        self._persistent_fault = self._persistent_fault or persistent
        if self.state in (SState.FAULT, SState.FAULT_REACTION_ACTIVE):
            return
        self._fault_latched = code
        self.model.inject_fault(code)
        self._enter_fault_reaction(code)

    def _enter_fault_reaction(self, code: int) -> None:
        self._set_state(SState.FAULT_REACTION_ACTIVE, 13)
        communication = code & o.EMCY_CLASS_MASK in (o.EMCY_CLASS_COMMUNICATION, o.EMCY_CLASS_PROTOCOL)
        reg = o.ERR_REG_COMMUNICATION if communication or code == o.EMCY_HEARTBEAT else o.ERR_REG_GENERIC
        self._emcy(code, reg)
        if not self.model.fault_reaction_active:
            self._set_state(SState.FAULT, 14)

    def _emcy(self, code: int, register: int) -> None:
        self.emcy_sent.append(code)
        if not self.silent and self.local.nmt.state != "STOPPED":  # CiA 301: no EMCY in STOPPED
            self.local.emcy.send(code, register)
