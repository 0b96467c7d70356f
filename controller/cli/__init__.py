"""The ``hobsync`` command line: one module per command, each with ``register(subparsers)``.

=============  =========================================  ================================
command        what                                       module
=============  =========================================  ================================
``setup``      the setup sheet                            :mod:`.setup`
``check``      validate profiles                          :mod:`.check`
``profiles``   list the built-in profiles                 :mod:`.check`
``busload``    CAN bus load of a machine                  :mod:`.busload`
``run``        run a job                                  :mod:`.run`
``replay``     summary and plots of a run record          :mod:`.replay`
``inspect``    virtual gear inspection of a record        :mod:`.inspect`
``serve``      the control API over HTTP                  :mod:`.serve`
``schema``     the JSON Schema of a profile kind          :mod:`.schema`
``hal``        the LinuxCNC userspace HAL component       :mod:`.hal`
``panel-map``  the Modbus register map of serve --modbus  :mod:`.panel`
=============  =========================================  ================================

Exit codes (:mod:`.common`): 0 success, 1 a run that ended in a fault, 2 bad input.  User
mistakes never print a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hobsync.controller.errors import KinematicsError, ProfileError, UsageError

from . import busload, check, hal, hob, inspect, panel, replay, run, schema, serve, setup
from .common import EXIT_BAD_INPUT, EXIT_INTERRUPTED

COMMAND_MODULES = (setup, check, busload, run, serve, replay, inspect, schema, panel, hal, hob)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hobsync", description="Axis controller for CNC gear hobbing machines.")
    sub = p.add_subparsers(dest="command", required=True)
    for module in COMMAND_MODULES:
        module.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.handler(args)
        return code
    except (ProfileError, KinematicsError, UsageError) as exc:
        print(f"hobsync {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except FileNotFoundError as exc:
        print(f"hobsync {args.command}: error: {exc.filename}: no such file", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"hobsync {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
