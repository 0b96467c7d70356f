"""What every command shares: exit codes, the console, output-path checks.

Exit codes: 0 success, 1 a run (or a check of a running machine) that ended in a fault,
2 bad input: profiles, arguments, impossible geometry, a job its machine cannot run.
User mistakes never print a traceback (:func:`hobsync.controller.cli.main`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hobsync.controller.errors import UsageError

EXIT_OK = 0
EXIT_FAULT = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def console() -> Any:
    """The rich console every command prints to."""
    from rich.console import Console

    return Console(highlight=False)


def check_output_path(option: str, path: str | None) -> None:
    """An output file option (``--plot``, ``--record``) must name a file in an existing folder:
    checked before a run starts, not after it ends."""
    if path is None:
        return
    folder = Path(path).parent
    if not folder.is_dir():
        raise UsageError(f"{option} {path}: the folder {str(folder)!r} does not exist")


def job_title(job: Any) -> str:
    """A job as a title: its file's name (a built-in's name, not its path inside the
    installed package) and its own name.  Paths: ``hobsync profiles --verbose``."""
    from pathlib import Path

    stem = Path(job.file).stem
    return f"{stem}: {job.name}" if job.name else stem
