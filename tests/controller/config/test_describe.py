"""The key tables of the profile READMEs are generated from the declared keys."""

from __future__ import annotations

import pytest

from hobsync.controller.config.describe import readme_headings, render_readme, table_markdown
from hobsync.controller.config.keys import GEAR_KEYS, TABLES
from hobsync.controller.config.loader import builtin_dir

KINDS = sorted({folder for folder, _, _ in TABLES})


@pytest.mark.parametrize("kind", KINDS)
def test_readme_tables_are_in_step_with_the_keys(kind: str) -> None:
    text = (builtin_dir(kind) / "README.md").read_text(encoding="utf-8")
    assert render_readme(kind, text) == text, (
        f"profiles/{kind}/README.md is out of date: python -m hobsync.controller.config.describe --write"
    )


@pytest.mark.parametrize("kind", KINDS)
def test_every_declared_table_is_in_its_readme(kind: str) -> None:
    text = (builtin_dir(kind) / "README.md").read_text(encoding="utf-8")
    assert readme_headings(text) == [heading for folder, heading, _ in TABLES if folder == kind]


def test_a_table_names_type_unit_default_and_rule() -> None:
    md = table_markdown("[gear]", GEAR_KEYS)
    assert "| `normal_module_mm` | float | mm | required | in [0.05, 100] | normal module m_n |" in md
    assert "| `helix_angle_deg` | float | deg | required | in (-90, 90) |" in md
    assert "| `profile_shift` | float | modules | default 0.0 |" in md


def test_an_undeclared_block_is_refused() -> None:
    with pytest.raises(ValueError, match="no declared table"):
        render_readme("gears", "<!-- keys: [nope] -->\n<!-- end keys -->\n")
