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

from hobsync.controller.errors import DriveError, HobsyncError, ProfileError, UsageError

from .common import EXIT_FAULT, EXIT_OK, check_output_path, console, job_title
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
        help="measure-and-correct: the span W_k measured over the setup sheet's k teeth (the "
        "drawing's k and aim when the gear has span_target_mm); the last cut's infeed is corrected "
        "by the setup sheet's span calculation",
    )
    r.add_argument("--no-inspect", action="store_true", help="skip the inspection of the cut gear at the end")
    r.add_argument(
        "--state-dir",
        metavar="DIR",
        help="keep the hob's state (shift, parts and metres since sharpening) here "
        "(default $HOBSYNC_STATE_DIR, then the XDG state home; docs/shop.md)",
    )
    r.add_argument(
        "--yes",
        "--unattended",
        action="store_true",
        help="confirm the operator prompts (tool change, manual swivel, load the next part) as they come",
    )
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
    from hobsync.controller.control.controller import MachineController
    from hobsync.controller.control.state import CommandRefused
    from hobsync.controller.runtime.engine import SimClock, WallClock
    from hobsync.controller.runtime.faults import parse_faults
    from hobsync.controller.runtime.machine import MachineRuntime
    from hobsync.controller.runtime.runner import RunOptions, record_name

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
        progress=show,
        coupling=args.coupling,
        realtime=realtime,
        measured_span_mm=args.span_measured,
        faults=faults,
        unattended=False,
        state_dir=Path(args.state_dir) if args.state_dir else None,
    )
    ctl = MachineController(job.machine, clock, runtime=rt)
    problems = ctl.check(job, opts)  # the job cannot run here -> exit 2, before any bus traffic
    if problems:
        raise ProfileError(problems)
    unattended = _unattended(args, simulated=rt.simulated, con=con)
    record_path = Path(args.record) if args.record else Path(record_name(job))
    failure: HobsyncError | None = None
    try:
        ctl.open()
    except DriveError as exc:  # the machine did not start: the record says why, nothing moved
        failure = exc
        record = ctl.record_start_failure(job, opts, record_path, exc)
        completed = False
    else:
        try:
            with bar:
                completed = operate(ctl, job, opts, record_path, unattended, bar, con)
        except CommandRefused as exc:  # the open machine faulted before the job could start
            causes = [e["message"] for e in ctl.events_since(0) if e.get("kind") in ("fault", "alarm")]
            failure = HobsyncError(f"{exc}" + (f"; the machine reported: {causes[-1]}" if causes else ""))
            completed = False
        finally:
            ctl.close()
        record = ctl.runner.records.paths[-1] if ctl.runner and ctl.runner.records.paths else None
        if ctl.runner is not None and ctl.runner.ctx is not None and len(ctl.runner.records.paths) > 1:
            _print_parts(con, ctl)
    if record is not None and Path(record).is_file():
        arrays, meta, events = load_record(record)
        show_record(con, arrays, meta, events, title=job_title(job), plot_path=args.plot)
        con.print(f"record: {record}")
        if completed and not args.dry_run and not args.no_inspect:
            _print_inspection(con, record)
    if failure is not None:
        print(f"hobsync run: error: {failure}", file=sys.stderr)
    return EXIT_OK if completed else EXIT_FAULT


def _unattended(args: argparse.Namespace, *, simulated: bool, con: Any) -> bool:
    """Who confirms the prompts: the operator at the terminal, or the run itself (``--yes``;
    also on a simulated machine without a terminal).  Real drives without a terminal and
    without ``--yes`` are refused before anything opens."""
    if args.yes:
        return True
    if sys.stdin.isatty():
        return False
    if simulated:
        con.print("no terminal: the prompts are confirmed as they come (simulated drives)")
        return True
    raise UsageError(
        "real drives and no terminal to confirm the operator prompts on: give --yes to confirm "
        "them unattended (the operator must have set the machine up beforehand)"
    )


def operate(ctl: Any, job: Any, opts: Any, record_path: Path, unattended: bool, bar: Any, con: Any) -> bool:
    """The terminal operator: load, cycle start, the prompts, Ctrl-C (first: the
    synchronized stop; second: the emergency stop), until the job ends.  True: completed."""
    from hobsync.controller.control.state import CommandRefused, State

    ctl.start_thread()
    problems = ctl.load(job, opts)
    if problems:  # validated above; the files changed since?
        raise ProfileError(problems)
    _wait(lambda: ctl.runner is not None and ctl.runner.job is job)
    ctl.start(unattended=unattended, record_path=record_path)
    answered: set[str] = set()
    interrupts = 0
    while True:
        try:
            _wait(lambda: ctl.jobs_ended > 0 or _prompt(ctl, answered) is not None, poll_s=0.02)
            if ctl.jobs_ended > 0 and ctl.state is not State.STOPPING:
                break
            prompt = _prompt(ctl, answered)
            if prompt is not None:
                answered.add(prompt["id"])
                _ask(ctl, prompt, bar, con)
        except KeyboardInterrupt:
            interrupts += 1
            try:
                if interrupts == 1:
                    con.print("Ctrl-C: synchronized stop and retract (Ctrl-C again: emergency stop)")
                    ctl.stop()
                else:
                    ctl.estop()
            except CommandRefused as exc:  # e.g. the job has just ended: said, not passed over
                con.print(f"  {exc}")
    return bool(ctl.last_result and ctl.last_result["completed"])


def _prompt(ctl: Any, answered: set[str]) -> dict[str, Any] | None:
    p = ctl.status().get("prompt")
    return p if p is not None and p["id"] not in answered else None


def _ask(ctl: Any, prompt: dict[str, Any], bar: Any, con: Any) -> None:
    """Show a prompt and wait for the operator: Enter confirms, ``s`` stops the job."""
    from hobsync.controller.control.state import CommandRefused

    bar.stop()
    try:
        values = ", ".join(f"{k} = {v}" for k, v in prompt["values"].items())
        con.print(f"[bold]{prompt['text']}[/bold]" + (f" ({values})" if values else ""))
        answer = input("  Enter when done, s + Enter to stop the job: ").strip().lower()
    except EOFError:
        answer = "s"
    finally:
        bar.start()
    try:
        if answer == "s":
            ctl.stop()
        else:
            ctl.confirm(prompt["id"])
    except CommandRefused as exc:
        con.print(f"  {exc}")


def _wait(cond: Any, poll_s: float = 0.005, timeout_s: float = 30.0 * 24 * 3600) -> None:
    import time

    t_end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > t_end:
            raise HobsyncError("the controller did not answer")
        time.sleep(poll_s)


def _print_parts(con: Any, ctl: Any) -> None:
    from rich.table import Table

    ctx = ctl.runner.ctx
    t = Table(title="parts")
    for col in ("part", "record", "cycle time"):
        t.add_column(col)
    for i, path in enumerate(ctl.runner.records.paths):
        cycle = f"{ctx.part_times_s[i]:.2f} s" if i < len(ctx.part_times_s) else "(not finished)"
        t.add_row(str(i + 1), str(path), cycle)
    con.print(t)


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
