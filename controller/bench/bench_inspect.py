"""Benchmark: inspecting a typical job record (one cut, 30 teeth, 20 mm face).

``run()`` builds an ideal one-cut record of the built-in right-hand helical gear (m_n 2,
z 30, beta 20 deg, b 20 mm) and single-start hob with the synthetic generator (finishing
feed 1 mm/rev, 500 rpm, 2 ms cycle), writes and reads it back as a record, and times
``inspect_record`` at the default resolution.  Wall-clock belongs here, not in a test.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from hobsync.controller.config.profiles import builtin_dir, load_gear, load_hob
from hobsync.controller.inspect import InspectionParams, inspect_record
from hobsync.controller.inspect import synthetic as sy
from hobsync.controller.record.format import write_record


def run(
    gear: str = "helical-rh-m2-z30-b20",
    hob: str = "hob-m2-1start-rh",
    feed_mm_per_rev: float = 1.0,
    params: InspectionParams | None = None,
) -> dict[str, Any]:
    """Time one inspection; returns the figures (seconds, sizes, the result's headline)."""
    g = load_gear(builtin_dir("gears") / f"{gear}.toml")
    h = load_hob(builtin_dir("hobs") / f"{hob}.toml")
    t0 = time.perf_counter()
    arrays, meta = sy.ideal_record(g, h, sy.PassSpec(feed_mm_per_rev=feed_mm_per_rev))
    t_gen = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        path = write_record(Path(tmp) / "bench", arrays, meta)
        t1 = time.perf_counter()
        ins = inspect_record(path, params or InspectionParams())
        t_inspect = time.perf_counter() - t1
    s = ins.measurement.summary()
    acc = ins.measurement.accounting
    return {
        "name": "inspection time per gear",
        "gear": gear,
        "hob": hob,
        "record_samples": int(arrays["t_s"].size),
        "record_duration_s": float(arrays["t_s"][-1]),
        "generate_s": t_gen,
        "inspect_s": t_inspect,
        "rings": acc["rings"],
        "thread_passages": acc["passages"],
        "flank_crossings": acc["flank_crossings"],
        "cpu_count": os.cpu_count(),
        "teeth": s["teeth"],
        "hand": s["hand"],
        "helix_angle_deg": s["helix_angle_deg"],
        "iso1328_class": ins.overall_class,
        "worst_um": s["worst"],
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2, default=float))
