"""``hobsync replay RECORD [--plot F.png]``: the summary (and plots) of a run record again,
from the record alone.  Exit 0 when the recorded run completed, 1 when it stopped or its
outcome is unknown (a record recovered from a killed run has no result), 2 for a record
that is missing or damaged.

A record whose ``NAME.npz`` is missing but whose ``NAME.npz.part`` a killed run left is
recovered first (:func:`recover_killed_run`; ``hobsync inspect`` does the same).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from hobsync.controller.errors import UsageError

from .common import EXIT_FAULT, EXIT_OK, check_output_path, console


def register(sub: Any) -> None:
    p = sub.add_parser("replay", help="summary and plot of a run record")
    p.add_argument("record", help="NAME, NAME.npz or NAME.events.jsonl")
    p.add_argument("--plot", metavar="FILE.png")
    p.set_defaults(handler=cmd_replay)


def recover_killed_run(path: Any) -> None:
    """Recover the ``.part`` a killed run left when its ``.npz`` is missing, and say so
    on stderr in one line (nothing happens for a complete record)."""
    from hobsync.controller.record.recorder import pending_part, recover_part

    if pending_part(path) is not None:
        print(recover_part(path).message(), file=sys.stderr)


def load_record(path: Any) -> tuple[dict[str, np.ndarray], dict[str, Any], list[dict[str, Any]]]:
    from hobsync.controller.record.recorder import load

    if path is None:
        raise UsageError("the run left no record")
    return load(path)


def show_record(
    con: Any,
    arrays: dict[str, np.ndarray],
    meta: dict[str, Any],
    events: list[dict[str, Any]],
    *,
    title: str,
    plot_path: str | None,
) -> None:
    """Print the summary table; write the plot when asked (a record of 2 cycles or more)."""
    from hobsync.controller.record.summary import plot, summary_text

    con.print(summary_text(arrays, meta, events, title=title))
    if plot_path and arrays["t_s"].size >= 2:
        plot(arrays, plot_path, title=title, meta=meta)
        con.print(f"plot: {plot_path}")


def cmd_replay(args: argparse.Namespace) -> int:
    from hobsync.controller.record.format import run_outcome

    check_output_path("--plot", args.plot)
    recover_killed_run(args.record)
    arrays, meta, events = load_record(args.record)
    show_record(console(), arrays, meta, events, title=str(args.record), plot_path=args.plot)
    return EXIT_OK if run_outcome(meta) == "completed" else EXIT_FAULT
