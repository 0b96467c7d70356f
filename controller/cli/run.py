"""``hobsync run JOB``: run a job on the drives its machine profile names.

Buses with ``simulate = true`` start the embedded simulators and run on the simulated
clock (as fast as the host allows); ``--realtime`` runs on the wall clock; ``--bus SPEC``
replaces every bus spec (real drives or a hardware-in-the-loop bench; implies the wall
clock).  A progress bar shows cut, pass, percent of face width and time left; the summary
(:mod:`hobsync.controller.record.summary`) shows time, sync error RMS / p99 / max (µm and
arcsec, steady cutting and overall) and the faults; a completed job ends with the
inspection of the gear the recorded motion cut.

Exit codes: 0 the job completed, 1 it ended in a synchronized stop (fault, operator
stop), 2 bad input, refused before any motion (every problem of the profiles and of what
the job asks of the machine, as ``hobsync check`` reports it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hobsync.controller.errors import HobsyncError, ProfileError

from .common import EXIT_FAULT, EXIT_OK, check_output_path, console
from .replay import load_record, show_record


def register(sub: Any) -> None:
    r = sub.add_parser("run", help="run a job (built-in simulated machine, or real drives)")
    r.add_argument("job", help="job profile (path or built-in name)")
    r.add_argument("--plot", metavar="FILE.png", help="plot sync error and axis velocities")
    r.add_argument("--bus", metavar="SPEC", help="replace every bus spec (real drives / HIL bench)")
    r.add_argument("--realtime", action="store_true", help="run on the wall clock")
    r.add_argument("--dry-run", action="store_true", help="everything moves, X stays clear of the blank")
    r.add_argument("--record", metavar="PATH", help="record NAME (default: the job's name)")
    r.add_argument(
        "--coupling", choices=("setpoint", "actual"), help="override the machine's coupling source"
    )
    r.add_argument(
        "--span-measured",
        type=float,
        metavar="MM",
        help="measure-and-correct: the span W_k measured over the setup sheet's k teeth; the last "
        "cut's infeed is corrected by the setup sheet's span calculation",
    )
    r.add_argument("--no-inspect", action="store_true", help="skip the inspection of the cut gear at the end")
    r.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC[@WHEN]",
        help="inject a fault into the embedded simulators, e.g. drive-fault:node=1+2,code=0x2310@cut:0.3 "
        "(repeatable; docs/runtime.md lists every kind)",
    )
    r.set_defaults(handler=cmd_run)


def _progress_bar(con: Any) -> tuple[Any, Any]:
    """A rich progress bar and the ``RunOptions.progress`` callback that feeds it."""
    from rich.progress import BarColumn, Progress, TextColumn

    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        console=con,
        transient=True,
    )
    task = bar.add_task("starting", total=100.0, info="")

    def show(p: Any) -> None:
        bar.update(
            task,
            completed=100.0 * p.face_fraction if p.phase == "cut" else bar.tasks[0].completed,
            description=f"part {p.part}/{p.parts} cut {p.cut}/{p.cuts} {p.cut_name} [{p.phase}]",
            info=f"{100 * p.face_fraction:5.1f} % of face, t {p.time_s:6.1f} s, "
            f"left ~{p.time_left_s:5.1f} s, "
            f"e {p.sync_error_um:+.3f} µm",
        )

    return bar, show


def cmd_run(args: argparse.Namespace) -> int:
    from hobsync.controller.config.profiles import load_job, resolve_path
    from hobsync.controller.runtime.engine import SimClock, WallClock
    from hobsync.controller.runtime.faults import parse_faults
    from hobsync.controller.runtime.machine import MachineRuntime
    from hobsync.controller.runtime.runner import JobRunner, RunOptions

    check_output_path("--plot", args.plot)
    check_output_path("--record", args.record)
    faults = parse_faults(args.fault)  # ProfileError: a spec that does not parse -> exit 2
    job = load_job(resolve_path(args.job, "jobs"))
    rt = MachineRuntime(job.machine, bus_override=args.bus)
    realtime = bool(args.realtime or args.bus or not rt.simulated)
    clock = WallClock() if realtime else SimClock()
    con = console()
    bar, show = _progress_bar(con)
    opts = RunOptions(
        dry_run=args.dry_run,
        record_path=Path(args.record) if args.record else None,
        progress=show,
        coupling=args.coupling,
        realtime=realtime,
        measured_span_mm=args.span_measured,
        faults=faults,
    )
    runner = JobRunner(job, rt, opts)  # ProfileError: the job cannot run here -> exit 2, no motion
    failure: HobsyncError | None = None
    try:
        with bar:
            res = runner.run(clock)
        record = res.record
        completed = res.completed
    except ProfileError:  # refused before any motion (a --fault its simulator cannot inject)
        raise
    except HobsyncError as exc:  # the machine did not start or a run aborted: the record says why
        failure = exc
        record = runner.recorder.npz_path if runner.recorder is not None else None
        completed = False
    if record is not None and Path(record).is_file():
        arrays, meta, events = load_record(record)
        show_record(con, arrays, meta, events, title=f"{job.file}: {job.name}", plot_path=args.plot)
        con.print(f"record: {record}")
        if completed and not args.dry_run and not args.no_inspect:
            _print_inspection(con, record)
    if failure is not None:
        print(f"hobsync run: error: {failure}", file=sys.stderr)
    return EXIT_OK if completed else EXIT_FAULT


def _print_inspection(con: Any, record: Any) -> None:
    """The inspection summary of the gear the recorded actual positions cut."""
    from hobsync.controller.inspect import inspect_record
    from hobsync.controller.inspect.report import summary_lines

    try:
        ins = inspect_record(record)
    except ProfileError as exc:  # a record that cannot show a gear (e.g. not cut to the pitch circle)
        con.print(f"inspection: not possible for this record: {exc}")
        return
    for line in summary_lines(ins):
        con.print(line)
    con.print(f"full report: hobsync inspect {record}")
