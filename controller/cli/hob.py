"""``hobsync hob status|sharpened|reset HOB``: the hob state kept between runs.

The state folder (:mod:`hobsync.controller.shop.hobstate`): ``--state-dir DIR``, else
``$HOBSYNC_STATE_DIR``, else ``$XDG_STATE_HOME/hobsync`` (``~/.local/state/hobsync``).
``HOB`` is a hob profile (built-in name or path); its state is the file named like the
profile.  ``sharpened --od MM`` records a sharpening (today's date), resets the parts and
the cutting path and keeps the new outside diameter; ``reset`` forgets the hob's state
(shift position, counts, diameter and history: a new hob).  A state file that does not
read is refused (exit 2), never overwritten.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from hobsync.controller.errors import UsageError

from .common import EXIT_OK, console


def register(sub: Any) -> None:
    h = sub.add_parser("hob", help="the hob state: shift position, life, sharpenings")
    hs = h.add_subparsers(dest="hob_command", required=True)
    for name, text in (
        ("status", "the hob's state and its life limits"),
        ("sharpened", "record a sharpening: new outside diameter, parts and path reset"),
        ("reset", "forget the hob's state (a new hob)"),
    ):
        p = hs.add_parser(name, help=text)
        p.add_argument("hob", help="hob profile (path or built-in name)")
        p.add_argument("--state-dir", metavar="DIR", help="the state folder (default: see hobsync hob -h)")
        if name == "status":
            p.add_argument("--json", action="store_true", help="the state as JSON")
        if name == "sharpened":
            p.add_argument("--od", type=float, required=True, metavar="MM", help="outside diameter now, mm")
            p.add_argument("--date", metavar="YYYY-MM-DD", help="the sharpening's date (default: today)")
        p.set_defaults(handler=cmd_hob)


def cmd_hob(args: argparse.Namespace) -> int:
    from hobsync.controller.config.profiles import hob_life, load_hob, resolve_path
    from hobsync.controller.shop.hobstate import HobState, hob_name, load_state, save_state, state_dir

    path = resolve_path(args.hob, "hobs")
    hob = load_hob(path)
    life = hob_life(path)
    folder = state_dir(args.state_dir)
    name = hob_name(path)
    state = load_state(folder, name)  # a bad file: ProfileError, exit 2, nothing written
    con = console()
    if args.hob_command == "sharpened":
        lo = hob.pitch_diameter_mm - 2 * hob.normal_module_mm
        hi = state.outside_diameter_mm or hob.outside_diameter_mm
        if not (math.isfinite(args.od) and lo < args.od <= hi):
            raise UsageError(
                f"--od {args.od:g}: must be in ({lo:g}, {hi:g}] mm (not above the hob's present outside "
                "diameter, above its root d0 - 2 m_n)"
            )
        if args.date is not None:
            _check_date(args.date)
        state.sharpened(args.od, args.date)
        written = save_state(folder, state)
        con.print(f"hob {name}: sharpened to d_a0 = {args.od:g} mm; parts and path reset ({written})")
        return EXIT_OK
    if args.hob_command == "reset":
        con.print(f"hob {name}: state reset ({save_state(folder, HobState(name))})")
        return EXIT_OK
    data = {
        **state.to_json(),
        **life,
        "file": str(folder / f"{name}.json"),
        "profile_outside_diameter_mm": hob.outside_diameter_mm,
    }
    if args.json:
        print(json.dumps(data, indent=2))
        return EXIT_OK
    _print_status(con, data)
    return EXIT_OK


def _check_date(text: str) -> None:
    import datetime as dt

    try:
        dt.date.fromisoformat(text)
    except ValueError:
        raise UsageError(f"--date {text}: must be a date YYYY-MM-DD") from None


def _print_status(con: Any, d: dict[str, Any]) -> None:
    def of(value: Any, limit: Any, unit: str) -> str:
        return f"{value}{unit}" + (f" of {limit}{unit}" if limit is not None else " (no limit)")

    y = "not set yet" if d["shift_mm"] is None else f"{d['shift_mm']:.3f} mm"
    od = d["outside_diameter_mm"]
    con.print(f"hob {d['hob']} ({d['file']})")
    con.print(f"  shift position Y at the end of the last part: {y} ({d['parts_on_position']} part(s) at it)")
    con.print(
        f"  since sharpening: {of(d['parts_since_sharpening'], d['life_parts'], ' parts')}, "
        f"{of(round(d['cut_path_m'], 1), d['life_m'], ' m')} cutting path"
    )
    con.print(
        "  outside diameter: "
        + (
            f"{od:g} mm (resharpened)"
            if od is not None
            else f"{d['profile_outside_diameter_mm']:g} mm (as the profile)"
        )
    )
    for s in d["sharpenings"]:
        con.print(f"  sharpened {s['date']}: d_a0 = {s['outside_diameter_mm']:g} mm")
