"""The controller's states and which command is legal in which state.

::

                 load                     home / start
      +------+  -------->  +-------+  ------------------>  +--------+
      | idle |             | ready |                       | homing |
      +------+  <-- reset  +-------+  <---- done ---------  +--------+
         ^                   ^   |  start
         |                   |   v
      +-------+   done   +---------+  hold  +------+
      | fault |          | running | -----> | hold |
      +-------+          +---------+ <----- +------+
         ^                 |    ^   resume
         | alarm           |    |  confirm
         |                 v    |
      +----------+       +----------+
      | stopping | <---- | awaiting |   (a prompt: manual swivel, tool change, load part)
      +----------+ stop  +----------+
         |  operator stop done: ready
      estop (any state) -> +-------+ -- reset --> idle
                           | estop |
                           +-------+

A command that is not legal in the present state is refused with a reason
(:class:`CommandRefused`, HTTP 409); one with bad values is a :class:`BadCommand` (HTTP
400).  Nothing is queued silently.
"""

from __future__ import annotations

import enum
import math
from typing import Any

from hobsync.controller.errors import HobsyncError

#: the job's phases in which a cycle start is still referencing the axes (state homing)
HOMING_PHASES = frozenset({"start", "enable", "reference"})


class State(enum.Enum):
    IDLE = "idle"  #: the machine is open, not referenced, or no job loaded
    HOMING = "homing"
    READY = "ready"  #: referenced and a job loaded: start, jog
    RUNNING = "running"
    HOLD = "hold"  #: feed hold: the hob turns, coupled; Z, X, Y stand
    AWAITING = "awaiting"  #: an operator prompt waits for confirm
    STOPPING = "stopping"  #: the synchronized stop and retract
    FAULT = "fault"  #: stopped on an alarm; reset once its cause is gone
    ESTOP = "estop"  #: every drive stopped on its own ramp; reset


ALL = frozenset(State)
#: command -> the states it is legal in
LEGAL: dict[str, frozenset[State]] = {
    "load": frozenset({State.IDLE, State.READY}),
    "home": frozenset({State.IDLE, State.READY}),
    "start": frozenset({State.IDLE, State.READY}),
    "hold": frozenset({State.RUNNING}),
    "resume": frozenset({State.HOLD}),
    #: in ready: brakes the jogs that run (nothing else moves there)
    "stop": frozenset({State.READY, State.HOMING, State.RUNNING, State.HOLD, State.AWAITING}),
    "reset": frozenset({State.FAULT, State.ESTOP}),
    "confirm": frozenset({State.AWAITING}),
    #: a measured part (span, over balls) while the next is loaded: the quality loop
    "measured": frozenset({State.AWAITING}),
    "set_override": ALL - {State.FAULT, State.ESTOP, State.STOPPING},
    "jog": frozenset({State.READY, State.HOLD}),
    "estop": ALL,
}


class CommandRefused(HobsyncError):
    """A command that is not legal now (the state, or what the machine is doing)."""

    def __init__(self, command: str, state: State, reason: str):
        self.command = command
        self.state = state
        self.reason = reason
        super().__init__(f"{command} refused in state {state.value}: {reason}")


class BadCommand(HobsyncError):
    """A command with values that can never be right (out of range, unknown axis)."""


def check_legal(command: str, state: State) -> None:
    """Raise :class:`CommandRefused` when ``command`` is not legal in ``state``."""
    legal = LEGAL[command]
    if state not in legal:
        names = ", ".join(sorted(s.value for s in legal))
        raise CommandRefused(command, state, f"legal only in {names}")


def finite_number(value: Any) -> bool:
    """A real, finite number from a client (a bool is not one)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_override(limits: dict[str, float], name: str, value: Any) -> None:
    """Raise :class:`BadCommand` when ``value`` is not a number within the machine
    profile's ``[overrides]`` limits of ``name`` (feed, hob)."""
    lo, hi = limits[f"{name}_min"], limits[f"{name}_max"]
    if not (finite_number(value) and lo <= value <= hi):
        raise BadCommand(f"{name} override must be in [{lo:g}, {hi:g}] (machine profile), got {value!r}")


def state_of(runner: Any, activity: str | None, *, fault: bool, estop: bool) -> State:
    """The controller's state from what the job's runner (a
    :class:`~hobsync.controller.runtime.runner.JobRunner`, or None) is doing."""
    if estop:
        return State.ESTOP
    if activity in ("stop", "estop"):
        return State.STOPPING
    if fault:
        return State.FAULT
    ctx = runner.ctx if runner is not None else None
    if ctx is None:
        return State.IDLE
    if activity == "job":
        if ctx.prompt is not None:
            return State.AWAITING
        if ctx.phase in HOMING_PHASES:
            return State.HOMING
        return State.HOLD if ctx.held else State.RUNNING
    if activity == "home":
        return State.HOMING
    if activity == "jog":
        return State.READY
    return State.READY if ctx.limits_armed else State.IDLE
