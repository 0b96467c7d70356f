"""The recorder: the record format of record_format.py, events flushed at once, cycle rows
on disk at every event, an atomic npz at the end, and recovery after a killed run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.record.format import COLUMNS, read_events, read_record
from hobsync.controller.record.recorder import Recorder, load, recover

META = {
    "gear": {"teeth": 30},
    "hob": {"starts": 1},
    "job": {},
    "machine": {},
    "cycle_s": 0.002,
    "swivel_deg": 2.3,
}


def row(i: int) -> list[float]:
    return [i * 0.002] + [float(i + k) for k in range(len(COLUMNS) - 1)]


def test_record_roundtrip_through_record_format(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "run1", META)
    for i in range(10_000):  # more than one chunk
        rec.row(row(i))
    rec.event(1.0, 500, "alarm", "something", axis="C", code=0x8611)
    path = rec.close({"result": {"completed": True}})
    assert path == tmp_path / "run1.npz"
    arrays, meta = read_record(tmp_path / "run1")
    assert arrays["t_s"].size == 10_000
    assert arrays["t_s"][-1] == pytest.approx(9999 * 0.002)
    assert arrays[COLUMNS[5]][123] == 123 + 4
    assert meta["swivel_deg"] == 2.3 and meta["result"]["completed"] is True
    ev = read_events(tmp_path / "run1")
    assert ev == [
        {"t_s": 1.0, "cycle": 500, "kind": "alarm", "message": "something", "axis": "C", "code": 0x8611}
    ]
    assert not (tmp_path / "run1.npz.part").exists()
    _, _, ev2 = load(tmp_path / "run1.npz")
    assert ev2 == ev


def test_event_flushes_rows_and_event_at_once(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "run2", META)
    for i in range(7):
        rec.row(row(i))
    assert os.path.getsize(tmp_path / "run2.npz.part") == 0  # buffered
    rec.event(0.014, 7, "fault", "drive fault")
    assert os.path.getsize(tmp_path / "run2.npz.part") == 7 * len(COLUMNS) * 8
    line = (tmp_path / "run2.events.jsonl").read_text().strip()
    assert json.loads(line)["kind"] == "fault"
    rec.close()


def test_killed_run_is_recovered(tmp_path: Path) -> None:
    """A process that dies after an event (no close, no atomic rename): the rows up to the
    event and the events survive, and recover() turns them into a readable record."""
    code = f"""
import os
from hobsync.controller.record.recorder import Recorder
from hobsync.controller.record.format import COLUMNS
rec = Recorder({str(tmp_path / "run3")!r}, {META!r})
for i in range(50):
    rec.row([i * 0.002] + [1.0] * (len(COLUMNS) - 1))
rec.event(0.1, 50, "fault", "about to die")
for i in range(50, 60):
    rec.row([i * 0.002] + [1.0] * (len(COLUMNS) - 1))
os._exit(9)
"""
    proc = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert proc.returncode == 9
    assert not (tmp_path / "run3.npz").exists()
    recover(tmp_path / "run3")
    arrays, meta = read_record(tmp_path / "run3")
    assert arrays["t_s"].size == 50  # everything up to the last event
    assert meta["recovered"] is True
    assert read_events(tmp_path / "run3")[0]["message"] == "about to die"


def test_non_finite_values_in_meta_become_null(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "run4", {**META, "bad": float("inf")})
    rec.row(row(0))
    rec.row(row(1))
    rec.close()
    _, meta = read_record(tmp_path / "run4")
    assert meta["bad"] is None
    assert np.isfinite(read_record(tmp_path / "run4")[0]["t_s"]).all()


def test_a_run_aborted_before_its_first_cycle_leaves_a_valid_empty_record(tmp_path: Path) -> None:
    """0 cycles and the events: the runtime's readers accept it; readers that need motion
    (the default of read_record, used by hobsync inspect) refuse it with a clear message."""
    from hobsync.controller.errors import ProfileError

    rec = Recorder(tmp_path / "empty", META)
    rec.event(0.0, 0, "fault", "machine did not start: axis Y: never booted", axis="Y")
    rec.close({"result": {"completed": False, "cycles": 0, "aborted_before_start": True}})
    arrays, meta, events = load(tmp_path / "empty")
    assert arrays["t_s"].size == 0 and set(arrays) == set(COLUMNS)
    assert meta["result"]["aborted_before_start"] is True
    assert events[0]["axis"] == "Y"
    with pytest.raises(ProfileError, match=r"arrays.t_s: a record needs at least 2 cycles, this one has 0"):
        read_record(tmp_path / "empty")
    # one cycle: the same
    rec = Recorder(tmp_path / "one", META)
    rec.row(row(0))
    rec.close()
    assert load(tmp_path / "one")[0]["t_s"].size == 1
    with pytest.raises(ProfileError, match="this one has 1"):
        read_record(tmp_path / "one")
