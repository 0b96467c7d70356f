"""The record readers against damaged records: every corruption the fuzzing found is a
ProfileError naming the file, the ``table.key`` and the rule (exit 2 from ``hobsync
replay`` and ``hobsync inspect``), never a traceback; ``meta.result`` is checked against
the rows; a killed run's ``.part`` is named, and recovered by the commands themselves."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hobsync.controller.cli import main
from hobsync.controller.errors import ProfileError
from hobsync.controller.record.format import COLUMNS, json_safe, read_events, read_record, write_record
from hobsync.controller.record.reading import MAX_JSON_DEPTH, json_depth
from hobsync.controller.record.recorder import Recorder, load, recover, recover_part
from tests.helpers.inspect_scenarios import HOB_RH, QUICK, helical, ideal

INSPECT = ["--profile-points", "3", "--helix-points", "3"]
EVENTS = [
    {"t_s": 0.0, "cycle": 0, "kind": "start", "message": "go"},
    {"t_s": 0.5, "cycle": 10, "kind": "alarm", "message": "sync", "axis": "C", "code": 0x8611},
    {"t_s": 1.0, "cycle": 20, "kind": "end", "message": "completed"},
]


def _record(tmp_path: Path, name: str = "rec", **meta_changes: Any) -> tuple[Path, dict, dict]:
    arrays, meta = ideal(helical(), HOB_RH, QUICK)
    meta = json.loads(json.dumps(json_safe(meta)))
    meta.update(meta_changes)
    write_record(tmp_path / name, arrays, meta, events=EVENTS)
    return tmp_path / name, dict(arrays), meta


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _refused(capsys: pytest.CaptureFixture[str], command: str, rec: Path, file: str, key: str) -> str:
    """``command`` refuses ``rec`` with exit 2 and a problem line ``  - FILE: KEY: rule``."""
    argv = [command, str(rec), *(INSPECT if command == "inspect" else [])]
    code, _, err = _cli(capsys, *argv)
    assert code == 2, err
    assert "error:" in err and "Traceback" not in err
    head = f"  - {file}: {key}" if key.endswith(".") else f"  - {file}: {key}: "  # "x.": any x.KEY
    lines = [ln for ln in err.splitlines() if ln.startswith(head)]
    assert lines, err
    return lines[0]


# -- the .npz file itself ---------------------------------------------------------------------
def _flip_in_data(data: bytes) -> bytes:
    """One bit flipped inside the data of the t_s member (not a header): the zip's CRC
    finds it."""
    b = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        info = zf.getinfo("t_s.npy")
    at = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    b[at] ^= 0x10
    return bytes(b)


FILE_DAMAGE: dict[str, Callable[[bytes, Path], bytes]] = {
    "empty": lambda data, rec: b"",
    "truncated": lambda data, rec: data[: len(data) // 2],
    "truncated_tail": lambda data, rec: data[:-5],
    "bit_flip": lambda data, rec: _flip_in_data(data),
    "garbage": lambda data, rec: bytes(range(256)) * 8,
}


@pytest.mark.parametrize("damage", sorted(FILE_DAMAGE))
@pytest.mark.parametrize("command", ["replay", "inspect"])
def test_a_damaged_npz_is_a_clear_error(
    damage: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, _, _ = _record(tmp_path)
    npz = rec.with_suffix(".npz")
    npz.write_bytes(FILE_DAMAGE[damage](npz.read_bytes(), rec))
    line = _refused(capsys, command, rec, str(npz), "(file)")
    assert "not a readable .npz record" in line


@pytest.mark.parametrize("command", ["replay", "inspect"])
def test_a_bare_npy_named_npz_and_pickles_are_refused(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, arrays, meta = _record(tmp_path)
    npz = rec.with_suffix(".npz")
    np.save(tmp_path / "bare.npy", arrays["t_s"])
    npz.write_bytes((tmp_path / "bare.npy").read_bytes())
    _refused(capsys, command, rec, str(npz), "(file)")
    # object arrays are pickles: refused, never unpickled (the meta too)
    members = {k: v for k, v in arrays.items() if k != "act_C"}
    np.savez(npz, meta_json=np.array(json.dumps(meta)), act_C=np.array([1.0, None], dtype=object), **members)
    assert "object array" in _refused(capsys, command, rec, str(npz), "arrays.act_C")
    np.savez(npz, meta_json=np.array({"gear": 1}, dtype=object), **arrays)
    _refused(capsys, command, rec, str(npz), "meta_json")


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"act_C": 1e300}, "arrays.act_C"),
        ({"act_X": np.inf}, "arrays.act_X"),
        ({"sync_error_um": np.nan}, "arrays.sync_error_um"),
        ({"t_s": 1e300}, "arrays.t_s"),
    ],
)
def test_bad_values_name_the_array(
    change: dict, key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, arrays, meta = _record(tmp_path)
    for name, value in change.items():
        arrays[name] = arrays[name].copy()
        arrays[name][5:] = value
    np.savez(rec.with_suffix(".npz"), meta_json=np.array(json.dumps(meta)), **arrays)
    for command in ("replay", "inspect"):
        _refused(capsys, command, rec, str(rec.with_suffix(".npz")), key)


# -- the meta --------------------------------------------------------------------------------
def _deep(depth: int) -> str:
    return "[" * depth + "]" * depth


@pytest.mark.parametrize(
    ("path", "value", "key", "commands"),
    [
        (("gear", "teeth"), "30", "meta.gear.teeth", ("replay", "inspect")),
        (("cycle_s",), True, "meta.cycle_s", ("replay", "inspect")),
        (("result",), [], "meta.result", ("replay", "inspect")),
        (("job", "cuts"), {"a": 1}, "meta.job.cuts", ("replay", "inspect")),
        (("job", "blank_diameter_mm"), True, "meta.job.blank_diameter_mm", ("replay", "inspect")),
        (("gear", "teeth"), 10000, "meta.gear.", ("inspect",)),
        (("gear", "normal_module_mm"), 1e300, "meta.gear.", ("inspect",)),
        (("gear",), "DEEP", "meta_json", ("replay", "inspect")),
        (("gear", "name"), "DEEP", "meta_json", ("replay", "inspect")),
        (("cycle_s",), 2**70, "meta_json", ("replay", "inspect")),
    ],
)
def test_meta_of_the_wrong_type_names_the_key(
    path: tuple[str, ...],
    value: Any,
    key: str,
    commands: tuple[str, ...],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    rec, arrays, meta = _record(tmp_path)
    table = meta
    for p in path[:-1]:
        table = table[p]
    table[path[-1]] = "__DEEP__" if value == "DEEP" else value
    text = json.dumps(meta).replace('"__DEEP__"', _deep(5000) if path == ("gear",) else _deep(MAX_JSON_DEPTH))
    np.savez(rec.with_suffix(".npz"), meta_json=np.array(text), **arrays)
    for command in commands:
        _refused(capsys, command, rec, str(rec.with_suffix(".npz")), key)


def test_json_depth_is_counted_without_recursion() -> None:
    assert json_depth('{"a": [1, {"b": "[[[["}]}') == 3
    assert json_depth(_deep(100_000)) == 100_000
    assert json_depth('"[[" 1') == 0


# -- the events file -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("line", "rule"),
    [
        ("[1, 2]", "must be a JSON object"),
        ('"text"', "must be a JSON object"),
        (_deep(5000), "nested 5000 levels deep"),
        ('{"t_s": NaN, "kind": "x", "message": "y"}', "NaN is not JSON"),
        ('{"t_s": "0", "kind": "x", "message": "y"}', "t_s: must be a finite number"),
        ('{"t_s": 0, "kind": "x"}', "message: missing required key"),
        ('{"t_s": 0, "kind": "x", "message": "y", "cycle": 1.5}', "cycle: must be an integer"),
    ],
)
def test_a_bad_event_line_names_its_line(
    line: str, rule: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, _, _ = _record(tmp_path)
    ev = rec.with_suffix(".events.jsonl")
    lines = ev.read_text().splitlines()
    lines.insert(2, line)
    ev.write_text("\n".join(lines) + "\n")
    assert rule in _refused(capsys, "replay", rec, str(ev), "events line 3")


def test_non_utf8_events_and_long_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, _, _ = _record(tmp_path)
    ev = rec.with_suffix(".events.jsonl")
    ev.write_bytes(ev.read_bytes() + '{"t_s": 0, "kind": "x", "message": "café"}\n'.encode("latin-1"))
    assert "not UTF-8" in _refused(capsys, "replay", rec, str(ev), "(file)")
    ev.write_text(json.dumps({"t_s": 0, "kind": "x", "message": "x" * (2**20)}) + "\n")
    assert "longer than" in _refused(capsys, "replay", rec, str(ev), "events line 1")
    ev.write_bytes(bytes(range(256)) * 40)
    with pytest.raises(ProfileError):
        read_events(rec)


# -- meta.result (replay) --------------------------------------------------------------------
@pytest.mark.parametrize(
    ("result", "key"),
    [
        ({"completed": True, "cycles": -5}, "meta.result.cycles"),
        ({"completed": True, "cycles": 3}, "meta.result.cycles"),
        ({"completed": "yes", "cycles": None}, "meta.result.completed"),
        ({"cycles": None}, "meta.result.completed"),
        ({"completed": True, "cycles": None, "stop_reason": 5}, "meta.result.stop_reason"),
        ({"completed": True, "cycles": 1.0}, "meta.result.cycles"),
    ],
)
def test_replay_refuses_a_result_that_contradicts_the_rows(
    result: dict, key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    arrays, _ = ideal(helical(), HOB_RH, QUICK)
    rows = arrays["t_s"].size
    result = {k: (rows if v is None else v) for k, v in result.items()}
    rec, _, _ = _record(tmp_path, result=result)
    line = _refused(capsys, "replay", rec, str(rec.with_suffix(".npz")), key)
    assert "completed" not in _cli(capsys, "replay", str(rec))[1]
    assert line


def test_replay_outcome(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays, _ = ideal(helical(), HOB_RH, QUICK)
    rows = arrays["t_s"].size
    rec, _, _ = _record(tmp_path, "done", result={"completed": True, "stop_reason": None, "cycles": rows})
    code, out, _ = _cli(capsys, "replay", str(rec))
    assert code == 0 and "completed" in out
    rec, _, _ = _record(
        tmp_path, "stopped", result={"completed": False, "stop_reason": "fault", "cycles": rows}
    )
    code, out, _ = _cli(capsys, "replay", str(rec))
    assert code == 1 and "stopped: fault" in out
    rec, _, _ = _record(tmp_path, "unknown")  # no result: recovered, outcome unknown
    code, out, _ = _cli(capsys, "replay", str(rec))
    assert code == 1 and "unknown" in out and "completed" not in out.replace("unknown", "")


# -- killed runs ------------------------------------------------------------------------------
KILLED = """
import os, sys
import numpy as np
from hobsync.controller.record.recorder import Recorder
from hobsync.controller.record.format import COLUMNS
rows = np.load(sys.argv[2])
rec = Recorder(sys.argv[1], {meta!r}, flush_rows=int(sys.argv[3]))
rec.event(0.0, 0, "start", "go")
for r in rows:
    rec.row(r)
os._exit(9)
"""


def _killed_run(tmp_path: Path, name: str, rows: np.ndarray, meta: dict, flush_rows: int) -> Path:
    """A subprocess records ``rows`` and dies (os._exit) without closing its record."""
    np.save(tmp_path / f"{name}-rows.npy", rows)
    code = KILLED.format(meta=json.loads(json.dumps(json_safe(meta))))
    argv = [
        sys.executable,
        "-c",
        code,
        str(tmp_path / name),
        str(tmp_path / f"{name}-rows.npy"),
        str(flush_rows),
    ]
    assert subprocess.run(argv, timeout=120).returncode == 9
    assert not (tmp_path / f"{name}.npz").exists() and (tmp_path / f"{name}.npz.part").exists()
    return tmp_path / name


def _pass_rows() -> tuple[np.ndarray, dict]:
    """The quick pass as the runtime's rows (every column of COLUMNS)."""
    arrays, meta = ideal(helical(), HOB_RH, QUICK)
    n = arrays["t_s"].size
    cols = [arrays.get(c, np.zeros(n)) for c in COLUMNS]
    return np.column_stack(cols), dict(meta)


def test_replay_and_inspect_recover_a_killed_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows, meta = _pass_rows()
    rec = _killed_run(tmp_path, "job", rows, meta, flush_rows=10)
    with pytest.raises(ProfileError, match=r"killed run left job.npz.part: `hobsync replay .*job` or"):
        read_record(rec)
    twin = tmp_path / "twin"
    twin.mkdir()
    for f in tmp_path.glob("job.*"):
        (twin / f.name).write_bytes(f.read_bytes())
    whole = rows.shape[0] // 10 * 10  # flushed every 10 rows
    code, out, err = _cli(capsys, "replay", str(rec))
    assert code == 1  # no result: the outcome of a killed run is unknown
    assert err.strip() == f"recovered {rec}.npz from {rec}.npz.part ({whole} cycles)"
    assert "unknown" in out
    arrays, meta2, events = load(rec)
    assert arrays["t_s"].size == whole and meta2["recovered"] is True and events[0]["kind"] == "start"
    np.testing.assert_array_equal(arrays["act_C"], rows[:whole, COLUMNS.index("act_C")])
    code, out, err = _cli(capsys, "inspect", str(twin / "job"), *INSPECT)
    assert code == 0 and "ISO 1328-1:2013" in out
    assert err.strip() == f"recovered {twin}/job.npz from {twin}/job.npz.part ({whole} cycles)"


def test_rows_reach_the_part_every_flush_rows(tmp_path: Path) -> None:
    """1000 rows, flushed every 50, no events: a process killed after the last row leaves
    at least 950 of them (the runtime passes flush_rows = 0.1 s of cycles)."""
    rows = np.column_stack([np.arange(1000) * 0.002] + [np.ones(1000)] * (len(COLUMNS) - 1))
    meta = {"gear": {}, "hob": {}, "job": {}, "machine": {}, "cycle_s": 0.002, "swivel_deg": 0.0}
    code = KILLED.replace('rec.event(0.0, 0, "start", "go")\n', "")
    np.save(tmp_path / "rows.npy", rows)
    argv = [
        sys.executable,
        "-c",
        code.format(meta=meta),
        str(tmp_path / "k"),
        str(tmp_path / "rows.npy"),
        "50",
    ]
    assert subprocess.run(argv, timeout=120).returncode == 9
    recover(tmp_path / "k")
    arrays, _ = read_record(tmp_path / "k")
    assert arrays["t_s"].size >= 950
    # in-process: nothing before the 50th row, one write at it
    r = Recorder(tmp_path / "live", meta, flush_rows=50)
    for i in range(49):
        r.row(rows[i])
    assert r.part_path.stat().st_size == 0
    r.row(rows[49])
    assert r.part_path.stat().st_size == 50 * len(COLUMNS) * 8
    r.close()
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="flush_rows"):
            Recorder(tmp_path / "x", meta, flush_rows=bad)  # type: ignore[arg-type]


def test_recover_keeps_whole_rows_and_counts_the_dropped_bytes(tmp_path: Path) -> None:
    rows, meta = _pass_rows()
    part = tmp_path / "cut.npz.part"
    part.write_bytes(rows[:7].tobytes() + b"\x01" * 12)  # 12 bytes of a row being written
    sidecar = dict(json_safe(meta), columns=list(COLUMNS))
    (tmp_path / "cut.npz.part.meta.json").write_text(json.dumps(sidecar))
    got = recover_part(tmp_path / "cut")
    assert (got.cycles, got.dropped_bytes) == (7, 12)
    assert got.message().endswith("(7 cycles, 12 bytes of a partial row dropped)")
    arrays, meta2 = read_record(tmp_path / "cut")
    np.testing.assert_array_equal(arrays["t_s"], rows[:7, 0])
    assert meta2["recovered_dropped_bytes"] == 12 and meta2["recovered"] is True
    assert "result" not in meta2 and not part.exists()


@pytest.mark.parametrize(
    ("sidecar", "key"),
    [
        (None, "(file)"),
        (b"\xff\xfe garbage", "(file)"),
        (b"[1, 2]", "(file)"),
        (_deep(5000).encode(), "(file)"),
        (b'{"columns": []}', "meta.columns"),
        (b'{"columns": ["t_s", "t_s"]}', "meta.columns"),
    ],
)
@pytest.mark.parametrize("command", ["replay", "inspect"])
def test_a_part_without_a_good_sidecar_is_a_clear_error(
    sidecar: bytes | None, key: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows, _ = _pass_rows()
    (tmp_path / "job.npz.part").write_bytes(rows.tobytes())
    side = tmp_path / "job.npz.part.meta.json"
    if sidecar is not None:
        side.write_bytes(sidecar)
    _refused(capsys, command, tmp_path / "job", str(side), key)
    assert (tmp_path / "job.npz.part").exists()  # nothing lost


def test_the_recorder_writes_only_events_the_readers_accept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    meta = {"gear": {}, "hob": {}, "job": {}, "machine": {}, "cycle_s": 0.002, "swivel_deg": 0.0}
    rec = Recorder(tmp_path / "ev", meta)
    rec.event(
        float("nan"), 0, "alarm", "time unknown", axis="C", code=np.int64(0x8611), value=np.float32(1.5)
    )
    rec.close({"result": {"completed": False, "stop_reason": "fault", "cycles": 0}})
    events = read_events(tmp_path / "ev")
    assert events[0]["t_s"] is None and events[0]["code"] == 0x8611 and events[0]["value"] == 1.5
    code, out, _ = _cli(capsys, "replay", str(tmp_path / "ev"))
    assert code == 1 and "t = ? s C" in out
