"""``hobsync serve [--machine M] [--listen 127.0.0.1:8470] [--token-file F]``: the controller
service (:mod:`hobsync.controller.service`).

Exit codes: 0 after a clean shutdown (Ctrl-C, SIGTERM), 1 when the machine did not start,
2 bad input (a machine profile, ``--listen``, a token file), refused before any bus is opened.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hobsync.controller.errors import DriveError

from .common import EXIT_FAULT


def register(sub: Any) -> None:
    from hobsync.controller.service.server import DEFAULT_LISTEN

    s = sub.add_parser("serve", help="serve the machine's control API over HTTP (status, cycle, jog, ...)")
    s.add_argument("--machine", default="generic-5axis-sim", help="machine profile (path or built-in name)")
    s.add_argument("--listen", default=DEFAULT_LISTEN, metavar="HOST:PORT", help=f"default {DEFAULT_LISTEN}")
    s.add_argument(
        "--token-file", metavar="FILE", help="bearer token (first line); required off the loopback address"
    )
    s.add_argument("--records", default=".", metavar="DIR", help="where the records go (default: here)")
    s.add_argument("--jobs", default="jobs", metavar="DIR", help="local jobs folder (default: ./jobs)")
    s.add_argument(
        "--profiles",
        default="hobsync-profiles",
        metavar="DIR",
        help="local profile folder the profile API writes (gears/, hobs/, machines/, jobs/; "
        "default: ./hobsync-profiles)",
    )
    s.add_argument("--bus", metavar="SPEC", help="replace every bus spec (real drives / HIL bench)")
    s.add_argument("--realtime", action="store_true", help="the wall clock also on simulated drives")
    from hobsync.controller import hosts

    hosts.add_arguments(s)  # the protocol servers beside the HTTP API (Modbus TCP, OPC UA)
    s.set_defaults(handler=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    from hobsync.controller import hosts
    from hobsync.controller.service.server import serve

    try:
        return serve(
            args.machine,
            args.listen,
            token_file=args.token_file,
            record_dir=Path(args.records),
            jobs_dir=Path(args.jobs),
            profiles_dir=Path(args.profiles),
            bus=args.bus,
            realtime=args.realtime,
            hosts=hosts.from_args(args),
            announce=lambda line: print(line, flush=True),
        )
    except DriveError as exc:
        print(f"hobsync serve: error: the machine did not start: {exc}", file=sys.stderr)
        return EXIT_FAULT
