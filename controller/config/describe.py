"""The key tables of the profile READMEs, generated from the declarations in
:mod:`hobsync.controller.config.keys`, so the docs cannot drift from the validation.

Each table in ``profiles/<kind>/README.md`` stands between two markers::

    <!-- keys: [gear] -->
    | key | type | unit | required / default | rule | meaning |
    ...
    <!-- end keys -->

A test checks that every README equals what :func:`render_readme` makes of it;
regenerate them after changing a key::

    python -m hobsync.controller.config.describe --write
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping
from pathlib import Path

from .collector import Key
from .keys import TABLES
from .loader import builtin_dir

BEGIN = "<!-- keys: {heading} -->"
END = "<!-- end keys -->"
_BLOCK = re.compile(r"<!-- keys: (?P<heading>[^>]+?) -->\n.*?<!-- end keys -->", re.S)


def describe(keys: Mapping[str, Key]) -> list[tuple[str, str, str, str, str, str]]:
    """(key, kind, unit, required/default, rule, doc) rows for documentation."""
    rows = []
    for name, spec in keys.items():
        req = "required" if spec.required else f"default {spec.default!r}"
        rule = spec.rule.describe() if spec.rule is not None else ""
        if spec.choices:
            rule = " or ".join(f'"{c}"' for c in spec.choices)
        rows.append((name, spec.kind, spec.unit, req, rule, spec.doc))
    return rows


def table_markdown(heading: str, keys: Mapping[str, Key]) -> str:
    """One README block: the markers and the table."""
    lines = [
        BEGIN.format(heading=heading),
        "| key | type | unit | required / default | rule | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for name, kind, unit, req, rule, doc in describe(keys):
        lines.append(f"| `{name}` | {kind} | {unit} | {req} | {rule} | {doc} |")
    lines.append(END)
    return "\n".join(lines)


def render_readme(kind: str, text: str) -> str:
    """``text`` (a README of ``profiles/<kind>/``) with every key block regenerated.
    A block whose heading is not declared for ``kind`` raises ValueError."""
    declared = {heading: keys for folder, heading, keys in TABLES if folder == kind}

    def block(m: re.Match[str]) -> str:
        heading = m.group("heading")
        if heading not in declared:
            raise ValueError(f"profiles/{kind}/README.md: no declared table {heading!r}")
        return table_markdown(heading, declared[heading])

    return _BLOCK.sub(block, text)


def readme_headings(text: str) -> list[str]:
    return [m.group("heading") for m in _BLOCK.finditer(text)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="regenerate the key tables of the profile READMEs")
    p.add_argument("--write", action="store_true", help="write the READMEs (default: report drift)")
    args = p.parse_args(argv)
    drift = 0
    for kind in sorted({folder for folder, _, _ in TABLES}):
        path = builtin_dir(kind) / "README.md"
        text = path.read_text(encoding="utf-8")
        new = render_readme(kind, text)
        if new != text:
            drift += 1
            if args.write:
                Path(path).write_text(new, encoding="utf-8")
                print(f"wrote {path}")
            else:
                print(f"out of date: {path}")
    return 1 if drift and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
