"""``hobsync panel-map [--word-order ABCD|CDAB] [--csv]``: the Modbus register map of
``hobsync serve --modbus`` (:mod:`hobsync.controller.hosts.panel_map`, docs/panels.md), as a
table or, with ``--csv``, as CSV for panel software (to stdout)."""

from __future__ import annotations

import argparse
from typing import Any

from .common import EXIT_OK


def register(sub: Any) -> None:
    from hobsync.controller.hosts.panel_map import WORD_ORDERS

    c = sub.add_parser("panel-map", help="print the Modbus register map of serve --modbus (table or CSV)")
    c.add_argument(
        "--word-order", choices=WORD_ORDERS, default="ABCD", help="of 32-bit values (default ABCD)"
    )
    c.add_argument("--csv", action="store_true", help="CSV for panel software, one row per value")
    c.set_defaults(handler=cmd_panel_map)


def cmd_panel_map(args: argparse.Namespace) -> int:
    from hobsync.controller.hosts.panel_map import rows, to_csv

    if args.csv:
        print(to_csv(args.word_order), end="")
        return EXIT_OK
    from rich.table import Table

    from .common import console

    t = Table(title=f"hobsync serve --modbus: register map (32-bit word order {args.word_order})")
    for col in ("table", "address", "4x/3x", "name", "type", "access", "unit", "description"):
        t.add_column(col)
    for r in rows(args.word_order):
        t.add_row(
            r["table"], str(r["address"]), str(r["modicon5"]), r["name"], r["type"], r["access"], r["unit"],
            r["description"],
        )  # fmt: skip
    console().print(t)
    return EXIT_OK
