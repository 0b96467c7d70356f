"""Benchmark: Modbus round trips through hobsync's driver against its simulator.

Measures, on TCP loopback and on RTU over a socat pty pair (skipped without socat), the
wall time of one request/response through ``ModbusBus.transact`` (the driver's own path:
timeout, retry bookkeeping, answer checks) for

* ``fc03_read_6``: FC03 read of the generic map's 6 feedback registers,
* ``fc06_write_1``: FC06 write of one register (the mode register),
* ``fc16_write_2``: FC16 write of the 32-bit velocity setpoint,
* ``write_read``: FC16 setpoint + FC03 feedback, one streaming cycle's traffic,
* ``cycle``: the same through ``end_cycle`` / ``begin_cycle`` (I/O thread hand-over included),

and reports p50 / p99 / max in microseconds.  The pty does not pace bytes to the baud
rate, so RTU numbers are software overhead, not wire time (``rtu_wire_ms`` gives the wire
time the map implies at the configured baud rate).  Not a test: nothing is asserted.

    python -m hobsync.controller.bench.bench_modbus [--n 2000] [--json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

from hobsync.controller.bench import durations_s
from hobsync.drivers.base import DriveEvent, DriveSpec, Mode, Setpoint
from hobsync.drivers.modbus import ModbusPlugin
from hobsync.drivers.modbus.bus import ModbusBus
from hobsync.drivers.modbus.drive import ModbusDrive
from hobsync.drivers.modbus.objects import FC_READ_HOLDING, FC_WRITE_MULTIPLE, FC_WRITE_SINGLE
from hobsync.drivers.modbus.regmap import rtu_cycle_s
from hobsync.drivers.modbus.transport import Request
from hobsync.simulators.modbus import GENERIC_MAP, ModbusDriveSimulator, PtyPair

RTU_BAUD = 115200
TIMEOUT_CYCLE_S = 1.0


def _stats_us(samples: list[float]) -> dict[str, float]:
    s = sorted(samples)
    n = len(s)
    return {
        "p50_us": round(statistics.median(s) * 1e6, 1),
        "p99_us": round(s[min(n - 1, int(0.99 * n))] * 1e6, 1),
        "max_us": round(s[-1] * 1e6, 1),
        "n": n,
    }


def _time(fn: Callable[[], object], n: int, warmup: int = 50) -> list[float]:
    return durations_s(fn, n, warmup)


def _bench_transport(transport: str, n: int) -> dict[str, Any]:
    with ExitStack() as stack:
        if transport == "tcp":
            sim = ModbusDriveSimulator.single(tcp=("127.0.0.1", 0))
            sim.start()
            stack.callback(sim.stop)
            spec = f"tcp:127.0.0.1:{sim.port}"
        else:
            pty = stack.enter_context(PtyPair())
            sim = ModbusDriveSimulator.single(rtu=pty.a, baudrate=RTU_BAUD)
            sim.start()
            stack.callback(sim.stop)
            spec = f"rtu:{pty.b}:{RTU_BAUD}"
        bus = ModbusPlugin.create_bus(spec, {})
        assert isinstance(bus, ModbusBus)
        bus.open()
        stack.callback(bus.close)
        cycle_s = 0.02 if transport == "rtu" else 0.004
        drive = ModbusPlugin.create_drive(DriveSpec("B", 1, str(GENERIC_MAP), cycle_s), bus)
        assert isinstance(drive, ModbusDrive)
        drive.configure()
        rmap = drive.map
        events: list[DriveEvent] = []
        vt = rmap.register(rmap.control.velocity_target)
        mode = rmap.register(rmap.control.mode or "")
        read = Request(FC_READ_HOLDING, 0x0010, "bench read", count=6)
        w06 = Request(FC_WRITE_SINGLE, mode.address, "bench write mode", values=mode.encode(9))
        w16 = Request(FC_WRITE_MULTIPLE, vt.address, "bench write setpoint", values=vt.encode(1000))

        result: dict[str, Any] = {"spec": spec}
        result["fc03_read_6"] = _stats_us(_time(lambda: bus.transact(drive, read, events), n))
        result["fc06_write_1"] = _stats_us(_time(lambda: bus.transact(drive, w06, events), n))
        result["fc16_write_2"] = _stats_us(_time(lambda: bus.transact(drive, w16, events), n))

        def write_read() -> None:
            bus.transact(drive, w16, events)
            bus.transact(drive, read, events)

        result["write_read"] = _stats_us(_time(write_read, n))

        owner = object()
        drive.claim(owner)
        drive.activate(Mode.CSV)
        k = 0

        def one_cycle() -> None:
            nonlocal k
            k += 1
            drive.write(Setpoint(velocity_counts_per_s=1000), owner=owner)
            bus.end_cycle(k)
            bus.begin_cycle(k + 1, TIMEOUT_CYCLE_S)
            drive.read()

        result["cycle"] = _stats_us(_time(one_cycle, n))
        result["retries"] = len([e for e in events if e.kind.value == "retry"])
        if transport == "rtu":
            result["rtu_wire_ms"] = round(rtu_cycle_s(rmap, RTU_BAUD) * 1e3, 3)
        drive.shutdown()
        return result


def run(n: int = 2000, transports: tuple[str, ...] = ("tcp", "rtu")) -> dict[str, Any]:
    """Round-trip statistics per transport (RTU is reported as skipped without socat)."""
    out: dict[str, Any] = {"n": n}
    for t in transports:
        if t == "rtu" and shutil.which("socat") is None:
            out[t] = {"skipped": "socat is not installed"}
            continue
        out[t] = _bench_transport(t, n)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="samples per measurement")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)
    res = run(args.n)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    for t in ("tcp", "rtu"):
        r = res.get(t, {})
        if "skipped" in r:
            print(f"{t}: skipped ({r['skipped']})")
            continue
        print(f"{t} ({r['spec']}):")
        for key in ("fc03_read_6", "fc06_write_1", "fc16_write_2", "write_read", "cycle"):
            s = r[key]
            print(
                f"  {key:14s} p50 {s['p50_us']:8.1f} us  p99 {s['p99_us']:8.1f} us  max {s['max_us']:9.1f} us"
            )
        if "rtu_wire_ms" in r:
            print(
                f"  wire time of one cycle at {RTU_BAUD} baud (not paced by the pty): {r['rtu_wire_ms']} ms"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
