"""``hobsync hal [--machine M] [--jobs JOB,JOB,... | --job-list FILE]``: the LinuxCNC
userspace HAL component ``hobsync`` (:mod:`hobsync.controller.hosts.linuxcnc`), started by
``loadusr -Wn hobsync hobsync hal ...`` (docs/linuxcnc.md).

Exit codes: 0 after ``halcmd unload`` (SIGTERM) or SIGINT, 1 when the machine did not start,
2 bad input (a machine, a job list, a job that does not validate, an option out of range, no
LinuxCNC ``hal`` module), refused before any HAL component or bus is created.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

from hobsync.controller.errors import DriveError, Problem, ProfileError, UsageError

from .common import EXIT_FAULT

PERIOD_MS_MIN, PERIOD_MS_MAX = 1.0, 100.0
NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,40}$")  #: a HAL component / instance name


def register(sub: Any) -> None:
    s = sub.add_parser("hal", help="the LinuxCNC userspace HAL component (loadusr -Wn hobsync hobsync hal)")
    s.add_argument("--machine", default="generic-5axis-sim", help="machine profile (path or built-in name)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--jobs", default=None, metavar="JOB,JOB,...", help="the jobs job-index selects "
                   "(default: example-quick)")
    g.add_argument("--job-list", metavar="FILE", help="a file with one job per line")
    s.add_argument("--name", default="hobsync", help="the HAL component's name (default hobsync)")
    s.add_argument("--period-ms", type=float, default=5.0,
                   help=f"pin update period, {PERIOD_MS_MIN:g}..{PERIOD_MS_MAX:g} ms (default 5)")
    s.add_argument("--egb", metavar="INSTANCE", help="write the loaded job's exact gearbox into this "
                   "hobsync_egb instance's parameters (e.g. hobsync-egb.0)")
    s.add_argument("--records", default=".", metavar="DIR", help="where the records go (default: here)")
    s.add_argument("--bus", metavar="SPEC", help="replace every bus spec (real drives / HIL bench)")
    s.add_argument("--realtime", action="store_true", help="the wall clock also on simulated drives")
    s.set_defaults(handler=cmd_hal)


def _check_options(args: argparse.Namespace) -> None:
    problems = []
    if not NAME.match(args.name):
        problems.append(Problem("(arguments)", "--name", f"must be a HAL name (letter, then [A-Za-z0-9_.-]), "
                                f"got {args.name!r}"))
    if args.egb is not None and not NAME.match(args.egb):
        problems.append(Problem("(arguments)", "--egb", f"must be a HAL instance name, got {args.egb!r}"))
    if not PERIOD_MS_MIN <= args.period_ms <= PERIOD_MS_MAX:
        problems.append(Problem("(arguments)", "--period-ms",
                                f"must be in {PERIOD_MS_MIN:g}..{PERIOD_MS_MAX:g}, got {args.period_ms:g}"))
    if not Path(args.records).is_dir():
        problems.append(Problem(args.records, "--records", "the folder does not exist"))
    if problems:
        raise ProfileError(problems)


def cmd_hal(args: argparse.Namespace) -> int:
    from hobsync.controller.config.profiles import load_machine, resolve_path
    from hobsync.controller.hosts.linuxcnc.jobs import job_refs, load_jobs

    _check_options(args)
    jobs_opt = "example-quick" if args.jobs is None and args.job_list is None else args.jobs
    refs = job_refs(jobs_opt, args.job_list)
    machine = load_machine(resolve_path(args.machine, "machines"))
    jobs = load_jobs(refs, machine)
    try:
        import hal  # noqa: F401  (LinuxCNC's, from linuxcnc-uspace)
    except ImportError as exc:
        raise UsageError(
            f"the LinuxCNC Python module 'hal' is not importable ({exc}): install linuxcnc-uspace and "
            "make its hal.py and _hal*.so visible to this interpreter (docs/linuxcnc.md)"
        ) from exc
    from hobsync.controller.hosts.linuxcnc.component import run_component

    try:
        return run_component(
            args.name,
            machine,
            jobs,
            period_s=args.period_ms / 1e3,
            records=Path(args.records),
            bus=args.bus,
            realtime=args.realtime,
            egb=args.egb,
            log=lambda line: print(f"{args.name}: {line}", flush=True),
        )
    except DriveError as exc:
        print(f"hobsync hal: error: the machine did not start: {exc}", file=sys.stderr)
        return EXIT_FAULT
