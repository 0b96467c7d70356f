"""``hobsync inspect RECORD [--plot FILE.png] [--json]``.

Bad input (a missing or malformed record, a record that cut nothing, a record whose meta
contradicts its motion) raises :class:`~hobsync.controller.errors.ProfileError`, which
the CLI turns into exit code 2.  A record whose ``NAME.npz`` is missing but whose
``NAME.npz.part`` a killed run left is recovered first, with one line on stderr.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hobsync.controller.errors import Problem, ProfileError

from .replay import recover_killed_run


def register(sub: Any) -> None:
    """Add the ``inspect`` subcommand to an argparse subparsers object."""
    p = sub.add_parser("inspect", help="inspect the gear a run record's actual positions cut (ISO 1328-1)")
    p.add_argument("record", help="run record: NAME, NAME.npz or a record folder")
    p.add_argument("--plot", metavar="FILE.png", help="draw profile and helix charts and pitch bars")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--profile-points", type=int, default=None, help="radii along the profile (default 21)")
    p.add_argument(
        "--helix-points", type=int, default=None, help="slices along the helix (default: from the feed)"
    )
    p.set_defaults(handler=run_inspect)


def run_inspect(args: argparse.Namespace) -> int:
    """The handler: 0 when the gear was inspected (whatever its class)."""
    from hobsync.controller.inspect import InspectionParams, inspect_record
    from hobsync.controller.inspect.report import plot, print_report

    problems = []
    for name in ("profile_points", "helix_points"):
        v = getattr(args, name, None)
        if v is not None and v < 3:
            problems.append(Problem("(arguments)", f"--{name.replace('_', '-')}", "must be >= 3"))
    if args.plot and not str(args.plot).lower().endswith(".png"):
        problems.append(Problem("(arguments)", "--plot", "must name a .png file"))
    if args.plot and not Path(args.plot).parent.is_dir():
        problems.append(
            Problem("(arguments)", "--plot", f"the folder {str(Path(args.plot).parent)!r} does not exist")
        )
    if problems:
        raise ProfileError(problems)
    kw: dict[str, Any] = {}
    if args.profile_points is not None:
        kw["profile_points"] = args.profile_points
    if args.helix_points is not None:
        kw["helix_points"] = args.helix_points
    recover_killed_run(args.record)
    ins = inspect_record(args.record, InspectionParams(**kw))
    if args.plot:
        plot(ins, args.plot)
    if args.json:
        print(json.dumps(ins.to_dict(), indent=2, default=float))
    else:
        print_report(ins)
        if args.plot:
            print(f"charts: {args.plot}")
    return 0
