"""``hobsync check FILE...``: validate profiles of any kind (exit 2 with every problem),
and ``hobsync profiles``: list the built-in ones."""

from __future__ import annotations

import argparse
from typing import Any

from hobsync.controller.errors import ProfileError

from .common import EXIT_BAD_INPUT, EXIT_OK, console


def register(sub: Any) -> None:
    c = sub.add_parser("check", help="validate profiles (every problem, exit 2)")
    c.add_argument("files", nargs="+")
    c.add_argument("--strict", action="store_true", help="a job's warnings (undercut, ...) exit 2 too")
    c.set_defaults(handler=cmd_check)
    p = sub.add_parser("profiles", help="list the built-in profiles")
    p.add_argument("--verbose", action="store_true", help="with the path of each file")
    p.set_defaults(handler=cmd_profiles)


def cmd_check(args: argparse.Namespace) -> int:
    from hobsync.controller.config.plan import JobPlan
    from hobsync.controller.config.profiles import check_file, load_job

    from .setup import print_warnings

    problems = []
    warned = False
    con = console()
    for name in args.files:
        try:
            kind = check_file(name)
            con.print(f"ok  {name} ({kind})")
            if kind == "job":  # valid: what a shop wants to hear of it
                warnings = JobPlan.of(load_job(name)).warnings()
                print_warnings(warnings)
                warned = warned or bool(warnings)
        except ProfileError as exc:
            problems.extend(exc.problems)
    if problems:
        raise ProfileError(problems)
    return EXIT_BAD_INPUT if args.strict and warned else EXIT_OK


def cmd_profiles(args: argparse.Namespace) -> int:
    """The built-in profiles by kind and name (the name is what a job or a command takes);
    ``--verbose`` adds each file's path (inside the installed package)."""
    from rich.table import Table

    from hobsync.controller.config.loader import builtin_dir, builtin_profiles

    t = Table(title="Built-in profiles")
    t.add_column("kind")
    t.add_column("name", no_wrap=True)
    if args.verbose:
        t.add_column("file", overflow="fold")
    for kind, names in builtin_profiles().items():
        for n in names:
            t.add_row(kind, n, *([str(builtin_dir(kind) / f"{n}.toml")] if args.verbose else []))
    console().print(t)
    return EXIT_OK
