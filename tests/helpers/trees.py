"""Walking nested data (parsed TOML, JSON meta) for the fuzzers."""

from __future__ import annotations

from typing import Any


def key_paths(doc: Any, prefix: tuple[Any, ...] = (), *, list_items: bool = True) -> list[tuple[Any, ...]]:
    """Every path into ``doc``: its dict keys and (with ``list_items``) its list indices, at
    every depth; without ``list_items`` a list is entered only through its tables."""
    out: list[tuple[Any, ...]] = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((*prefix, k))
            out += key_paths(v, (*prefix, k), list_items=list_items)
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            if list_items:
                out.append((*prefix, i))
                out += key_paths(v, (*prefix, i), list_items=list_items)
            elif isinstance(v, dict):
                out += key_paths(v, (*prefix, i), list_items=list_items)
    return out
