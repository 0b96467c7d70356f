"""A profile fuzzer: every shipped profile, mutated (seeded, bounded in time), through
``hobsync check``.

* **No traceback, no hang**: every case ends with exit 0 (accepted) or exit 2 (every problem
  named: file, ``table.key``, rule), within a per-case time budget.
* **No impossible job accepted**: a catalogue of values that make a job impossible (found
  by trying to break the controller: a hob shift of 1e6 mm, crowning of 1e9 µm, a 1 mm
  blank, a hob speed of 1e-300 rpm, 1 or 2^62 counts per revolution, a node id of 200, a
  bus spec ``%%%:::``...) is applied to random bases; each must be refused, naming the key.

A case is a bundle: a job copied with its gear, hob, machine and drive profiles into a
temporary folder (references rewritten to paths), one file of it mutated.  The seed is in
every failure message; set ``HOBSYNC_FUZZ_SEED`` to repeat a run.
"""

from __future__ import annotations

import math
import os
import random
import signal
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from hobsync.controller.cli import main
from hobsync.controller.config.loader import builtin_dir
from tests.helpers.trees import key_paths

SEED = int(os.environ.get("HOBSYNC_FUZZ_SEED", "20261215"))
RANDOM_CASES = 260  #: structured mutations
BYTE_CASES = 60  #: byte-level mutations (encodings, truncation, nesting)
CASE_BUDGET_S = 5.0  #: one check may take this long (a hang fails the test)
TOTAL_BUDGET_S = 150.0

JOBS = sorted(builtin_dir("jobs").glob("*.toml"))
VALUES: list[Any] = [
    0,
    -1,
    1,
    2**62,
    -(2**62),
    200,
    0.0,
    -0.5,
    1e-300,
    1e300,
    -1e300,
    math.nan,
    math.inf,
    -math.inf,
    "",
    "x" * 5000,
    "right",
    "%%%:::",
    True,
    False,
    [],
    [1, 2],
    ["a"],
    {},
    {"k": 1},
]


def _bundle(tmp: Path, job: Path) -> dict[str, Path]:
    """The job and everything it names, copied into ``tmp`` with path references."""
    doc = tomllib.loads(job.read_text(encoding="utf-8"))
    while "extends" in doc["job"]:  # flatten the job's own extends chain
        base = tomllib.loads((builtin_dir("jobs") / f"{doc['job'].pop('extends')}.toml").read_text())
        for k, v in doc.items():
            base[k] = {**base.get(k, {}), **v} if isinstance(v, dict) else v
        doc = base
    files: dict[str, Path] = {}
    for key, kind in (("gear", "gears"), ("hob", "hobs"), ("machine", "machines")):
        src = builtin_dir(kind) / f"{doc['job'][key]}.toml"
        dst = tmp / f"{key}.toml"
        text = src.read_text(encoding="utf-8")
        if key == "machine":
            m = tomllib.loads(text)
            for letter, axis in m["axes"].items():
                drive = builtin_dir("drives") / f"{axis['drive']}.toml"
                copy = tmp / f"drive-{letter}.toml"
                d = tomllib.loads(drive.read_text(encoding="utf-8"))
                if "eds" in d:
                    d["eds"] = str(builtin_dir("drives") / d["eds"])
                copy.write_text(tomli_w.dumps(d), encoding="utf-8")
                axis["drive"] = copy.name
                files[f"drive-{letter}"] = copy
            text = tomli_w.dumps(m)
        dst.write_text(text, encoding="utf-8")
        doc["job"][key] = dst.name
        files[key] = dst
    (tmp / "job.toml").write_text(tomli_w.dumps(doc), encoding="utf-8")
    files["job"] = tmp / "job.toml"
    return files


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    for p in path[:-1]:
        doc = doc[p]
    doc[path[-1]] = value


def _delete(doc: Any, path: tuple[Any, ...]) -> None:
    for p in path[:-1]:
        doc = doc[p]
    if isinstance(doc, dict):
        doc.pop(path[-1], None)


def _mutate_structured(rng: random.Random, files: dict[str, Path]) -> str:
    name = rng.choice(sorted(files))
    path = files[name]
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    paths = [p for p in key_paths(doc, list_items=False) if p]
    what = rng.random()
    target = rng.choice(paths)
    if what < 0.15:
        _delete(doc, target)
        how = f"delete {target}"
    elif what < 0.25:
        parent = target[:-1]
        node = doc
        for p in parent:
            node = node[p]
        if isinstance(node, dict):
            node[f"unknown_{rng.randrange(100)}"] = rng.choice(VALUES[:14])
        how = f"unknown key under {parent}"
    else:
        value: Any = rng.choice(VALUES)
        if rng.random() < 0.3:  # a number of a random magnitude and sign
            value = rng.choice((-1, 1)) * 10 ** rng.uniform(-8, 12)
        _set(doc, target, value)
        how = f"{target} = {value!r:.60}"
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return f"{name}: {how}"


def _mutate_bytes(rng: random.Random, files: dict[str, Path]) -> str:
    name = rng.choice(sorted(files))
    path = files[name]
    raw = path.read_bytes()
    kind = rng.randrange(7)
    if kind == 0:
        data, how = raw[: rng.randrange(len(raw))], "truncated"
    elif kind == 1:
        b = bytearray(raw)
        for _ in range(rng.randrange(1, 8)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        data, how = bytes(b), "bit flips"
    elif kind == 2:
        data, how = raw.decode("utf-8").encode("utf-16"), "UTF-16"
    elif kind == 3:
        data, how = raw.replace(b'"', '"\u00e9'.encode("latin-1"), 1), "Latin-1 byte"
    elif kind == 4:
        depth = rng.choice((40, 500, 5000))
        data, how = raw + b"\nzz = " + b"[" * depth + b"]" * depth + b"\n", f"{depth}-deep array"
    elif kind == 5:
        data, how = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4096))), "random bytes"
    else:
        data, how = raw[:50] + b"\x00" + raw[50:], "NUL byte"
    path.write_bytes(data)
    return f"{name}: {how}"


#: (bundle file, key path, value, a key the refusal must name)
IMPOSSIBLE: list[tuple[str, tuple[Any, ...], Any, str]] = [
    ("job", ("job", "hob_shift_mm"), 1e6, "job.hob_shift_mm"),
    ("job", ("job", "hob_shift_mm"), -1000.0, "job.hob_shift_mm"),
    ("job", ("diagonal", "shift_per_feed"), -50.0, "diagonal.shift_per_feed"),
    ("job", ("crowning", "amount_um"), 1e9, "crowning.amount_um"),
    ("job", ("job", "blank_diameter_mm"), 1.0, "job.blank_diameter_mm"),
    ("job", ("cuts", 0, "hob_speed_rpm"), 1e-300, "cuts[0].hob_speed_rpm"),
    ("job", ("cuts", 0, "feed_mm_per_rev"), 1e-9, "cuts[0].feed_mm_per_rev"),
    ("job", ("cuts", 0, "depth_mm"), 500.0, "cuts[0].depth_mm"),
    ("machine", ("axes", "B", "counts_per_rev"), 1, "axes.B.counts_per_rev"),
    ("machine", ("axes", "C", "counts_per_rev"), 2**62, "axes.C.counts_per_rev"),
    ("machine", ("axes", "C", "address"), 200, "axes.C.address"),
    ("machine", ("buses", "can0", "spec"), "%%%:::", "buses.can0.spec"),
    ("machine", ("buses", "can0", "spec"), "", "buses.can0.spec"),
    ("machine", ("buses", "can0", "driver"), "nope", "buses.can0.driver"),
    ("machine", ("buses", "can0", "driver"), "modbus", "buses.can0.spec"),
    ("machine", ("machine", "cycle_ms"), 0.25, "machine.cycle_ms"),
    ("machine", ("axes", "X", "max_speed"), 1e300, "axes.X.max_speed"),
    ("drive-B", ("eds",), "job.toml", "eds"),
    ("drive-B", ("drive", "min_cycle_s"), 0.5, "machine.cycle_ms"),
    ("hob", ("hob", "outside_diameter_mm"), 1e300, "hob.outside_diameter_mm"),
    ("gear", ("gear", "teeth"), 10_000, "gear.teeth"),
]


class _Hang(Exception):
    pass


def _check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``hobsync check PATH`` in this process, within the per-case budget."""

    def alarm(*_: Any) -> None:
        raise _Hang

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_BUDGET_S)
    try:
        code = main(["check", str(path)])
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return code, capsys.readouterr().err


def _run_case(
    tmp: Path, rng: random.Random, mutate: Callable[[random.Random, dict[str, Path]], str], capsys: Any
) -> tuple[int, str, str]:
    files = _bundle(tmp, rng.choice(JOBS))
    how = mutate(rng, files)
    code, err = _check(files["job"], capsys)
    return code, err, how


def test_mutated_profiles_never_crash_or_hang(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = random.Random(SEED)
    t0 = time.monotonic()
    counts = {0: 0, 2: 0}
    for i in range(RANDOM_CASES + BYTE_CASES):
        case = tmp_path / f"case{i}"
        case.mkdir()
        mutate = _mutate_structured if i < RANDOM_CASES else _mutate_bytes
        try:
            code, err, how = _run_case(case, rng, mutate, capsys)
        except _Hang:
            pytest.fail(f"seed {SEED} case {i}: check did not answer within {CASE_BUDGET_S} s")
        except BaseException as exc:
            pytest.fail(f"seed {SEED} case {i}: {type(exc).__name__}: {exc!r} (a traceback, not exit 2)")
        assert code in (0, 2), f"seed {SEED} case {i} ({how}): exit {code}\n{err}"
        assert "Traceback" not in err, f"seed {SEED} case {i} ({how}):\n{err}"
        if code == 2:
            assert ": error: " in err and (" - " in err), f"seed {SEED} case {i} ({how}): {err}"
        counts[code] += 1
        assert time.monotonic() - t0 < TOTAL_BUDGET_S, f"fuzzing took over {TOTAL_BUDGET_S} s"
    total = sum(counts.values())
    summary = f"cases {total}: accepted {counts[0]}, refused {counts[2]}"
    assert total >= 300 and counts[2] > total // 3, summary


@pytest.mark.parametrize("case", range(len(IMPOSSIBLE)), ids=lambda i: "-".join(map(str, IMPOSSIBLE[i][1])))
def test_impossible_jobs_are_refused(case: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    name, path, value, key = IMPOSSIBLE[case]
    rng = random.Random(SEED + case)
    crowned = [builtin_dir("jobs") / "example-diagonal-crowned.toml"]
    jobs = JOBS if path[0] not in ("diagonal", "crowning") else crowned
    for attempt in range(2):  # two random bases
        work = tmp_path / f"a{attempt}"
        work.mkdir()
        files = _bundle(work, rng.choice(jobs))
        doc = tomllib.loads(files[name].read_text(encoding="utf-8"))
        _set(doc, path, value)
        files[name].write_text(tomli_w.dumps(doc), encoding="utf-8")
        code, err = _check(files["job"], capsys)
        assert code == 2, f"{name} {path} = {value!r} was accepted"
        assert "Traceback" not in err
        assert f": {key}: " in err, f"{name} {path} = {value!r}: the refusal does not name {key}:\n{err}"
