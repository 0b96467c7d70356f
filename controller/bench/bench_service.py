"""The service under readers: the cycle's overruns on the wall clock with and without 20
concurrent status readers and an SSE client, measured side by side in one run.

``hobsync serve --realtime`` (the wall clock, the embedded simulators) runs as its own
process on a loopback port.  The machine is the built-in one with a longer cycle
(``cycle_ms``, 8 ms as in the wall-clock tests: a 2 ms Python cycle with five in-process
simulators does not keep its deadlines on a 2-core host even alone), and with monitor
windows that count late cycles instead of stopping for them.

Three times, in a fresh service process each, the main job is started and, once the axes
are referenced, a window of ``window_s`` seconds of the job (approach and cut) is measured:

1. with nobody reading;
2. with :data:`READERS` threads polling ``/api/status`` at :data:`HMI_POLL_HZ` each (twenty
   HMIs) and one client on ``/api/events``;
3. with the same readers reading as fast as they are answered (the worst case).

For each window: the cycles, overruns and skipped periods the engine counted (from the
status snapshot), the service's CPU time (``/proc/PID/stat``), the status reads served and
the SSE snapshots received.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections import deque
from pathlib import Path
from typing import Any

READERS = 20
START_ATTEMPTS = 3  #: a window's job may be started this often (see ``run``)
HMI_POLL_HZ = 10.0  #: the middle window: each reader polls at this rate, as an HMI does
LISTENING = re.compile(r"listening on (http://127\.0\.0\.1:\d+)")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _call(url: str, method: str = "GET", body: Any = None) -> Any:
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, method=method, headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as exc:  # the service's answer says why
        raise RuntimeError(f"{method} {url}: {exc.code} {exc.read().decode(errors='replace')}") from exc


def _wait(url: str, cond: Any, timeout_s: float = 180.0) -> dict[str, Any]:
    t_end = time.monotonic() + timeout_s
    st: dict[str, Any] = {}
    while time.monotonic() < t_end:
        st = _call(url + "/api/status")
        if cond(st):
            return st
        if st.get("state") in ("fault", "estop"):
            break
        time.sleep(0.05)
    result = st.get("last_result") or {}
    raise TimeoutError(f"the service did not get there: {st.get('state')}, {result.get('stop_reason')}")


def _window(
    url: str, pid: int, window_s: float, readers: bool, read_hz: float | None = None
) -> dict[str, Any]:
    stop = threading.Event()
    reads = [0]
    sse = [0]

    def reader() -> None:
        period = 1.0 / read_hz if read_hz else 0.0
        t_next = time.monotonic()
        while not stop.is_set():
            try:
                _call(url + "/api/status")
            except OSError:  # the service went (the run's end reports it)
                return
            reads[0] += 1
            if period:  # an HMI's poll: read_hz per reader
                t_next += period
                time.sleep(max(0.0, t_next - time.monotonic()))

    def events() -> None:
        with contextlib.suppress(OSError), urllib.request.urlopen(url + "/api/events", timeout=30) as r:
            for raw in r:
                if stop.is_set():
                    return
                if raw.startswith(b"event: status"):
                    sse[0] += 1

    threads = [threading.Thread(target=reader, daemon=True) for _ in range(READERS if readers else 0)]
    if readers:
        threads.append(threading.Thread(target=events, daemon=True))
    _call(url + "/api/cycle/start", "POST", {"unattended": True})
    _wait(url, lambda s: s["state"] == "running" and s["referenced"])  # homed (the first time)
    for t in threads:
        t.start()
    a = _call(url + "/api/status")["engine"]
    c0, t0 = _cpu_s(pid), time.monotonic()
    r0, s0 = reads[0], sse[0]
    time.sleep(window_s)
    end = _call(url + "/api/status")
    b = end["engine"]
    cpu, wall = _cpu_s(pid) - c0, time.monotonic() - t0
    r1, s1 = reads[0], sse[0]
    stop.set()
    if end["state"] in ("running", "hold", "awaiting"):
        _call(url + "/api/cycle/stop", "POST")
    _wait(url, lambda s: s["state"] in ("ready", "idle", "fault"))
    if end["state"] == "fault":  # the next window homes again
        _call(url + "/api/reset", "POST")
        _wait(url, lambda s: s["state"] in ("idle", "ready"))
    for t in threads:
        t.join(timeout=10)
    return {
        "window_s": wall,
        "cycles": b["cycles"] - a["cycles"],
        "overruns": b["overruns"] - a["overruns"],
        "skipped_periods": b["skipped_periods"] - a["skipped_periods"],
        "service_cpu_s": cpu,
        "service_cpu_share": cpu / wall,
        "status_reads_per_s": (r1 - r0) / wall,
        "sse_snapshots_per_s": (s1 - s0) / wall,
        "state_at_end": end["state"],  #: running: the job ran through the window
        "stop_reason": (end["last_result"] or {}).get("stop_reason") if end["state"] == "fault" else None,
    }


MACHINE = """\
# the built-in machine on the wall clock for the service benchmark: a {cycle_ms} ms cycle
# and windows wide enough that a late cycle is counted, not stopped for (a skipped period
# moves the command on by two periods while an in-process simulator steps one: a following
# error of v * period, 0.4 mm for X at 50 mm/s and 8 ms)
[machine]
extends = "generic-5axis-sim"
name = "bench-wallclock-{cycle_ms}ms"
cycle_ms = {cycle_ms}

[monitor]
sync_fine_um = 500.0
sync_coarse_um = 8000.0
sync_retract_um = 10000.0
max_data_age_cycles = 10
max_overruns = 1000
following_error_mm = 5.0
"""
JOB = """\
[job]
extends = "example-quick"
name = "bench service"
machine = "machine.toml"
"""


def _serve_one_window(tmp: Path, window_s: float, readers: bool, read_hz: float | None) -> dict[str, Any]:
    """A fresh service process, the job loaded, one window measured, the service stopped:
    every window starts from the same machine (homed from power-on)."""
    cmd = [sys.executable, "-m", "hobsync.controller", "serve", "--realtime", "--listen", "127.0.0.1:0"]
    cmd += ["--machine", str(tmp / "machine.toml"), "--records", str(tmp)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        m = LISTENING.search(first)
        if m is None:
            raise RuntimeError(f"the service did not start: {first}{proc.stdout.read()[:2000]}")
        tail: deque[str] = deque(maxlen=40)  # the service's last lines, for the error
        threading.Thread(target=lambda: tail.extend(proc.stdout or ()), daemon=True).start()
        url = m.group(1)
        try:
            _call(url + "/api/job", "POST", {"job": str(tmp / "job.toml")})
            _wait(url, lambda s: s["job"] is not None)
            return _window(url, proc.pid, window_s, readers=readers, read_hz=read_hz)
        except (OSError, TimeoutError, RuntimeError) as exc:
            time.sleep(0.5)
            raise RuntimeError(f"{exc!r}; the service (exit {proc.poll()}) said: {''.join(tail)}") from exc
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()


def run(window_s: float = 10.0, cycle_ms: float = 8.0) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="hobsync-bench-service-"))
    (tmp / "machine.toml").write_text(MACHINE.format(cycle_ms=cycle_ms), encoding="utf-8")
    (tmp / "job.toml").write_text(JOB, encoding="utf-8")
    retries: list[str] = []

    def measured(readers: bool, read_hz: float | None) -> dict[str, Any]:
        # a wall-clock hiccup can stop the job while it homes and approaches, before the
        # window (and so before any reader) starts: that start is tried again, and said
        for _attempt in range(START_ATTEMPTS - 1):
            try:
                return _serve_one_window(tmp, window_s, readers, read_hz)
            except RuntimeError as exc:
                if "did not get there" not in str(exc):
                    raise
                retries.append(str(exc).split("; the service")[0])
        return _serve_one_window(tmp, window_s, readers, read_hz)

    try:
        alone = measured(False, None)
        polling = measured(True, HMI_POLL_HZ)
        loaded = measured(True, None)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "cycle_ms": cycle_ms,
        "alone": alone,
        "with_polling_readers": polling,
        "with_readers": loaded,
        "readers": READERS,
        "poll_hz": HMI_POLL_HZ,
        "starts_tried_again": len(retries),  #: jobs stopped before their window began
        "why_tried_again": "; ".join(retries) or None,
        "overrun_share_alone": alone["overruns"] / max(alone["cycles"], 1),
        "overrun_share_with_polling_readers": polling["overruns"] / max(polling["cycles"], 1),
        "overrun_share_with_readers": loaded["overruns"] / max(loaded["cycles"], 1),
        "cpu_ratio_with_over_without": loaded["service_cpu_s"] / alone["service_cpu_s"]
        if alone["service_cpu_s"]
        else float("inf"),
    }
