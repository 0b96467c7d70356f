"""The ``hobsync`` userspace HAL component: LinuxCNC's pins on one MachineController.

:class:`HalHost` is the loop: every :data:`DEFAULT_PERIOD_S` it reads the input pins, turns
their rising edges into the controller's commands (the control API, docs/control.md), watches
the host's watchdog and the E-stop permissive, and writes the status snapshot to the output
pins.  Pin semantics follow LinuxCNC's own components: levels for state, rising edges for
commands, ``*-ok`` for permissives.  A command the controller refuses is logged with its
reason (the component's stdout) and counted on ``refused``; nothing is queued.

* ``estop-ok`` falling: the emergency stop (:meth:`MachineController.estop`), from any state.
  While it is false, ``cycle-start`` and ``reset`` are refused.
* ``watchdog-in`` must toggle at least every :data:`TIMEOUT_WATCHDOG_S` while ``enable`` is
  true.  A stall is a lost host, not a hazard at the machine: the drives and hobsync's cycle
  still supervise the cut, so a moving machine gets the synchronized stop and retract
  (:meth:`MachineController.stop`), which keeps the gear and the hob, as a drive's lost
  heartbeat does (docs/runtime.md).  ``watchdog-ok`` falls; cycle start is refused until it
  toggles again.
* ``enable`` falling while the machine moves: the synchronized stop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from fractions import Fraction
from typing import Any

from hobsync.controller.config.model import Job
from hobsync.controller.control.state import BadCommand, CommandRefused

from .pins import (
    ALARM_CODES,
    ALARM_OTHER,
    HOST_ENABLE,
    HOST_ESTOP,
    HOST_WATCHDOG,
    PINS,
    STATE_CODES,
    axis_pins,
    egb_params,
)

DEFAULT_PERIOD_S = 0.005  #: the pins' update period (``--period-ms``)
TIMEOUT_WATCHDOG_S = 0.5  #: ``watchdog-in`` must toggle within this (while ``enable``)
TIMEOUT_LOAD_S = 2.0  #: a cycle start waits at most this long for its job to be loaded
OVERRIDE_RESEND_S = 0.2  #: an override not yet in the status is sent again after this
MOVING = ("homing", "running", "hold", "awaiting")
LOGGED_EVENTS = ("alarm", "fault", "result", "refused", "reset", "load")


class HalHost:
    """The pins of the component ``comp`` (a ``hal.component``) on the controller ``ctl``
    (opened, its cycle in its own thread) with the job list ``jobs``."""

    def __init__(
        self,
        comp: Any,
        hal: Any,
        ctl: Any,
        jobs: list[Job],
        *,
        egb: str | None = None,
        log: Callable[[str], None] = print,
    ):
        self.comp, self.hal, self.ctl, self.jobs = comp, hal, ctl, jobs
        self.egb = egb
        self.log = log
        self.fine_um = float(ctl.machine.monitor["sync_fine_um"])
        self.axes = axis_pins({letter: a.rotary for letter, a in ctl.machine.axes.items()})
        self.prev: dict[str, Any] = {}
        self.loaded = -1  #: the index of the job on the controller
        self.pending_start: float | None = None  #: a cycle start waits for its load (deadline)
        self.fault_code = 0
        self.refused = 0
        self.updates = 0
        self.wd_last: bool | None = None
        self.wd_t = 0.0
        self.wd_ok = False
        self.seq = ctl.latest_seq
        self.ovr_sent: tuple[tuple[float, float], float] | None = None
        self.ovr_rejected: tuple[float, float] | None = None
        self.egb_written: tuple[Fraction, ...] | None = None
        self.prompt_shown: str | None = None

    # -- set up -----------------------------------------------------------------------------
    def make_pins(self) -> None:
        """Every pin (before ``comp.ready()``); the overrides start at 1.0."""
        hal = self.hal
        for name, typ, direction in PINS:
            self.comp.newpin(name, getattr(hal, f"HAL_{typ}"), getattr(hal, f"HAL_{direction}"))
        for name, typ, direction, _key, _scale in self.axes:
            self.comp.newpin(name, getattr(hal, f"HAL_{typ}"), getattr(hal, f"HAL_{direction}"))
        self.comp["feed-override"] = 1.0
        self.comp["hob-override"] = 1.0
        self.comp["job-loaded"] = -1

    def run(self, period_s: float, stop: Callable[[], bool]) -> None:
        """The loop, until ``stop()``: one :meth:`step` every ``period_s`` (a late step is
        not made up for)."""
        t_next = time.monotonic()
        while not stop():
            self.step(time.monotonic())
            t_next += period_s
            now = time.monotonic()
            if t_next > now:
                time.sleep(t_next - now)
            else:
                t_next = now

    # -- one step ----------------------------------------------------------------------------
    def step(self, now: float) -> None:
        c = self.comp
        ins = {name: c[name] for name, _t, d in PINS if d == "IN"}
        st = self.ctl.status()
        state = st.get("state", "idle")
        self._events()
        rose = lambda n: bool(ins[n]) and not self.prev.get(n, False)  # noqa: E731
        fell = lambda n: not ins[n] and bool(self.prev.get(n, False))  # noqa: E731
        if fell("estop-ok"):
            self.fault_code = HOST_ESTOP
            self.log("estop-ok fell: emergency stop")
            self.ctl.estop()
        self._watchdog(now, ins, state, rose("enable"))
        if fell("enable") and state in MOVING:
            self.fault_code = HOST_ENABLE
            self.log("enable fell: synchronized stop")
            self._do("stop", self.ctl.stop)
        if ins["enable"]:
            self._commands(ins, st, rose, now)
            self._overrides(ins, st, now)
        self._write_egb()
        self.prev = ins
        self._publish(st)

    def _watchdog(self, now: float, ins: dict[str, Any], state: str, enabled_now: bool) -> None:
        wd = bool(ins["watchdog-in"])
        if wd != self.wd_last or enabled_now:
            self.wd_last, self.wd_t = wd, now
        ok = bool(ins["enable"]) and now - self.wd_t <= TIMEOUT_WATCHDOG_S
        if self.wd_ok and not ok and ins["enable"]:
            self.fault_code = HOST_WATCHDOG
            self.log(f"watchdog-in did not toggle for {TIMEOUT_WATCHDOG_S:g} s (state {state})"
                     + (": synchronized stop" if state in MOVING else ""))
            if state in MOVING:
                self._do("stop", self.ctl.stop)
        self.wd_ok = ok

    def _commands(
        self, ins: dict[str, Any], st: dict[str, Any], rose: Callable[[str], bool], now: float
    ) -> None:
        state = st.get("state", "idle")
        index = int(ins["job-index"])
        if state in ("idle", "ready") and index != self.loaded and 0 <= index < len(self.jobs):
            self._load(index)
        if rose("cycle-start"):
            self._cycle_start(ins, state, index, now)
        elif self.pending_start is not None:
            self._start_when_loaded(index, now)
        if rose("feed-hold"):
            self._do("hold", self.ctl.hold)
        if rose("cycle-stop"):
            self.pending_start = None
            self._do("stop", self.ctl.stop)
        if rose("reset"):
            if not ins["estop-ok"]:
                self._refuse("reset", "estop-ok is false")
            elif self._do("reset", self.ctl.reset):
                self.fault_code = 0
        if rose("confirm"):
            prompt = st.get("prompt")
            if prompt is None:
                self._refuse("confirm", f"no prompt waits (state {state})")
            else:
                self._do("confirm", lambda: self.ctl.confirm(prompt["id"]))

    def _cycle_start(self, ins: dict[str, Any], state: str, index: int, now: float) -> None:
        if not ins["estop-ok"]:
            self._refuse("cycle-start", "estop-ok is false")
        elif not self.wd_ok:
            self._refuse("cycle-start", f"watchdog-in has not toggled within {TIMEOUT_WATCHDOG_S:g} s")
        elif state == "hold":
            self._do("resume", self.ctl.resume)
        elif not 0 <= index < len(self.jobs):
            self._refuse("cycle-start", f"job-index {index} is not in 0..{len(self.jobs) - 1}")
        elif state not in ("idle", "ready"):
            self._do("start", self.ctl.start)  # refused with the controller's reason
        else:
            self.pending_start = now + TIMEOUT_LOAD_S
            self._start_when_loaded(index, now)

    def _start_when_loaded(self, index: int, now: float) -> None:
        assert self.pending_start is not None
        r = self.ctl.runner
        if r is not None and r.ctx is not None and r.job is self.jobs[index]:
            self.pending_start = None
            if self._do("start", self.ctl.start):
                self.fault_code = 0
        elif now > self.pending_start:
            self.pending_start = None
            self._refuse("cycle-start", f"job {index} was not loaded within {TIMEOUT_LOAD_S:g} s")

    def _load(self, index: int) -> None:
        job = self.jobs[index]
        problems = self.ctl.load(job)
        if problems:  # validated at start-up: the machine changed since
            for p in problems:
                self.log(f"load job {index}: {p.file}: {p.key}: {p.rule}")
            self._refuse("load", f"job {index} does not validate")
        self.loaded = index
        self.log(f"job {index} ({job.name or job.file}) loaded")

    def _overrides(self, ins: dict[str, Any], st: dict[str, Any], now: float) -> None:
        want = (float(ins["feed-override"]), float(ins["hob-override"]))
        have = st.get("overrides") or {}
        same = lambda a, b: b is not None and abs(a - b) < 1e-9  # noqa: E731
        if same(want[0], have.get("feed")) and same(want[1], have.get("hob")):
            return
        if want == self.ovr_rejected or st.get("state") in ("fault", "estop", "stopping"):
            return
        if self.ctl.runner is None or self.ctl.runner.ctx is None:
            return
        sent = self.ovr_sent
        if sent is not None and sent[0] == want and now - sent[1] < OVERRIDE_RESEND_S:
            return
        self.ovr_sent = (want, now)
        try:
            self.ctl.set_override(feed=want[0], hob=want[1])
        except BadCommand as exc:
            self.ovr_rejected = want
            self._refuse("override", str(exc))
        except CommandRefused:
            pass  # not now (the state changes): sent again once it is legal

    def _write_egb(self) -> None:
        """The loaded job's exact gearbox into the ``hobsync_egb`` instance ``--egb``."""
        r = self.ctl.runner
        if self.egb is None or r is None or r.ctx is None:
            return
        gb = r.ctx.coupling.gearbox
        key = (gb.a, gb.b, gb.c)
        if key == self.egb_written:
            return
        self.egb_written = key
        for k, (num, den, exact) in egb_params(gb).items():
            self.hal.set_p(f"{self.egb}.{k}-num", str(num))
            self.hal.set_p(f"{self.egb}.{k}-den", str(den))
            if not exact:
                self.log(f"{self.egb}: {k} = {num}/{den} (nearest s32/u32 fraction of the exact ratio)")
        c_per_deg = self.ctl.machine.axes["C"].counts_per_unit / 360
        self.hal.set_p(f"{self.egb}.c-scale", repr(float(c_per_deg)))
        self.log(f"{self.egb}: gearbox of job {self.loaded} written (latched at its next enable)")

    # -- commands and the log ------------------------------------------------------------------
    def _do(self, name: str, fn: Callable[[], Any]) -> bool:
        """A command to the controller: True if accepted, else logged and counted."""
        try:
            fn()
        except (CommandRefused, BadCommand) as exc:
            self._refuse(name, str(exc))
            return False
        return True

    def _refuse(self, name: str, reason: str) -> None:
        self.refused += 1
        self.log(f"{name} refused: {reason}")

    def _events(self) -> None:
        for e in self.ctl.events_since(self.seq):
            self.seq = e["seq"]
            kind = e.get("kind")
            if kind == "alarm" and e.get("alarm") != "operator":
                self.fault_code = ALARM_CODES.get(e.get("alarm", ""), ALARM_OTHER)
            elif kind == "fault" and self.ctl.runner is None:
                self.fault_code = ALARM_CODES["drive_fault"]
            if kind in LOGGED_EVENTS:
                code = f" [fault-code {self.fault_code}]" if kind in ("alarm", "fault") else ""
                self.log(f"{kind}: {e.get('message', '')}{code}")

    # -- output ----------------------------------------------------------------------------------
    def _publish(self, st: dict[str, Any]) -> None:
        c = self.comp
        state = st.get("state", "idle")
        err = _num(st.get("sync_error_um"))
        coupled = bool(st.get("coupled"))
        prompt = st.get("prompt")
        if prompt is not None and prompt.get("id") != self.prompt_shown:
            self.log(f"prompt {prompt.get('id')}: {prompt.get('text')} (confirm to go on)")
        self.prompt_shown = prompt.get("id") if prompt else None
        axes = st.get("axes") or {}
        out = {
            "state": STATE_CODES.get(state, -1),
            "job-loaded": self.loaded,
            "coupled": coupled,
            "in-sync": coupled and abs(err) <= self.fine_um,
            "sync-error-um": err,
            "sync-error-rms-um": _num(st.get("sync_error_rms_um")),
            "part": int(st.get("part", 0)),
            "parts": int(st.get("parts", 0)),
            "progress": _num(st.get("pass_fraction")),
            "time-left-s": _num(st.get("time_left_s")),
            "awaiting": prompt is not None,
            "referenced": bool(st.get("referenced")),
            "fault": state in ("fault", "estop"),
            "fault-code": self.fault_code,
            "watchdog-ok": self.wd_ok,
            "refused": self.refused,
            "hob-rpm": _num((axes.get("B") or {}).get("velocity")) / 6.0,
            "table-rpm": _num((axes.get("C") or {}).get("velocity")) / 6.0,
        }
        for name, typ, _d, key, scale in self.axes:
            value = (axes.get(name.split("-")[1].upper()) or {}).get(key)
            out[name] = bool(value) if typ == "BIT" else _num(value) * scale
        self.updates = (self.updates + 1) & 0x7FFFFFFF
        out["updates"] = self.updates
        for name, value in out.items():
            c[name] = value


def _num(x: Any) -> float:
    """A status number for a float pin (None, NaN: 0)."""
    return float(x) if isinstance(x, int | float) and math.isfinite(x) else 0.0


TIMEOUT_SHUTDOWN_STOP_S = 120.0  #: at exit, a moving machine's synchronized stop waits this long


def run_component(
    name: str,
    machine: Any,
    jobs: list[Job],
    *,
    period_s: float,
    records: Any,
    bus: str | None = None,
    realtime: bool = False,
    egb: str | None = None,
    log: Callable[[str], None] = print,
) -> int:
    """Create the HAL component ``name``, open the machine, serve the pins until SIGTERM or
    SIGINT (``halcmd unload``, the end of ``halrun``), then stop a moving machine and close.
    Every argument has been checked.  DriveError: the machine did not start."""
    import signal
    import sys

    import hal

    from hobsync.controller.control.controller import MachineController
    from hobsync.controller.errors import UsageError
    from hobsync.controller.runtime.engine import PacedSimClock, WallClock
    from hobsync.controller.runtime.machine import MachineRuntime

    try:
        comp = hal.component(name)
    except (hal.error, RuntimeError) as exc:  # no HAL running, or the name is taken
        raise UsageError(f"--name {name}: cannot create the HAL component ({exc}): is HAL running "
                         "(halrun, realtime start) and the name free?") from exc
    if egb is not None and f"{egb}.kb-num" not in {p["NAME"] for p in hal.get_info_params()}:
        comp.exit()
        raise UsageError(f"--egb {egb}: no such hobsync_egb instance (loadrt hobsync_egb before loadusr)")
    rt = MachineRuntime(machine, bus_override=bus)
    wall = bool(realtime or bus or not rt.simulated)
    ctl = MachineController(machine, WallClock() if wall else PacedSimClock(), record_dir=records, runtime=rt)
    host = HalHost(comp, hal, ctl, jobs, egb=egb, log=log)
    host.make_pins()
    stopping = {"now": False}

    def on_signal(_signum: int, _frame: object) -> None:
        stopping["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        ctl.open()  # DriveError: the machine did not start (the component goes away)
    except BaseException:
        comp.exit()
        raise
    try:
        sys.setswitchinterval(0.0005)  # as hobsync serve: the loop never holds the cycle off long
        ctl.start_thread()
        comp.ready()
        clock = "wall clock" if wall else "simulated clock paced to the wall clock"
        log(f"component {name} ready: machine {machine.file}, {len(jobs)} job(s), {clock}, "
            f"pins every {period_s * 1e3:g} ms")
        host.run(period_s, lambda: stopping["now"])
    finally:
        try:
            ctl.shutdown(TIMEOUT_SHUTDOWN_STOP_S)
        finally:
            comp.exit()
    log(f"component {name} exits")
    return 0
