"""The status snapshot: the one thing HMIs read.

The cycle thread builds it (:func:`snapshot`) and publishes it by swapping one reference;
readers take that reference and copy it, so a reader never blocks the cycle and never sees
a half-built snapshot.  Axis positions and velocities are in the axis's unit (deg, mm) and
per second.  The JSON keys (more may be added)::

    state, job, part, parts, cut, pass_fraction, coupled, sync_error_um,
    sync_error_rms_um, axes{L: position, velocity, enabled, fault}, overrides{feed, hob},
    alarms, prompt, time_left_s, last_result, t_s, cycle, referenced, part_times_s,
    engine{cycles, overruns, skipped_periods, max_late_ms}
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

from .state import State

RMS_WINDOW_S = 1.0  #: the sync error's RMS is taken over this last stretch of machine time
ALARMS_SHOWN = 10  #: the newest alarms in a snapshot


class SyncWindow:
    """The sync error of the last :data:`RMS_WINDOW_S` of cycles."""

    def __init__(self, cycle_s: float):
        self.values: deque[float] = deque(maxlen=max(1, round(RMS_WINDOW_S / cycle_s)))

    def add(self, e_um: float) -> None:
        self.values.append(e_um)

    @property
    def rms_um(self) -> float:
        if not self.values:
            return 0.0
        return math.sqrt(sum(v * v for v in self.values) / len(self.values))


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def snapshot(ctl: Any, state: State, sync_window: SyncWindow) -> dict[str, Any]:
    """The snapshot of the controller ``ctl`` now (cycle thread only)."""
    runner = ctl.runner
    ctx = runner.ctx if runner is not None else None
    axes: dict[str, Any] = {}
    for letter, a in ctl.rt.axes.items():
        known = ctx is not None and letter in ctx.referenced
        axes[letter] = {
            "position": _finite(a.act) if known else None,
            "velocity": _finite(a.act_vel),
            "enabled": a.drive.is_enabled,
            "fault": str(a.drive.fault) if a.drive.fault is not None else None,
        }
    job = runner.job if runner is not None else None
    out: dict[str, Any] = {
        "state": state.value,
        "job": (job.name or job.file) if job is not None else None,
        "part": ctx.part + 1 if ctx else 0,
        "parts": job.parts if job else 0,
        "cut": ctx.cut_index if ctx else -1,
        "pass_fraction": ctx.face_fraction if ctx else 0.0,
        "coupled": bool(ctx and ctx.coupling.state.value != 0),
        "sync_error_um": runner.sync_error_um if runner else 0.0,
        "sync_error_rms_um": sync_window.rms_um,
        "axes": axes,
        "overrides": {"feed": ctx.feed_override if ctx else 1.0, "hob": ctx.hob_override if ctx else 1.0},
        "alarms": [al.message for al in (runner.alarms[-ALARMS_SHOWN:] if runner else [])],
        # only while the machine waits for it (a stop leaves the run's last prompt behind)
        "prompt": ctx.prompt.to_json() if ctx and ctx.prompt and state is State.AWAITING else None,
        "time_left_s": ctx.time_left_s if ctx else 0.0,
        "last_result": ctl.last_result,
        "t_s": ctl.machine_time_s,
        "cycle": ctl.cycles,
        "referenced": bool(ctx and ctx.limits_armed),
        "part_times_s": list(ctx.part_times_s) if ctx else [],
        "engine": _engine(ctl.engine),
    }
    return out


def _engine(engine: Any) -> dict[str, Any]:
    """The cycle's health: executed cycles, overruns, skipped periods, the worst lateness."""
    st = engine.stats if engine is not None else None
    if st is None:
        return {"cycles": 0, "overruns": 0, "skipped_periods": 0, "max_late_ms": 0.0}
    return {
        "cycles": st.cycles,
        "overruns": st.overruns,
        "skipped_periods": st.skipped_periods,
        "max_late_ms": st.max_late_s * 1e3,
    }


class EventLog:
    """The controller's bounded event log with sequence numbers: the cycle appends, readers
    (the SSE stream, the terminal) take what is newer than the last they saw.  Each entry
    gets its ``seq`` and the wall-clock time it was logged (``time_unix_s``, for the HMI's
    alarm list; ``t_s`` is the machine time)."""

    def __init__(self, size: int):
        self._lock = threading.Lock()
        self._events: deque[dict[str, Any]] = deque(maxlen=size)
        self.latest = 0  #: the newest event's sequence number (0: none yet)

    def append(self, entry: dict[str, Any]) -> None:
        with self._lock:
            self.latest += 1
            self._events.append({**entry, "seq": self.latest, "time_unix_s": time.time()})

    def since(self, seq: int) -> list[dict[str, Any]]:
        """The events with a sequence number above ``seq`` (the oldest may have gone)."""
        newer: list[dict[str, Any]] = []
        with self._lock:  # from the newest back: a reader costs the cycle O(new events)
            for e in reversed(self._events):
                if e["seq"] <= seq:
                    break
                newer.append(e)
        newer.reverse()
        return newer
