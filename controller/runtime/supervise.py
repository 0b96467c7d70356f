"""Supervision inside the cycle: the drives' actuals and events, and the monitors.

Every cycle the runner asks :class:`Supervisor` for this cycle's alarms, in this order:

1. :meth:`Supervisor.read_drives`: every drive's actuals into its axis; ``read()`` raises
   each stored error once before it returns the actuals, so every error becomes an alarm
   and the actuals of this cycle are still used; data age per axis;
2. :meth:`Supervisor.drive_event_alarms`: the drive events queued by the drives' listeners
   (possibly from receive threads) are recorded; faults, lost heartbeats, stale data and
   bus errors are alarms;
3. :meth:`Supervisor.monitor`: loop overruns and stalls, following errors and soft limits
   of every axis, and, while coupled, the sync error at the pitch circle
   (:mod:`hobsync.controller.runtime.monitors` has the windows and their rules).
"""

from __future__ import annotations

from hobsync.controller.errors import DriveError
from hobsync.drivers.base import DriveEvent, EventKind, Lifecycle, Mode

from .context import RunContext
from .coupling import CouplingState
from .engine import Cycle, EngineStats
from .monitors import Alarm

MAX_ERRORS_PER_READ = 8  #: stored errors one read() may raise in a cycle before giving up
#: drive events that stop the machine (a bus event only when it carries an error)
ALARM_EVENTS = (EventKind.FAULT, EventKind.HEARTBEAT_LOST, EventKind.STALE_DATA, EventKind.PROTOCOL)
DRY_RUN_TOL_MM = 0.01  #: a dry run's X may come this close to the clearance position


class Supervisor:
    """Alarms from the drives and the monitors; keeps the sync-error series of the run."""

    def __init__(self, ctx: RunContext):
        self.ctx = ctx
        self.period_s = ctx.period_s
        self.sync_error_um = 0.0  #: this cycle's sync error at the pitch circle (0 uncoupled)
        self.sync_cut_um: list[float] = []  #: steady cutting (axial pass, in sync)
        self.sync_all_um: list[float] = []  #: every coupled cycle
        self._pending_events: list[DriveEvent] = []
        self._dry_run_alarmed = False
        for a in ctx.axes.values():
            a.drive.add_listener(self._on_drive_event)

    def close(self) -> None:
        """Stop listening to the drives (the run gives the machine back)."""
        for a in self.ctx.axes.values():
            a.drive.remove_listener(self._on_drive_event)

    def _on_drive_event(self, ev: DriveEvent) -> None:
        """Drive listener (may run in a receive thread): queued for the next cycle."""
        self._pending_events.append(ev)

    def read_drives(self) -> list[Alarm]:
        """Every drive's actuals; read() raises each stored error once before it returns
        them: every error becomes an alarm, and the actuals of this cycle are still used."""
        alarms: list[Alarm] = []
        for a in self.ctx.axes.values():
            for _ in range(MAX_ERRORS_PER_READ):
                try:
                    act = a.drive.read()
                except DriveError as exc:
                    if a.error is None:
                        a.error = exc
                    alarms.append(Alarm("drive_fault", str(exc), a.letter, exc.code))
                    continue
                a.update(act, self.period_s)
                alarms += self.ctx.monitors.data_age(a.letter, act.age_cycles)
                break
        return alarms

    def drive_event_alarms(self, cycle: Cycle) -> list[Alarm]:
        """The drive events queued since the last cycle, recorded; the faults as alarms."""
        alarms: list[Alarm] = []
        events = self._pending_events[:]
        del self._pending_events[: len(events)]
        for ev in events:
            self.ctx.event(ev.kind.value, ev.message, axis=ev.axis, code=ev.code)
            if ev.kind in ALARM_EVENTS or (ev.kind is EventKind.BUS and ev.error is not None):
                alarms.append(Alarm("drive_event", ev.message, ev.axis, ev.code))
        return alarms

    def monitor(self, cycle: Cycle, stats: EngineStats) -> list[Alarm]:
        """Loop timing, following errors, soft limits and the sync error."""
        ctx = self.ctx
        alarms = ctx.monitors.loop(stats.consecutive_overruns, cycle.skipped)
        if cycle.skipped:
            ctx.event("skip", f"{cycle.skipped} late periods skipped")
        alarms += self._check_following_and_limits()
        alarms += self._check_dry_run()
        if ctx.coupling.state is CouplingState.DISENGAGED:
            self.sync_error_um = 0.0
            return alarms
        ax = ctx.axes
        b, c = ax["B"], ax["C"]
        y = ax["Y"].act_counts if "Y" in ax else 0
        err_counts = ctx.coupling.error_counts(c.act_counts, b.act_counts, y, ax["Z"].act_counts)
        err_deg = err_counts / abs(c.per_unit) * (1 if c.per_unit > 0 else -1)
        cutting = ctx.phase == "cut" and ctx.coupling.state is CouplingState.ENGAGED
        alarms += ctx.monitors.sync_error(err_deg, engaged=True, cutting=cutting, stopping=ctx.stopping)
        self.sync_error_um = err_deg * ctx.monitors.um_per_table_deg()
        self.sync_all_um.append(self.sync_error_um)
        if cutting and ctx.monitors.in_sync:
            self.sync_cut_um.append(self.sync_error_um)
        return alarms

    def _check_dry_run(self) -> list[Alarm]:
        """A dry run never brings X inside the clearance position (``X_touch + clearance``):
        by construction of its plan, and checked here every cycle as an invariant."""
        ctx = self.ctx
        if not ctx.plan.dry_run or not ctx.limits_armed or self._dry_run_alarmed:
            return []
        x = ctx.axes["X"]
        safe = ctx.plan.x_touch + ctx.job.clearance_mm - DRY_RUN_TOL_MM
        worst = min(x.act, x.to_units(x.cmd_counts))
        if worst >= safe:
            return []
        self._dry_run_alarmed = True
        return [
            Alarm(
                "dry_run",
                f"dry run: X at {worst:.3f} mm is inside the clearance position "
                f"{safe + DRY_RUN_TOL_MM:.3f} mm",
                "X",
            )
        ]

    def _check_following_and_limits(self) -> list[Alarm]:
        ctx = self.ctx
        out: list[Alarm] = []
        mon = ctx.monitors
        half_coarse = mon.coarse_um / 2
        for a in ctx.axes.values():
            cfg = a.config
            if ctx.limits_armed and a.actuals is not None and a.letter not in ("B", "C"):
                out += mon.limits(a.letter, a.act, cfg.min_position, cfg.max_position, cfg.unit)
            prev = a.cmd_counts  # the command sent last cycle: what these actuals answer
            if (
                ctx.phase in ("start", "enable", "reference")
                or not a.drive.is_enabled
                or a.mode is not Mode.CSP
                or a.drive.state is not Lifecycle.ACTIVE
            ):
                continue
            if ctx.stopping and a.letter in ("B", "C"):
                continue  # the stop's own sync error supervision applies
            if a.estimated:
                continue  # no fresh actuals: the data-age monitor applies, not a following error
            err = a.to_units(prev - a.act_counts)
            if a.letter == "C":
                out += mon.following("C", err * mon.um_per_table_deg(), half_coarse, "µm at the pitch circle")
            elif a.letter == "B":
                out += mon.following(
                    "B", err * ctx.plan.k_b * mon.um_per_table_deg(), mon.coarse_um, "µm at the pitch circle"
                )
            else:
                out += mon.following(a.letter, err, mon.following_limit, cfg.unit)
        return out
