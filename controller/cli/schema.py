"""``hobsync schema KIND``: the JSON Schema 2020-12 of a gear, hob, machine or job profile,
or of a drive profile: ``drive`` (CiA 402) or ``regmap`` (Modbus register map), generated
from the declared keys (:mod:`hobsync.controller.config.schema`), printed as JSON to
stdout.  An unknown kind is bad input (exit 2)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from hobsync.controller.errors import UsageError

from .common import EXIT_OK


def register(sub: Any) -> None:
    c = sub.add_parser("schema", help="print the JSON Schema of a profile kind")
    c.add_argument("kind", metavar="KIND", help="gear, hob, machine, job, drive (CiA 402) or regmap (Modbus)")
    c.set_defaults(handler=cmd_schema)


def cmd_schema(args: argparse.Namespace) -> int:
    from hobsync.controller.config.schema import KINDS, schema

    if args.kind not in KINDS:
        raise UsageError(f"unknown profile kind {args.kind!r} (known: {', '.join(KINDS)})")
    print(json.dumps(schema(args.kind), indent=2, ensure_ascii=False))
    return EXIT_OK
