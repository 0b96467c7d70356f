"""The CiA 402 power state machine as data.  Pure: no protocol library, no clock.

Both sides use these tables:

* the **master** (:mod:`hobsync.drivers.cia402.drive`) decodes the statusword every cycle and picks
  the next controlword towards a target state with :func:`master_controlword`: one table
  lookup per cycle, never a blocking wait;
* the **drive simulator** (:mod:`hobsync.simulators.cia402`) applies a received controlword
  with :func:`device_step`.

State diagram (CiA 402 / IEC 61800-7-201, transition numbers in brackets)::

    START -(0)-> NOT READY TO SWITCH ON -(1)-> SWITCH ON DISABLED
    SWITCH ON DISABLED -(2 shutdown)-> READY TO SWITCH ON -(3 switch on)-> SWITCHED ON
    SWITCHED ON -(4 enable operation)-> OPERATION ENABLED
    OPERATION ENABLED -(5 disable operation)-> SWITCHED ON -(6 shutdown)-> READY TO SWITCH ON
    READY TO SWITCH ON -(7 disable voltage | quick stop)-> SWITCH ON DISABLED
    OPERATION ENABLED -(8 shutdown)-> READY TO SWITCH ON
    OPERATION ENABLED -(9 disable voltage)-> SWITCH ON DISABLED
    SWITCHED ON -(10 disable voltage | quick stop)-> SWITCH ON DISABLED
    OPERATION ENABLED -(11 quick stop)-> QUICK STOP ACTIVE
    QUICK STOP ACTIVE -(12 disable voltage, or automatic after the stop for 0x605A 0..4)-> SWITCH ON DISABLED
    any -(13 fault)-> FAULT REACTION ACTIVE -(14 automatic)-> FAULT
    FAULT -(15 fault reset: rising edge of bit 7)-> SWITCH ON DISABLED
    QUICK STOP ACTIVE -(16 enable operation, only for 0x605A 5..8)-> OPERATION ENABLED
"""

from __future__ import annotations

import enum

from . import objects as o
from .objects import (
    CW_BIT_ENABLE_VOLTAGE,
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
)


class State(enum.Enum):
    """CiA 402 power states; the value is the name canopen's BaseNode402 uses."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"
    UNKNOWN = "UNKNOWN"


S = State

#: the statusword bits that show the power state (CiA 402 table 30); ``_QS`` adds bit 5
_STATE_BITS = (
    o.SW_READY_TO_SWITCH_ON | o.SW_SWITCHED_ON | o.SW_OPERATION_ENABLED | o.SW_FAULT | o.SW_SWITCH_ON_DISABLED
)
_STATE_BITS_QS = _STATE_BITS | o.SW_QUICK_STOP
_READY = o.SW_READY_TO_SWITCH_ON
_ON = _READY | o.SW_SWITCHED_ON
_ENABLED = _ON | o.SW_OPERATION_ENABLED

#: Statusword 0x6041 (mask, value) -> state, CiA 402 table 30.
STATUS_PATTERNS: tuple[tuple[int, int, State], ...] = (
    (_STATE_BITS, 0, S.NOT_READY_TO_SWITCH_ON),
    (_STATE_BITS, o.SW_SWITCH_ON_DISABLED, S.SWITCH_ON_DISABLED),
    (_STATE_BITS_QS, _READY | o.SW_QUICK_STOP, S.READY_TO_SWITCH_ON),
    (_STATE_BITS_QS, _ON | o.SW_QUICK_STOP, S.SWITCHED_ON),
    (_STATE_BITS_QS, _ENABLED | o.SW_QUICK_STOP, S.OPERATION_ENABLED),
    (_STATE_BITS_QS, _ENABLED, S.QUICK_STOP_ACTIVE),
    (_STATE_BITS, _ENABLED | o.SW_FAULT, S.FAULT_REACTION_ACTIVE),
    (_STATE_BITS, o.SW_FAULT, S.FAULT),
)

#: Statusword a device reports in each state (bit 4 "voltage enabled" while the DC link
#: is applied, bit 5 "quick stop" is 1 when quick stop is NOT active, bit 9 "remote").
STATE_STATUSWORD: dict[State, int] = {
    S.NOT_READY_TO_SWITCH_ON: 0,
    S.SWITCH_ON_DISABLED: o.SW_SWITCH_ON_DISABLED,
    S.READY_TO_SWITCH_ON: _READY | o.SW_VOLTAGE_ENABLED | o.SW_QUICK_STOP,
    S.SWITCHED_ON: _ON | o.SW_VOLTAGE_ENABLED | o.SW_QUICK_STOP,
    S.OPERATION_ENABLED: _ENABLED | o.SW_VOLTAGE_ENABLED | o.SW_QUICK_STOP,
    S.QUICK_STOP_ACTIVE: _ENABLED | o.SW_VOLTAGE_ENABLED,
    S.FAULT_REACTION_ACTIVE: _ENABLED | o.SW_VOLTAGE_ENABLED | o.SW_FAULT,
    S.FAULT: o.SW_FAULT,
}


def decode_state(statusword: int) -> State:
    """The power state shown by ``statusword`` (0x6041); ``UNKNOWN`` for a reserved pattern."""
    for mask, value, state in STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    return S.UNKNOWN


# -- master side ---------------------------------------------------------------------

#: (present state, wanted state) -> the controlword to send this cycle.  Paths always
#: climb SWITCH ON DISABLED -> READY -> SWITCHED ON -> ENABLED; QUICK STOP ACTIVE is left
#: through transition 12 (works for every 0x605A option), FAULT only by fault reset.
#: States missing for a target (NOT READY, FAULT REACTION ACTIVE) are waited out with 0.
MASTER_PATH: dict[tuple[State, State], int] = {
    (S.SWITCH_ON_DISABLED, S.OPERATION_ENABLED): CW_SHUTDOWN,  # 2
    (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED): CW_SWITCH_ON,  # 3
    (S.SWITCHED_ON, S.OPERATION_ENABLED): CW_ENABLE_OPERATION,  # 4
    (S.OPERATION_ENABLED, S.OPERATION_ENABLED): CW_ENABLE_OPERATION,  # hold
    (S.QUICK_STOP_ACTIVE, S.OPERATION_ENABLED): CW_DISABLE_VOLTAGE,  # 12, then climb
    (S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON): CW_SHUTDOWN,  # 2
    (S.READY_TO_SWITCH_ON, S.READY_TO_SWITCH_ON): CW_SHUTDOWN,  # hold
    (S.SWITCHED_ON, S.READY_TO_SWITCH_ON): CW_SHUTDOWN,  # 6
    (S.OPERATION_ENABLED, S.READY_TO_SWITCH_ON): CW_SHUTDOWN,  # 8
    (S.QUICK_STOP_ACTIVE, S.READY_TO_SWITCH_ON): CW_DISABLE_VOLTAGE,  # 12
    (S.SWITCH_ON_DISABLED, S.SWITCH_ON_DISABLED): CW_DISABLE_VOLTAGE,  # hold
    (S.READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED): CW_DISABLE_VOLTAGE,  # 7
    (S.SWITCHED_ON, S.SWITCH_ON_DISABLED): CW_DISABLE_VOLTAGE,  # 10
    (S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED): CW_DISABLE_VOLTAGE,  # 9
    (S.QUICK_STOP_ACTIVE, S.SWITCH_ON_DISABLED): CW_DISABLE_VOLTAGE,  # 12
    (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE): CW_QUICK_STOP,  # 11
    (S.QUICK_STOP_ACTIVE, S.QUICK_STOP_ACTIVE): CW_QUICK_STOP,  # hold
    (S.SWITCHED_ON, S.QUICK_STOP_ACTIVE): CW_QUICK_STOP,  # 10 (not enabled: drops out)
    (S.READY_TO_SWITCH_ON, S.QUICK_STOP_ACTIVE): CW_QUICK_STOP,  # 7
    (S.SWITCH_ON_DISABLED, S.QUICK_STOP_ACTIVE): CW_QUICK_STOP,  # stays disabled
}


def master_controlword(present: State, wanted: State, *, reset_fault: bool, last_cw: int) -> int:
    """The controlword the master sends this cycle to move from ``present`` towards
    ``wanted``.  In FAULT with ``reset_fault`` it alternates 0 and bit 7 so the drive
    sees a rising edge (transition 15) whatever it saw last (``last_cw``)."""
    if present is S.FAULT:
        if reset_fault and not last_cw & CW_FAULT_RESET:
            return CW_FAULT_RESET
        return CW_DISABLE_VOLTAGE
    return MASTER_PATH.get((present, wanted), CW_DISABLE_VOLTAGE)


# -- device side ---------------------------------------------------------------------


def decode_command(controlword: int, last_controlword: int) -> str | None:
    """The device command in ``controlword`` (CiA 402 table 28): ``"fault_reset"`` (rising
    edge of bit 7), ``"disable_voltage"``, ``"quick_stop"``, ``"shutdown"``,
    ``"switch_on"`` (= disable operation), ``"enable_operation"``, or None (bit 7 held)."""
    if controlword & CW_FAULT_RESET:
        return "fault_reset" if not last_controlword & CW_FAULT_RESET else None
    if not controlword & CW_BIT_ENABLE_VOLTAGE:
        return "disable_voltage"
    if controlword & CW_SHUTDOWN == CW_QUICK_STOP:
        return "quick_stop"
    if controlword & CW_SWITCH_ON == CW_SHUTDOWN:
        return "shutdown"
    if controlword & CW_ENABLE_OPERATION == CW_SWITCH_ON:
        return "switch_on"
    return "enable_operation"


#: (state, command) -> (new state, transition number).  Transition 16 is conditional on
#: 0x605A and transition 15 on a cleared fault: see :func:`device_step`.
DEVICE_TRANSITIONS: dict[tuple[State, str], tuple[State, int]] = {
    (S.SWITCH_ON_DISABLED, "shutdown"): (S.READY_TO_SWITCH_ON, 2),
    (S.READY_TO_SWITCH_ON, "switch_on"): (S.SWITCHED_ON, 3),
    (S.READY_TO_SWITCH_ON, "enable_operation"): (S.SWITCHED_ON, 3),  # then 4
    (S.SWITCHED_ON, "enable_operation"): (S.OPERATION_ENABLED, 4),
    (S.OPERATION_ENABLED, "switch_on"): (S.SWITCHED_ON, 5),
    (S.SWITCHED_ON, "shutdown"): (S.READY_TO_SWITCH_ON, 6),
    (S.READY_TO_SWITCH_ON, "disable_voltage"): (S.SWITCH_ON_DISABLED, 7),
    (S.READY_TO_SWITCH_ON, "quick_stop"): (S.SWITCH_ON_DISABLED, 7),
    (S.OPERATION_ENABLED, "shutdown"): (S.READY_TO_SWITCH_ON, 8),
    (S.OPERATION_ENABLED, "disable_voltage"): (S.SWITCH_ON_DISABLED, 9),
    (S.SWITCHED_ON, "disable_voltage"): (S.SWITCH_ON_DISABLED, 10),
    (S.SWITCHED_ON, "quick_stop"): (S.SWITCH_ON_DISABLED, 10),
    (S.OPERATION_ENABLED, "quick_stop"): (S.QUICK_STOP_ACTIVE, 11),
    (S.QUICK_STOP_ACTIVE, "disable_voltage"): (S.SWITCH_ON_DISABLED, 12),
    (S.FAULT, "fault_reset"): (S.SWITCH_ON_DISABLED, 15),
    (S.QUICK_STOP_ACTIVE, "enable_operation"): (S.OPERATION_ENABLED, 16),
}


def quick_stop_stays_active(option: int) -> bool:
    """0x605A options 5..8 stay in QUICK STOP ACTIVE after the stop; 0..4 (and vendor
    values) go on to SWITCH ON DISABLED (transition 12)."""
    return 5 <= option <= 8


def device_step(
    state: State, controlword: int, last_controlword: int, *, quick_stop_option: int, fault_active: bool
) -> list[tuple[State, int]]:
    """The transitions a device makes on receiving ``controlword`` in ``state``: a list of
    (new state, transition number), empty when the command does nothing here.  "Switch
    on + enable operation" from READY TO SWITCH ON makes two (3, 4).  Fault reset is
    refused while the cause is still present (``fault_active``)."""
    command = decode_command(controlword, last_controlword)
    steps: list[tuple[State, int]] = []
    while command is not None:
        hit = DEVICE_TRANSITIONS.get((state, command))
        if hit is None:
            break
        new_state, number = hit
        if number == 16 and not quick_stop_stays_active(quick_stop_option):
            break
        if number == 15 and fault_active:
            break
        steps.append(hit)
        state = new_state
        if number != 3 or command != "enable_operation":
            break
    return steps
