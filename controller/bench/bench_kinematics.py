"""Benchmarks of the kinematics core: setup sheet time, EGB compute per cycle.

Run: ``python -m hobsync.controller.bench.bench_kinematics``.  Wall-clock figures, so not
a test; the report says on which machine they were taken.
"""

from __future__ import annotations

import platform
import statistics
import time
from fractions import Fraction
from typing import Any

from hobsync.controller.bench import durations_s
from hobsync.controller.config.profiles import builtin_dir, load_job
from hobsync.controller.kinematics.egb import AxisScale, ElectronicGearbox
from hobsync.controller.kinematics.setup_sheet import setup_sheet


def run(repeats: int = 200, egb_cycles: int = 200_000) -> dict[str, Any]:
    job = load_job(builtin_dir("jobs") / "example-helical-rh.toml")
    sheet_s = durations_s(
        lambda: setup_sheet(job.gear, job.hob, method=job.method, feed=job.feed_direction), repeats
    )
    load_s = durations_s(
        lambda: load_job(builtin_dir("jobs") / "example-helical-rh.toml"), max(20, repeats // 10)
    )
    from hobsync.controller.kinematics.hobbing import hobbing_relation

    rel = hobbing_relation(job.gear, job.hob)
    egb = ElectronicGearbox.from_relation(
        rel,
        b=AxisScale.rotary_axis(1 << 20),
        c=AxisScale.rotary_axis(1 << 20, 90, 1),
        y=AxisScale.linear_axis(1 << 20, Fraction(5)),
        z=AxisScale.linear_axis(1 << 20, Fraction(10)),
    )
    b = 10**12
    t0 = time.perf_counter()
    for k in range(egb_cycles):
        egb.follower_counts(b + k * 1747, 12345 + k, -987654 - k)
    egb_us = (time.perf_counter() - t0) / egb_cycles * 1e6
    return {
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}",
        "setup_sheet_ms_median": statistics.median(sheet_s) * 1e3,
        "setup_sheet_ms_p99": sorted(sheet_s)[int(0.99 * (len(sheet_s) - 1))] * 1e3,
        "job_load_and_validate_ms_median": statistics.median(load_s) * 1e3,
        "egb_us_per_cycle_per_follower": egb_us,
        "egb_at_hob_counts": b,
    }


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")
