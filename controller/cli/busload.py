"""``hobsync busload MACHINE [--cycle-ms MS]``: does the machine's CAN traffic fit its
bitrate (:mod:`hobsync.controller.busload`)?  Exit 1 when a bus does not fit."""

from __future__ import annotations

from typing import Any

from .common import EXIT_FAULT, EXIT_OK, console


def register(sub: Any) -> None:
    """``hobsync busload MACHINE.toml [--cycle-ms MS]``."""
    p = sub.add_parser("busload", help="CAN bus load of a machine profile (worst-case bit stuffing)")
    p.add_argument("machine", help="machine profile (path or built-in name)")
    p.add_argument("--cycle-ms", type=float, help="evaluate at this cycle instead of the profile's")
    p.set_defaults(handler=_cmd_busload)


def _cmd_busload(args: Any) -> int:
    from rich.table import Table

    from hobsync.controller.busload import MAX_LOAD, bus_loads
    from hobsync.controller.config.profiles import load_machine, resolve_path

    machine = load_machine(resolve_path(args.machine, "machines"))
    loads = bus_loads(machine, None if args.cycle_ms is None else args.cycle_ms / 1000.0)
    t = Table(title=f"Bus load: {machine.name} (ceiling {MAX_LOAD:.0%}, worst-case stuffing)")
    for col in (
        "bus",
        "bitrate",
        "cycle",
        "axes",
        "frames/cycle",
        "nominal",
        "worst case",
        "fits",
        "shortest cycle",
    ):
        t.add_column(col, justify="right")
    for b in loads:
        t.add_row(
            b.bus,
            f"{b.bitrate_bps / 1e6:g} Mbit/s",
            f"{b.cycle_s * 1e3:g} ms",
            str(b.axes),
            f"{b.frames_per_cycle:.2f}",
            f"{b.load_nominal:.0%}",
            f"{b.load_worst:.0%}",
            "yes" if b.fits else "NO",
            f"{b.shortest_cycle_s * 1e3:.2f} ms",
        )
    console().print(t)
    return EXIT_OK if all(b.fits for b in loads) else EXIT_FAULT
