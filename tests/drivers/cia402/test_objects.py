"""Every CiA 301 / 402 number is named once, in ``drivers/cia402/objects.py``.

The driver, the simulator and the EDS writer use those names: outside ``objects.py`` a
hex literal may only be the value of a module-level constant with an upper-case name
(a mask or a code that is not an object index, e.g. SocketCAN's error classes), and never
one of an object index or a COB-ID base.  ``emcy.py`` is exempt: it is the table of EMCY
codes and their texts (data).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from hobsync.drivers.cia402 import objects

ROOT = Path(__file__).resolve().parents[3]
FILES = sorted((ROOT / "drivers" / "cia402").glob("*.py")) + sorted((ROOT / "simulators").glob("cia402*.py"))
EXEMPT = {"objects.py", "emcy.py"}
COB_ID_BASES = {objects.COB_SYNC + objects.COB_PDO_STEP * n for n in range(12)} | {objects.COB_SDO_RX}


def is_object_index(value: int) -> bool:
    """CiA 301 communication area 0x1000..0x1FFF, CiA 402 device area 0x6000..0x67FF."""
    return 0x1000 <= value <= 0x1FFF or 0x6000 <= value <= 0x67FF


def hex_literals(path: Path) -> list[tuple[int, str, bool]]:
    """(line, text, named) of every hex integer literal; ``named``: the whole value of a
    module-level UPPER_CASE constant."""
    src = path.read_text()
    tree = ast.parse(src)
    named: set[int] = set()
    for node in tree.body:
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else [node.target]
            if isinstance(node, ast.AnnAssign)
            else []
        )
        value = getattr(node, "value", None)
        if isinstance(value, ast.Constant) and all(
            isinstance(t, ast.Name) and t.id.isupper() for t in targets
        ):
            named.add(id(value))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and type(node.value) is int:
            text = ast.get_source_segment(src, node) or ""
            if text.lower().startswith("0x"):
                out.append((node.lineno, text, id(node) in named))
    return out


@pytest.mark.parametrize("path", [p for p in FILES if p.name not in EXEMPT], ids=lambda p: p.name)
def test_no_object_index_or_stray_hex_literal_outside_objects(path: Path) -> None:
    bad = [
        f"{path.name}:{line}: {text}" + ("" if named else " (not a named module-level constant)")
        for line, text, named in hex_literals(path)
        if not named or is_object_index(int(text, 16)) or int(text, 16) in COB_ID_BASES
    ]
    assert not bad, "use the names of hobsync.drivers.cia402.objects:\n" + "\n".join(bad)


def test_the_files_checked_are_the_protocol_files() -> None:
    names = {p.name for p in FILES}
    assert {"drive.py", "bus.py", "transport.py", "cia402.py", "cia402_node.py", "cia402_eds.py"} <= names


def test_objects_names_each_index_once() -> None:
    indices: dict[int, list[str]] = {}
    for name, value in vars(objects).items():
        bits = name.startswith(("SW_", "CW_"))  # statusword / controlword bits, not indices
        if name.isupper() and not bits and type(value) is int and is_object_index(value):
            indices.setdefault(value, []).append(name)
    twice = {f"0x{v:04X}": names for v, names in indices.items() if len(names) > 1}
    assert not twice
    assert objects.CONTROLWORD == 0x6040 and objects.STATUSWORD == 0x6041
    assert objects.rpdo_cob_id(2, 5) == 0x305 and objects.tpdo_cob_id(1, 5) == 0x185
    assert objects.tpdo_number(0x285, 5) == 2
