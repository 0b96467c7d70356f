"""Soak: 20 concurrent status readers and an SSE client against the service while it cuts a
job (bounded: one job of about 8 s of machine time, paced to the wall clock).

Asserted: every request answered 200 with a whole snapshot, every reader was served all
along, the SSE client kept getting snapshots at >= 10 Hz, and the job completed with its
sync error in the fine window, its cycle undisturbed by the readers (the engine counts no
skipped period).  The wall-clock figures (the cycle's overruns on the wall clock with and
without the readers, the service's CPU time) are the benchmark's
(``python -m hobsync.controller.bench``, docs/BENCHMARKS.md), not asserted here.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from pathlib import Path

import httpx

from tests.helpers.runtime import DATA
from tests.helpers.service import start_service

READERS = 20
JOB = DATA / "spur.toml"


def test_twenty_readers_and_an_sse_client_alongside_the_cycle(tmp_path: Path) -> None:
    svc = start_service("--machine", str(DATA / "test-5axis-sim.toml"), "--records", str(tmp_path))
    stop = threading.Event()
    counts = [0] * READERS
    errors: list[str] = []
    sse_times: list[float] = []

    def reader(k: int) -> None:
        with httpx.Client(timeout=10.0) as c:
            while not stop.is_set():
                try:
                    r = c.get(svc.url + "/api/status")
                    st = r.json()
                    if r.status_code != 200 or "state" not in st or "axes" not in st:
                        errors.append(f"reader {k}: {r.status_code} {r.text[:200]}")
                    counts[k] += 1
                except Exception as exc:
                    errors.append(f"reader {k}: {exc!r}")

    def sse() -> None:
        with httpx.Client(timeout=10.0) as c, c.stream("GET", svc.url + "/api/events") as r:
            event = None
            for line in r.iter_lines():
                if stop.is_set():
                    return
                if line.startswith("event:"):
                    event = line.split(":", 1)[1].strip()
                elif line.startswith("data:") and event == "status":
                    json.loads(line[5:])
                    sse_times.append(time.monotonic())

    threads = [threading.Thread(target=reader, args=(k,), daemon=True) for k in range(READERS)]
    threads.append(threading.Thread(target=sse, daemon=True))
    try:
        for t in threads:
            t.start()
        assert svc.post("/api/job", {"job": str(JOB)}).status_code == 200
        svc.wait(lambda s: s["job"] is not None)
        assert svc.post("/api/cycle/start", {"unattended": True}).status_code == 200
        t0 = time.monotonic()
        st = svc.wait(
            lambda s: s["last_result"] is not None and s["state"] in ("ready", "idle"), timeout_s=120
        )
        wall_s = time.monotonic() - t0
        before = list(counts)
        time.sleep(0.5)  # the readers are still being served at the end
        after = list(counts)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=15)
        code = svc.stop()
    assert code == 0
    assert errors == []
    assert all(b > a for a, b in zip(before, after, strict=True)), "a reader starved"
    assert min(counts) > 20
    gaps = [b - a for a, b in itertools.pairwise(sse_times)]
    rate_hz = (len(sse_times) - 1) / (sse_times[-1] - sse_times[0])
    assert rate_hz >= 10.0, rate_hz
    assert max(gaps) < 1.0, "the stream stalled"
    assert st["last_result"]["completed"] is True
    assert st["engine"]["skipped_periods"] == 0 and st["engine"]["overruns"] == 0  # simulated clock
    from hobsync.controller.record.recorder import load
    from hobsync.controller.record.summary import summarize_record

    arrays, meta, _ = load(st["last_result"]["record"])
    assert summarize_record(arrays, meta)["coupled"]["max_um"] < meta["machine"]["monitor"]["sync_fine_um"]
    print(
        f"soak: {sum(counts)} status reads, {READERS} readers, SSE {rate_hz:.1f} Hz, job {wall_s:.1f} s wall"
    )
