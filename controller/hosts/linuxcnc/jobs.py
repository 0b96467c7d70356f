"""The job list of ``hobsync hal``: ``--jobs JOB,JOB,...`` or ``--job-list FILE``.

The host selects a job with the ``job-index`` pin (0 = the first).  Every job is loaded and
checked against the machine before any HAL component or bus is created: a job that names
another machine, or that the machine cannot run, is refused with every problem (exit 2).

A job-list file has one job (a built-in name or a path, relative to the file's folder) per
line; blank lines and everything after ``#`` are ignored.
"""

from __future__ import annotations

from pathlib import Path

from hobsync.controller.config.model import Job, Machine
from hobsync.controller.errors import Problem, ProfileError


def job_refs(jobs: str | None, job_list: str | None) -> list[str]:
    """The job references of the options, in order (ProfileError: none, or no such file)."""
    if job_list is not None:
        p = Path(job_list)
        if not p.is_file():
            raise ProfileError([Problem(job_list, "--job-list", "the file does not exist")])
        refs = []
        for line in p.read_text(encoding="utf-8").splitlines():
            ref = line.split("#", 1)[0].strip()
            if ref:
                local = p.parent / ref
                refs.append(str(local) if local.is_file() else ref)
        where = f"--job-list {job_list}"
    else:
        refs = [r.strip() for r in (jobs or "").split(",") if r.strip()]
        where = "--jobs"
    if not refs:
        raise ProfileError([Problem("(arguments)", where, "the job list is empty: give at least one job")])
    return refs


def load_jobs(refs: list[str], machine: Machine) -> list[Job]:
    """Every job of ``refs``, validated on ``machine`` (no bus is opened); ProfileError with
    every problem of every job."""
    from hobsync.controller.config.profiles import load_job, resolve_path
    from hobsync.controller.control.controller import MachineController
    from hobsync.controller.runtime.engine import SimClock

    checker = MachineController(machine, SimClock())  # not opened: checks only
    jobs: list[Job] = []
    problems: list[Problem] = []
    for i, ref in enumerate(refs):
        try:
            job = load_job(resolve_path(ref, "jobs"))
        except ProfileError as exc:
            problems += exc.problems
            continue
        if Path(job.machine.file).resolve() != Path(machine.file).resolve():
            problems.append(
                Problem(job.file, "job.machine", f"job {i} is for {job.machine.file}, not {machine.file}")
            )
            continue
        found = checker.check(job)
        problems += found
        if not found:
            jobs.append(job)
    if problems:
        raise ProfileError(problems)
    return jobs
