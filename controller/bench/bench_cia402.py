"""Benchmark: sustained SYNC + RPDO + TPDO cycles per second on python-can ``virtual``.

Master (:class:`hobsync.drivers.cia402.bus.Cia402Bus` with N drives in CSV) and the CiA 402
simulator run in this one process.  Each cycle is unpaced: ``begin_cycle`` (wait for all
TPDOs of the last SYNC) + ``read``/``write`` per axis + ``end_cycle`` (RPDOs, SYNC).  Per
axis and cycle that is 2 RPDOs + 2 TPDOs (the shipped profile) and one shared SYNC; the
simulator steps its DriveModel once per SYNC.

Figures (not asserted anywhere; wall-clock speed belongs here, not in tests):

* ``cycles_per_s``: wall-clock cycle rate;
* ``cpu_us_per_cycle``: host CPU per cycle, ``time.process_time`` (all threads of this
  process: master, its receive thread, and the simulator);
* ``master_cpu_us_per_cycle``: CPU of the cycle thread only (``time.thread_time``);
* ``missing_tpdo_cycles``: cycles with any ``age_cycles > 0``.

Run: ``python -m hobsync.controller.bench.bench_cia402 [--cycles N]``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from hobsync.drivers.base import DriveSpec, Mode, Setpoint
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.cia402.bus import Cia402Bus
from hobsync.simulators.cia402 import Cia402Simulator
from hobsync.simulators.drive_model import DriveModelParams

PROFILE = str(Path(__file__).resolve().parents[2] / "profiles" / "drives" / "hobsync-cia402.toml")
AXES = "BCZXYA"


def run_one(n_axes: int, cycles: int = 2000, cycle_s: float = 0.002, warmup: int = 100) -> dict[str, float]:
    """Figures for ``n_axes`` drives on one virtual bus."""
    spec = f"virtual:bench-{os.getpid()}-{n_axes}-{time.monotonic_ns()}"
    nodes = list(range(1, n_axes + 1))
    loose = {"drive_consumer_ms": 5000, "master_consumer_ms": 5000}
    with Cia402Simulator(spec, nodes, params=DriveModelParams.hob_spindle()) as sim:
        bus = Cia402Plugin.create_bus(spec, {})
        assert isinstance(bus, Cia402Bus)
        bus.open()
        drives = [
            Cia402Plugin.create_drive(DriveSpec(AXES[i], n, PROFILE, cycle_s, loose), bus)
            for i, n in enumerate(nodes)
        ]
        owner = object()
        for d in drives:
            d.configure()
            d.claim(owner)
            d.activate(Mode.CSV)
        missing = 0
        k = 0

        def cycle() -> bool:
            nonlocal k
            k += 1
            bus.begin_cycle(k, 0.1)
            stale = False
            for d in drives:
                a = d.read()
                stale = stale or a.age_cycles > 0
                if d.is_enabled:
                    d.write(Setpoint(velocity_counts_per_s=100_000), owner=owner)
            bus.end_cycle(k)
            return stale

        for _ in range(warmup):
            cycle()
        if not all(d.is_enabled for d in drives):
            raise RuntimeError("benchmark drives did not enable")
        t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        for _ in range(cycles):
            missing += cycle()
        wall, cpu, master = time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - m0
        for d in drives:
            d.shutdown()
        bus.close()
        sim.check()
    return {
        "axes": n_axes,
        "cycles": cycles,
        "cycles_per_s": cycles / wall,
        "cpu_us_per_cycle": cpu / cycles * 1e6,
        "master_cpu_us_per_cycle": master / cycles * 1e6,
        "missing_tpdo_cycles": missing,
    }


def run(axes: tuple[int, ...] = (1, 3, 5), cycles: int = 2000) -> dict[str, dict[str, float]]:
    """Figures for each axis count: ``{"1": {...}, "3": {...}, "5": {...}}``."""
    return {str(n): run_one(n, cycles) for n in axes}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=2000)
    args = ap.parse_args()
    print(f"{'axes':>4} {'cycles/s':>9} {'CPU µs/cycle':>13} {'master µs/cycle':>16} {'missing':>8}")
    for n, f in run(cycles=args.cycles).items():
        print(
            f"{n:>4} {f['cycles_per_s']:9.0f} {f['cpu_us_per_cycle']:13.0f} "
            f"{f['master_cpu_us_per_cycle']:16.0f} {f['missing_tpdo_cycles']:8.0f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
