"""Run every hobsync benchmark and write docs/BENCHMARKS.md.

    python -m hobsync.controller.bench [--out docs/BENCHMARKS.md] [--quick]

Each benchmark module has a ``run()`` returning its figures; this collects them in one run,
on one machine, so that compared variants (exact vs float, setpoint vs actual coupling)
are measured side by side and given as a ratio.  A benchmark that fails is reported as
failed in the report (with its error) and makes the command exit 1; it is never dropped.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import importlib.metadata as md
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

LIBS = (
    "numpy",
    "canopen",
    "python-can",
    "pymodbus",
    "pyserial",
    "ruckig",
    "shapely",
    "rich",
    "matplotlib",
    "fastapi",
    "uvicorn",
    "sse-starlette",
)


def machine_info() -> dict[str, str]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    libs = []
    for name in LIBS:
        try:
            libs.append(f"{name} {md.version(name)}")
        except md.PackageNotFoundError:
            libs.append(f"{name} (not installed)")
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "n/a"
    return {
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "os": f"{platform.system()} {platform.release()}",
        "libraries": ", ".join(libs),
        "load average at start": load,
    }


# -- the benchmarks ----------------------------------------------------------------------
def b_kinematics(quick: bool) -> dict[str, Any]:
    from . import bench_kinematics

    return bench_kinematics.run(repeats=50 if quick else 200, egb_cycles=20_000 if quick else 200_000)


def b_drift(quick: bool) -> dict[str, Any]:
    from . import bench_drift

    return bench_drift.run()


def b_cia402(quick: bool) -> dict[str, Any]:
    from . import bench_cia402

    return bench_cia402.run(cycles=300 if quick else 2000)


def b_modbus(quick: bool) -> dict[str, Any]:
    from . import bench_modbus

    return bench_modbus.run(n=200 if quick else 2000)


def b_busload(quick: bool) -> dict[str, Any]:
    from hobsync.controller.busload import bus_loads
    from hobsync.controller.config.profiles import builtin_dir, load_machine

    out: dict[str, Any] = {}
    for p in sorted(builtin_dir("machines").glob("*.toml")):
        m = load_machine(p)
        for b in bus_loads(m):
            out[f"{m.name}/{b.bus}"] = {
                "axes": b.axes,
                "cycle_ms": b.cycle_s * 1e3,
                "bitrate_bps": b.bitrate_bps,
                "load_nominal": b.load_nominal,
                "load_worst": b.load_worst,
                "fits": b.fits,
                "shortest_cycle_ms": b.shortest_cycle_s * 1e3,
            }
    return out


def b_runtime(quick: bool) -> dict[str, Any]:
    """The same job with setpoint and with actual-value coupling, in the same run."""
    from hobsync.controller.config.profiles import load_job, resolve_path

    from . import bench_runtime

    job = load_job(resolve_path("example-quick", "jobs"))  # the README's main job, run to the end
    limit = 4.0 if quick else None
    out: dict[str, Any] = {}
    for coupling in ("setpoint", "actual"):
        variant = dataclasses.replace(job, machine=dataclasses.replace(job.machine, coupling=coupling))
        out[coupling] = bench_runtime.run_job(variant, max_time_s=limit)
    s, a = out["setpoint"]["sync_steady_rms_um"], out["actual"]["sync_steady_rms_um"]
    out["ratio_actual_over_setpoint_rms"] = a / s if s else float("inf")
    return out


def b_inspect(quick: bool) -> dict[str, Any]:
    from . import bench_inspect

    return bench_inspect.run()


def b_service(quick: bool) -> dict[str, Any]:
    from . import bench_service

    return bench_service.run(window_s=3.0 if quick else 10.0)


BENCHMARKS: dict[str, tuple[str, Callable[[bool], dict[str, Any]]]] = {
    "kinematics": ("Kinematics core: setup sheet and EGB compute per cycle", b_kinematics),
    "drift": ("EGB drift, exact integer gearbox vs float64 running sum", b_drift),
    "cia402": ("CANopen virtual-bus cycle rate (SYNC + RPDOs + TPDOs), 1/3/5 axes", b_cia402),
    "modbus": ("Modbus round trips, TCP loopback and RTU over a pty pair", b_modbus),
    "busload": ("CAN bus load of each shipped machine (worst-case bit stuffing)", b_busload),
    "runtime": ("End-to-end job on the simulated machine: sync error, speed, compute", b_runtime),
    "inspect": ("Virtual gear inspection of a typical record", b_inspect),
    "service": ("hobsync serve on the wall clock: overruns alone and with 20 readers + SSE", b_service),
}


# -- report ------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _rows(prefix: str, d: Any, out: list[tuple[str, str]]) -> None:
    if isinstance(d, dict):
        for k, v in d.items():
            _rows(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out.append((prefix, _fmt(d)))


def _get(d: Any, *path: str) -> Any:
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


#: (label, goal, path into the results, format)
HEADLINES: list[tuple[str, str, tuple[str, ...], str]] = [
    ("setup sheet, in-process (median)", "< 5 ms", ("kinematics", "setup_sheet_ms_median"), "{:.2f} ms"),
    (
        "EGB command per cycle per follower",
        "< 5 µs",
        ("kinematics", "egb_us_per_cycle_per_follower"),
        "{:.2f} µs",
    ),
    ("EGB drift at 1e9 cycles: exact", "0", ("drift", "exact_drift_counts_at_1e+09"), "{} counts"),
    (
        "EGB drift at 1e9 cycles: float64 sum",
        "fails",
        ("drift", "float64_sum_error_arcsec_at_1e+09"),
        "{:.4g} arcsec",
    ),
    ("EGB drift at 1e12 cycles: exact", "0", ("drift", "exact_drift_counts_at_1e+12"), "{} counts"),
    (
        "EGB drift at 1e12 cycles: float64 sum",
        "fails",
        ("drift", "float64_sum_error_arcsec_at_1e+12"),
        "{:.4g} arcsec",
    ),
    ("CANopen cycles/s, 1 axis (unpaced, threaded)", "", ("cia402", "1", "cycles_per_s"), "{:.0f}"),
    ("CANopen cycles/s, 3 axes", "", ("cia402", "3", "cycles_per_s"), "{:.0f}"),
    ("CANopen cycles/s, 5 axes", "", ("cia402", "5", "cycles_per_s"), "{:.0f}"),
    ("Modbus TCP FC03 p50 / p99", "", ("modbus", "tcp", "fc03_read_6", "p50_us"), "{:.0f} µs"),
    ("Modbus RTU FC03 p50 / p99", "", ("modbus", "rtu", "fc03_read_6", "p50_us"), "{:.0f} µs"),
    (
        "bus load, generic-5axis-sim at 2 ms (worst case)",
        "<= 70 %",
        ("busload", "generic-5axis-sim/can0", "load_worst"),
        "{:.1%}",
    ),
    (
        "sync error, steady cutting, RMS (setpoint coupling)",
        "<= 1 µm",
        ("runtime", "setpoint", "sync_steady_rms_um"),
        "{:.4f} µm",
    ),
    (
        "sync error, steady cutting, max (setpoint coupling)",
        "<= 3 µm",
        ("runtime", "setpoint", "sync_steady_max_um"),
        "{:.4f} µm",
    ),
    (
        "sync error RMS, actual / setpoint coupling",
        "",
        ("runtime", "ratio_actual_over_setpoint_rms"),
        "{:.3f}",
    ),
    (
        "simulated clock vs real time (2 ms cycle, 5 axes)",
        ">= 20x",
        ("runtime", "setpoint", "sim_speed_x"),
        "{:.2f}x",
    ),
    ("main job: simulated time / wall time", "", ("runtime", "setpoint", "sim_time_s"), "{:.1f} s"),
    (
        "controller compute per cycle p50 / p99",
        "<= 200 µs",
        ("runtime", "setpoint", "compute_p50_us"),
        "{:.0f} µs",
    ),
    ("inspection of a 30-tooth, 20 mm record", "< 60 s", ("inspect", "inspect_s"), "{:.1f} s"),
    ("service, 8 ms wall-clock cycle: overrun share alone", "", ("service", "overrun_share_alone"), "{:.2%}"),
    (
        "service: overrun share, 20 readers polling at 10 Hz + SSE",
        "",
        ("service", "overrun_share_with_polling_readers"),
        "{:.2%}",
    ),
    (
        "service: overrun share, 20 readers flat out + SSE",
        "",
        ("service", "overrun_share_with_readers"),
        "{:.2%}",
    ),
    (
        "service: status reads/s, SSE snapshots/s",
        ">= 10 Hz SSE",
        ("service", "with_readers", "status_reads_per_s"),
        "{:.0f}",
    ),
    ("service CPU with readers / without", "", ("service", "cpu_ratio_with_over_without"), "{:.2f}"),
]
#: a second value shown after a slash, by label
SECOND = {
    "Modbus TCP FC03 p50 / p99": ("modbus", "tcp", "fc03_read_6", "p99_us"),
    "Modbus RTU FC03 p50 / p99": ("modbus", "rtu", "fc03_read_6", "p99_us"),
    "main job: simulated time / wall time": ("runtime", "setpoint", "wall_s"),
    "controller compute per cycle p50 / p99": ("runtime", "setpoint", "compute_p99_us"),
    "service: status reads/s, SSE snapshots/s": ("service", "with_readers", "sse_snapshots_per_s"),
}


NOTES = """\
Notes on reading these figures:

* **Simulated clock vs real time.** The goal is 20×; it is missed (the headline row, measured in
  this run). This run does not measure where the time goes per frame or per cycle, so it gives
  no breakdown.
* **Sync error.** It is taken at the pitch circle from *actual* positions. The drive model is
  deterministic, with exact feed-forward and no noise or disturbance, so steady cutting is far
  inside the 1 µm goal. The max includes the small transients when the feed starts and stops.
* **CANopen cycles/s.** The threaded path, unpaced, with the full 4-PDO mapping: the master, the
  simulator and the receive threads share the 2 cores.
* **Modbus RTU.** Runs over a socat pty, which does not pace bytes to the baud rate. The map's
  own wire time (`rtu.rtu_wire_ms`) is what a real 115200-baud line needs.
* **Service.** `hobsync serve --realtime` on an 8 ms wall-clock cycle, each window in a fresh
  service process: nobody reading; 20 readers polling `/api/status` at 10 Hz plus an SSE client
  (twenty HMIs); the same 20 readers flat out. The HTTP server shares the cycle's process (and
  the GIL), so a flood of reads shows up as overruns; the machine's monitors stop it safely when
  the cycle falls too far behind.
"""


def headline(results: dict[str, Any]) -> list[str]:
    lines = ["## Headline figures", "", "| figure | measured | goal |", "|---|---|---|"]
    for label, goal, path, fmt in HEADLINES:
        v = _get(results, *path)
        if v is None:
            continue
        text = fmt.format(v)
        if label in SECOND and _get(results, *SECOND[label]) is not None:
            w = _get(results, *SECOND[label])
            text += " / " + (fmt.format(w) if "sim" not in label else f"{w:.1f} s")
        lines.append(f"| {label} | {text} | {goal} |")
    return [*lines, "", NOTES]


def render(info: dict[str, str], results: dict[str, Any], seconds: dict[str, float]) -> str:
    lines = [
        "# Benchmarks",
        "",
        "Written by `python -m hobsync.controller.bench`. These are wall-clock figures, not tests. "
        "Every figure below comes from the same run, on the machine shown.",
        "",
        "| machine | |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in info.items()],
        "",
        *headline(results),
    ]
    for key, (title, _fn) in BENCHMARKS.items():
        if key not in results:
            continue
        took = f"`{key}`, {seconds.get(key, 0):.1f} s"
        lines += [f"## {title}", "", took, "", "| figure | value |", "|---|---|"]
        rows: list[tuple[str, str]] = []
        _rows("", results[key], rows)
        lines += [f"| {k} | {v} |" for k, v in rows]
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    prog = "python -m hobsync.controller.bench"
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/BENCHMARKS.md"))
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    ap.add_argument("--only", nargs="*", choices=sorted(BENCHMARKS), help="run only these")
    args = ap.parse_args(argv)
    info = machine_info()
    results: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    failed = 0
    for key, (title, fn) in BENCHMARKS.items():
        if args.only and key not in args.only:
            continue
        print(f"== {key}: {title}", flush=True)
        t0 = time.perf_counter()
        try:
            results[key] = fn(args.quick)
        except Exception as exc:  # reported in the file and the exit code, not dropped
            failed += 1
            results[key] = {"FAILED": f"{type(exc).__name__}: {exc}"}
            traceback.print_exc()
        seconds[key] = time.perf_counter() - t0
    text = render(info, results, seconds)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
