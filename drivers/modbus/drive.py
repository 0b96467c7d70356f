"""One drive on a Modbus bus, commanded in velocity mode through its register map.

Modes: CSV (the setpoint register is written every cycle and applied at once) and
PROFILE_VELOCITY (the drive ramps), as the map's ``[modes]`` table offers them.  Units:
velocity setpoints and actuals in counts/s, positions in counts (the map's scales convert
to register units); positive velocity increases the count.

Configuration (:meth:`ModbusDrive.configure`, blocking) writes the map's ``[init]``
registers and reads each back.  Afterwards every request of a cycle goes through the bus's
I/O thread (:mod:`hobsync.drivers.modbus.bus`): queued control writes (enable, disable,
fault reset, quick stop) each exactly once, the velocity setpoint, the feedback reads.  A
non-zero alarm register or a status fault bit -> :class:`DriveFault` and a FAULT event;
every change of the alarm register is an EMCY event.
"""

from __future__ import annotations

import dataclasses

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

from .bus import ModbusBus
from .busspec import device_id_problem
from .objects import FC_READ_HOLDING
from .regmap import Register, load_register_map
from .transport import Request, Result

STATE_ENABLED = "OPERATION ENABLED"
STATE_DISABLED = "SWITCH ON DISABLED"
STATE_FAULT = "FAULT"


class ModbusDrive(Drive):
    """One drive on a :class:`ModbusBus`, in velocity mode.  See the module docstring."""

    driver_name = "modbus"

    def __init__(self, spec: DriveSpec, bus: ModbusBus):
        """Check the spec, load and validate the register map (ProfileError before any
        traffic) and register the drive on ``bus`` under its axis letter."""
        super().__init__(spec.axis)
        problem = device_id_problem(spec.address)
        if problem is not None:
            raise DriveConfigError(problem, axis=spec.axis)
        if spec.options:
            raise DriveConfigError(
                f"the modbus driver has no drive options, got {sorted(spec.options)}", axis=spec.axis
            )
        bus.check_device_id(spec.address, spec.axis)
        self.bus = bus
        self.device_id: int = spec.address
        self.map = load_register_map(spec.profile_path)
        self.cycle_s = spec.cycle_s
        self._mode: Mode | None = None
        self._commands: list[Request] = []  # queued control writes, sent before the setpoint
        self._setpoint: Request | None = None
        self._actuals: Actuals | None = None
        self._fresh_cycle = 0  # bus cycle at which the last feedback arrived
        self._requested_cycle: int | None = None  # bus cycle of the first cyclic request
        self._last_alarm = 0
        self._quick_stop_sent = False
        self._enable_sent_cycle: int | None = None  # bus cycle whose batch carried the enable write
        self._enable_op: Request | None = None
        bus.register(self)

    # -- interface -------------------------------------------------------------------
    @property
    def capabilities(self) -> Capabilities:
        pos = self.map.register(self.map.control.position_actual)
        return Capabilities(
            modes=frozenset(self.map.modes),
            min_cycle_s=self.bus.min_cycle_s(),
            velocity_feedforward=False,
            position_bits=16 * pos.words,
        )

    @property
    def is_enabled(self) -> bool:
        a = self._actuals
        sent = self._enable_sent_cycle
        if self.state is not Lifecycle.ACTIVE or a is None or self._commands or sent is None:
            return False
        return a.state == STATE_ENABLED and a.cycle > sent

    def configure(self) -> None:
        super().configure()
        a = self._actuals
        if a is not None and a.error_code:
            self._note_alarm(a.error_code, self.bus.cycle)
            self.enter_fault(DriveFault(self.map.alarm_text(a.error_code), axis=self.axis, code=a.error_code))

    def read(self) -> Actuals:
        """The latest actuals (age in cycles since they arrived).  Raises a stored error
        first: a failed request, an alarm, stale data, a failed listener."""
        self.raise_pending()
        if self._actuals is None:
            raise DriveError("no actuals yet: configure() first", axis=self.axis)
        return dataclasses.replace(self._actuals, age_cycles=max(0, self.bus.cycle - self._fresh_cycle))

    def _write(self, setpoint: Setpoint) -> None:
        c = self.map.control
        if setpoint.quick_stop:
            if not self._quick_stop_sent:
                self._quick_stop_sent = True
                if c.quick_stop_value is not None:
                    self._queue_control(c.quick_stop_value, "quick stop")
            velocity = 0
        else:
            velocity = setpoint.velocity_counts_per_s
        reg = self.map.register(c.velocity_target)
        try:
            words = reg.encode(velocity)
        except ValueError as exc:
            raise DriveError(f"setpoint refused: {exc}", axis=self.axis) from exc
        self._setpoint = self._write_op(reg, words)

    # -- lifecycle hooks -------------------------------------------------------------
    def _on_configure(self) -> None:
        if not self.bus.is_open:
            raise DriveError(f"bus {self.bus.spec} is not open", axis=self.axis)
        min_cycle = self.bus.min_cycle_s()
        if self.cycle_s < min_cycle:
            raise DriveConfigError(
                f"cycle {self.cycle_s * 1e3:.3f} ms is shorter than this bus allows "
                f"({min_cycle * 1e3:.3f} ms for {len(self.bus.drives)} drive(s) on {self.bus.spec})",
                axis=self.axis,
            )
        events: list[DriveEvent] = []
        mismatches: list[str] = []
        for name, value in self.map.init.items():
            reg = self.map.register(name)
            words = reg.encode(value)
            self.bus.transact(self, self._write_op(reg, words), events)
            back = self.bus.transact(
                self, Request(FC_READ_HOLDING, reg.address, f"read back {name}", count=reg.words), events
            )
            if back != words:
                mismatches.append(f"{name} wrote {words} read back {back}")
        self._emit_all(events)
        if mismatches:
            raise DriveConfigError(
                "drive did not keep its configuration: " + "; ".join(mismatches), axis=self.axis
            )
        self._sync_feedback(self.bus.cycle)

    def _on_activate(self, mode: Mode) -> None:
        c = self.map.control
        self._mode = mode
        self._quick_stop_sent = False
        self._commands.clear()
        if c.mode is not None:
            reg = self.map.register(c.mode)
            self._commands.append(self._write_op(reg, reg.encode(self.map.modes[mode]), f"mode {mode.name}"))
        vt = self.map.register(c.velocity_target)
        self._setpoint = self._write_op(vt, vt.encode(0))
        self._enable_op = self._queue_control(c.enable_value, "enable")
        self._enable_sent_cycle = None

    def _on_deactivate(self) -> None:
        self._commands.clear()
        self._setpoint = None
        self._sync_control(self.map.control.disable_value, "disable")

    def _on_reset_fault(self) -> None:
        c = self.map.control
        self._commands.clear()
        self._setpoint = None
        self._sync_control(c.fault_reset_value, "fault reset")
        self._sync_control(c.disable_value, "disable after fault reset")
        actuals = self._sync_feedback(self.bus.cycle)
        if actuals.error_code or actuals.state == STATE_FAULT:
            raise DriveFault(
                "fault reset did not clear the fault: " + self.map.alarm_text(actuals.error_code),
                axis=self.axis,
                code=actuals.error_code,
            )
        acknowledged = self.fault
        with self._pending_lock:
            self._pending = [e for e in self._pending if e is not acknowledged]
        self._note_alarm(0, self.bus.cycle)
        self._requested_cycle = None

    def _on_shutdown(self) -> None:
        active = self.state is Lifecycle.ACTIVE
        self._commands.clear()
        self._setpoint = None
        if active and self.bus.is_open:
            self._sync_control(self.map.control.disable_value, "disable at shutdown")

    # -- requests --------------------------------------------------------------------
    def _write_op(self, reg: Register, words: list[int], label: str | None = None) -> Request:
        return Request(
            self.map.write_function(reg),
            reg.address,
            f"write {reg.name}" + (f" ({label})" if label else ""),
            values=list(words),
            retryable=reg.idempotent,
        )

    def _queue_control(self, value: int, label: str) -> Request:
        reg = self.map.register(self.map.control.control)
        op = self._write_op(reg, reg.encode(value), label)
        self._commands.append(op)
        return op

    def _sync_control(self, value: int, label: str) -> None:
        reg = self.map.register(self.map.control.control)
        events: list[DriveEvent] = []
        try:
            self.bus.transact(self, self._write_op(reg, reg.encode(value), label), events)
        finally:
            self._emit_all(events)

    def _feedback_requests(self) -> list[Request]:
        blocks = self.map.plan_reads(self.map.feedback_registers())
        return [
            Request(
                FC_READ_HOLDING,
                b.start,
                "read " + "..".join(dict.fromkeys([b.registers[0].name, b.registers[-1].name])),
                count=b.count,
                block=b,
            )
            for b in blocks
        ]

    def run_requests(self, ops: list[Request], result: Result) -> dict[str, float | int]:
        """Run this drive's requests in order (in the I/O thread or, for setup, the
        caller's); returns the decoded feedback.  Raises at the first failure."""
        feedback: dict[str, float | int] = {}
        for op in ops:
            words = self.bus.transact(self, op, result.events)
            result.sent.append(op)
            if op.block is not None:
                offset = 0
                for reg in op.block.registers:
                    feedback[reg.name] = reg.decode(words[offset : offset + reg.words])
                    offset += reg.words
        return feedback

    def cycle_requests(self) -> list[Request]:
        """This cycle's requests, taken by ``end_cycle`` (engine thread)."""
        if self.state not in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            return []
        ops: list[Request] = []
        if self.state is Lifecycle.ACTIVE:
            # queued control writes leave the queue now: each is sent exactly once
            ops, self._commands = self._commands, []
            if any(op is self._enable_op for op in ops):
                self._enable_sent_cycle = self.bus.cycle
            if self._setpoint is not None:
                ops.append(self._setpoint)
        ops.extend(self._feedback_requests())
        if self._requested_cycle is None:
            self._requested_cycle = self.bus.cycle
        return ops

    def _sync_feedback(self, cycle: int) -> Actuals:
        result = Result()
        try:
            result.feedback = self.run_requests(self._feedback_requests(), result)
        finally:
            self._emit_all(result.events)
        self._fresh_cycle = cycle
        self._actuals = self._actuals_from(result.feedback, cycle)
        return self._actuals

    # -- answers (engine thread) -----------------------------------------------------
    def deliver(self, result: Result, cycle: int) -> None:
        self._emit_all(result.events)
        if result.error is not None:
            if self.state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
                if isinstance(result.error, BusError):
                    self.emit(
                        DriveEvent(
                            EventKind.BUS, self.axis, str(result.error), cycle=cycle, error=result.error
                        )
                    )
                self.enter_fault(result.error, cycle)
            else:
                self.store_error(result.error)
            return
        if result.feedback is None:
            return
        self._fresh_cycle = cycle
        self._actuals = self._actuals_from(result.feedback, cycle)
        self._check_alarm(self._actuals, cycle)

    def check_stale(self, cycle: int) -> None:
        if self.state not in (Lifecycle.INACTIVE, Lifecycle.ACTIVE) or self._requested_cycle is None:
            return
        since = max(self._fresh_cycle, self._requested_cycle)
        age = cycle - since
        limit = self.map.access.stale_limit_cycles
        if age > limit:
            err = DriveTimeout(
                f"device {self.device_id}: no feedback for {age} cycles "
                f"(limit access.stale_limit_cycles = {limit})",
                axis=self.axis,
            )
            self.emit(DriveEvent(EventKind.STALE_DATA, self.axis, str(err), cycle=cycle, error=err))
            self.enter_fault(err, cycle)

    def _actuals_from(self, fb: dict[str, float | int], cycle: int) -> Actuals:
        c = self.map.control
        status = int(fb.get(c.status, 0))
        alarm = int(fb.get(c.alarm, 0)) if c.alarm else 0
        if alarm or (c.fault_mask and status & c.fault_mask):
            state = STATE_FAULT
        elif status & c.enabled_mask == c.enabled_mask:
            state = STATE_ENABLED
        else:
            state = STATE_DISABLED
        pos_reg = self.map.register(c.position_actual)
        bits = 16 * pos_reg.words
        position = _wrap_signed(round(fb[c.position_actual]), bits)
        velocity = round(fb[c.velocity_actual]) if c.velocity_actual else 0
        return Actuals(
            position_counts=position,
            velocity_counts_per_s=velocity,
            state=state,
            error_code=alarm,
            cycle=cycle,
            status_bits=status,
        )

    def _note_alarm(self, code: int, cycle: int | None) -> None:
        """EMCY event whenever the alarm register changes (code 0: cleared)."""
        if code != self._last_alarm:
            self._last_alarm = code
            text = self.map.alarm_text(code) if code else "alarm cleared"
            self.emit(DriveEvent(EventKind.EMCY, self.axis, text, code=code, cycle=cycle))

    def _check_alarm(self, a: Actuals, cycle: int) -> None:
        self._note_alarm(a.error_code, cycle)
        if a.state == STATE_FAULT and self.state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            text = (
                self.map.alarm_text(a.error_code)
                if a.error_code
                else f"status 0x{a.status_bits:04X} has a fault bit"
            )
            self.enter_fault(DriveFault(text, axis=self.axis, code=a.error_code or None), cycle)

    def _emit_all(self, events: list[DriveEvent]) -> None:
        for ev in events:
            self.emit(ev)


def _wrap_signed(value: int, bits: int) -> int:
    half = 1 << (bits - 1)
    return (value + half) % (1 << bits) - half
