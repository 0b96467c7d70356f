"""A record fuzzer: small valid records, mutated at random (seeded), through ``hobsync
replay`` and ``hobsync inspect`` in-process.

Every outcome must be exit 0, 1 or 2; exit 2 with ``error:`` and every problem naming a
file and a key; no exception, no case over its time budget; and a mutated record that is
accepted must read back consistently (finite arrays where required, an outcome that
agrees with the exit code, an inspection of the meta's gear).  The seed is printed in
every failure: ``HOBSYNC_FUZZ_SEED=N`` replays one run, ``HOBSYNC_FUZZ_CASES=N`` makes it
longer.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import re
import signal
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.cli import main
from hobsync.controller.inspect import synthetic as sy
from hobsync.controller.kinematics.helicoid import Gear, Hand
from hobsync.controller.record.format import (
    COLUMNS,
    PHASE_CODES,
    json_safe,
    read_events,
    read_record,
    run_outcome,
    write_record,
)
from hobsync.controller.record.recorder import load
from tests.helpers.inspect_scenarios import HOB_RH, QUICK
from tests.helpers.trees import key_paths

CASES = int(os.environ.get("HOBSYNC_FUZZ_CASES", 400))  #: mutated records per run (more for a soak)
CASE_BUDGET_S = 10.0  #: a case (replay and inspect) over this is a hang
INSPECT_ARGS = ["--profile-points", "3", "--helix-points", "3"]
PROBLEM_LINE = re.compile(r"^  - (?P<file>\S.*?): (?P<key>[^:]+): (?P<rule>.+)$")


# -- the valid records the mutations start from ------------------------------------------------
@dataclass
class Base:
    """A valid record in memory: its arrays (COLUMNS order first), meta and event lines."""

    name: str
    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]
    events: list[dict[str, Any]]
    npz_bytes: bytes = b""


def _runtime_columns(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The synthetic pass with the runtime's further columns, as the runtime writes them."""
    n = arrays["t_s"].size
    out = {c: arrays[c] for c in COLUMNS if c in arrays}
    out["sync_error_arcsec"] = np.zeros(n)
    for a in "BCXYZ":
        out[f"vel_{a}"] = np.gradient(arrays[f"act_{a}"], arrays["t_s"])
    out["phase"] = np.full(n, float(PHASE_CODES["cut"]))
    out["coupling"] = np.full(n, 2.0)
    out["stopping"] = np.zeros(n)
    out["cut"] = np.zeros(n)
    out["face_fraction"] = np.linspace(0.0, 1.0, n)
    out["feed_scale"] = np.ones(n)
    out["hob_override"] = np.ones(n)
    out["part"] = np.ones(n)
    return {c: out[c] for c in COLUMNS}


def _bases() -> list[Base]:
    out = []
    for name, gear in (
        ("spur", Gear(2.0, 12, 0.0, Hand.RIGHT, 20.0, 4.0)),
        ("helical", Gear(2.0, 12, 15.0, Hand.LEFT, 20.0, 4.0)),
    ):
        arrays, meta = sy.ideal_record(gear, HOB_RH, QUICK)
        arrays = _runtime_columns(arrays)
        meta = dict(meta, columns=list(COLUMNS))
        if name == "helical":
            meta["result"] = {"completed": True, "stop_reason": None, "cycles": arrays["t_s"].size}
            meta["result"].update(homed=["B", "C"], phase_deg=1.5, aborted_before_start=False)
        events = [
            {"t_s": 0.0, "cycle": 0, "kind": "start", "message": "go"},
            {"t_s": 1.0, "cycle": 20, "kind": "alarm", "message": "sync window", "axis": "C", "code": 33297},
        ]
        out.append(Base(name, arrays, meta, events))
    # a run that ended before its first cycle: 0 rows, a result
    empty = {c: np.zeros(0) for c in COLUMNS}
    meta0 = dict(out[0].meta, result={"completed": False, "stop_reason": "no boot", "cycles": 0})
    meta0["result"]["aborted_before_start"] = True
    out.append(Base("empty", empty, meta0, [{"t_s": 0.0, "cycle": 0, "kind": "fault", "message": "Y"}]))
    return out


# -- writing a case ---------------------------------------------------------------------------
def _save_npz(path: Path, arrays: dict[str, Any], meta_text: str | np.ndarray | None) -> None:
    """An .npz exactly as given (no normalisation: wrong dtypes and shapes stay)."""
    members: dict[str, Any] = dict(arrays)
    if meta_text is not None:
        members["meta_json"] = meta_text if isinstance(meta_text, np.ndarray) else np.array(meta_text)
    with open(path, "wb") as f:
        np.savez(f, **members)


def _events_text(events: list[Any]) -> str:
    return "".join(json.dumps(json_safe(e)) + "\n" for e in events)


def _deep_json(rng: random.Random) -> str:
    depth = rng.choice([33, 40, 200, 5000, 100_000])
    kind = rng.choice(["[", "{"])
    if kind == "[":
        return "[" * depth + "]" * depth
    return '{"a": ' * depth + "1" + "}" * depth


WRONG_VALUES: list[Any] = [
    None,
    True,
    False,
    0,
    -1,
    -5,
    10000,
    1e300,
    -1e300,
    1e-300,
    2**70,
    "30",
    "",
    "\u00e9\udc80",
    [],
    {},
    [1, 2],
    {"a": 1},
    0.5,
]


def _set(meta: Any, path: tuple[Any, ...], value: Any, *, delete: bool = False) -> None:
    for p in path[:-1]:
        meta = meta[p]
    if delete:
        del meta[path[-1]]
    else:
        meta[path[-1]] = value


SENTINEL = "__FUZZ_RAW__"


def _meta_text(meta: dict[str, Any], raw: str | None = None) -> str:
    text = json.dumps(json_safe(meta))
    return text.replace(json.dumps(SENTINEL), raw) if raw is not None else text


# -- the mutations: each writes a record NAME in a folder and returns a label ------------------
Mutation = Callable[[random.Random, Base, Path], str]


def m_bytes(rng: random.Random, base: Base, rec: Path) -> str:
    """Truncation, bit flips, byte insertions and deletions of the .npz."""
    data = bytearray(base.npz_bytes)
    how = rng.choice(["truncate", "flip", "insert", "delete", "empty", "zero_tail"])
    if how == "truncate":
        data = data[: rng.randrange(len(data))]
    elif how == "flip":
        for _ in range(rng.choice([1, 1, 2, 8])):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
    elif how == "insert":
        i = rng.randrange(len(data))
        data[i:i] = bytes(rng.randrange(256) for _ in range(rng.choice([1, 3, 100])))
    elif how == "delete":
        i = rng.randrange(len(data))
        del data[i : i + rng.choice([1, 7, 300])]
    elif how == "empty":
        data = bytearray()
    else:
        i = rng.randrange(len(data))
        data[i:] = bytes(len(data) - i)
    (rec.parent / (rec.name + ".npz")).write_bytes(bytes(data))
    (rec.parent / (rec.name + ".events.jsonl")).write_text(_events_text(base.events))
    return f"bytes:{how}"


def _bad_array(rng: random.Random, a: np.ndarray) -> tuple[str, Any]:
    a = np.asarray(a).ravel()  # an earlier mutation may have left any shape or type
    a = a.astype(np.float64) if a.dtype.kind in "iuf" else np.zeros(a.size)
    n = a.size
    how = rng.choice(
        [
            "nan",
            "inf",
            "1e300",
            "short",
            "long",
            "int",
            "str",
            "complex",
            "bool",
            "2d",
            "object",
            "const",
            "rev",
        ]
    )
    if how in ("nan", "inf", "1e300"):
        b = a.copy()
        if n:
            b[rng.randrange(n) :] = {"nan": np.nan, "inf": np.inf, "1e300": 1e300}[how] * rng.choice([1, -1])
        return how, b
    values: dict[str, Callable[[], Any]] = {
        "short": lambda: a[: max(n - rng.randrange(1, 5), 0)],
        "long": lambda: np.r_[a, a[:3]],
        "int": lambda: np.round(np.clip(np.nan_to_num(a), -1e15, 1e15)).astype(np.int64),
        "str": lambda: a.astype(str),
        "complex": lambda: a.astype(np.complex128),
        "bool": lambda: a > 0,
        "2d": lambda: np.c_[a, a],
        "object": lambda: np.array([float(x) for x in a] + [None], dtype=object),
        "const": lambda: np.full(n, a[0] if n else 0.0),
        "rev": lambda: a[::-1].copy(),
    }
    return how, values[how]()


def m_array(rng: random.Random, base: Base, rec: Path) -> str:
    """One or more arrays replaced by a bad one, or left out, or an extra array."""
    arrays = dict(base.arrays)
    labels = []
    for _ in range(rng.choice([1, 1, 2])):
        name = rng.choice(sorted(arrays))
        if rng.random() < 0.15:
            del arrays[name]
            labels.append(f"drop {name}")
            continue
        how, arrays[name] = _bad_array(rng, np.asarray(arrays[name]))
        labels.append(f"{name}={how}")
    if rng.random() < 0.1:
        arrays["act_A"] = np.full(base.arrays["t_s"].size, rng.choice([0.0, 1e300, np.nan, 15.0]))
        labels.append("act_A")
    _save_npz(rec.parent / (rec.name + ".npz"), arrays, _meta_text(base.meta))
    (rec.parent / (rec.name + ".events.jsonl")).write_text(_events_text(base.events))
    return "array:" + ",".join(labels)


#: the meta keys the readers use: a mutation picks one of them half of the time
USED_META = [
    ("gear",),
    ("hob",),
    ("job",),
    ("machine",),
    ("cycle_s",),
    ("swivel_deg",),
    ("columns",),
    ("result",),
    ("gear", "teeth"),
    ("gear", "normal_module_mm"),
    ("gear", "helix_angle_deg"),
    ("gear", "hand"),
    ("gear", "normal_pressure_angle_deg"),
    ("gear", "face_width_mm"),
    ("gear", "profile_shift"),
    ("gear", "tip_diameter_mm"),
    ("gear", "root_diameter_mm"),
    ("hob", "starts"),
    ("hob", "outside_diameter_mm"),
    ("hob", "pitch_diameter_mm"),
    ("hob", "length_mm"),
    ("hob", "hand"),
    ("job", "face_z0_mm"),
    ("job", "cuts"),
    ("job", "blank_diameter_mm"),
]


def m_meta(rng: random.Random, base: Base, rec: Path) -> str:
    """Meta keys dropped, of the wrong type, huge or negative, nested too deep, not text."""
    meta = json.loads(json.dumps(base.meta))
    raw = None
    labels = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        paths = key_paths(meta)
        used = [p for p in USED_META if p in paths or p[:-1] in paths or len(p) == 1]
        path = rng.choice(used if used and rng.random() < 0.5 else paths)
        parent = _get(meta, path[:-1])
        if not ((isinstance(parent, dict) and isinstance(path[-1], str)) or path in paths):
            continue  # an earlier mutation replaced the table
        how = rng.choice(["drop", "wrong", "wrong", "deep", "scale"])
        present = path in paths  # else a key the base has not got (added, not dropped)
        if how == "drop" and present:
            _set(meta, path, None, delete=True)
        elif how == "scale" and present:
            value = _get(meta, path)
            if isinstance(value, int | float) and not isinstance(value, bool):
                _set(meta, path, value * rng.choice([-1, 1e6, 1e-6, 1.01, 0]))
        elif how == "deep" and raw is None:
            raw = _deep_json(rng)
            _set(meta, path, SENTINEL)
        else:
            _set(meta, path, rng.choice(WRONG_VALUES))
        labels.append(f"{how} {'.'.join(map(str, path))}")
    text: str | np.ndarray = _meta_text(meta, raw)
    if rng.random() < 0.05:
        text = np.array(text.encode("utf-8")[:-3] + b"\xff\xfe")  # bytes, not a string
        labels.append("bytes meta")
    elif rng.random() < 0.05:
        text = np.array([text, text])
        labels.append("1-d meta")
    _save_npz(rec.parent / (rec.name + ".npz"), base.arrays, text)
    (rec.parent / (rec.name + ".events.jsonl")).write_text(_events_text(base.events))
    return "meta:" + ";".join(labels)


def _get(meta: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        meta = meta[p]
    return meta


def m_motion(rng: random.Random, base: Base, rec: Path) -> str:
    """Plausible motion errors (offsets, scale, noise, steps) that a reader must accept or
    refuse cleanly: they reach the envelope and the measurement."""
    arrays = dict(base.arrays)
    labels = []
    for _ in range(rng.choice([1, 2, 3])):
        name = rng.choice([f"{p}_{a}" for p in ("act", "cmd") for a in "BCXYZ"] + ["t_s"])
        a = arrays[name].copy()
        n = a.size
        how = rng.choice(["offset", "scale", "noise", "step", "reverse_tail"])
        size = rng.choice([1e-6, 1e-3, 0.1, 10.0, 1e3])
        if how == "offset":
            a += size * rng.choice([-1, 1])
        elif how == "scale":
            a *= 1 + size * 1e-3 * rng.choice([-1, 1])
        elif how == "noise":
            a += np.random.default_rng(rng.randrange(2**32)).normal(0.0, size, n)
        elif how == "step" and n:
            a[rng.randrange(n) :] += size
        elif n:
            i = rng.randrange(n)
            a[i:] = a[i:][::-1]
        arrays[name] = a
        labels.append(f"{name} {how} {size:g}")
    write_record(rec, arrays, base.meta, events=base.events)
    return "motion:" + ",".join(labels)


def m_events(rng: random.Random, base: Base, rec: Path) -> str:
    """The events file: binary garbage, non-object lines, deep JSON, huge or bad lines."""
    lines = [json.dumps(e) for e in base.events]
    how = rng.choice(["garbage", "nonobject", "deep", "huge", "latin1", "nan", "truncate", "fields"])
    data: bytes
    if how == "garbage":
        data = bytes(rng.randrange(256) for _ in range(rng.choice([10, 500, 5000])))
    else:
        bad = {
            "nonobject": rng.choice(["[1, 2]", "3", '"text"', "null", "true"]),
            "deep": _deep_json(rng),
            "huge": json.dumps({"t_s": 0.0, "kind": "x", "message": "x" * (2**20 + 10)}),
            "nan": '{"t_s": NaN, "kind": "x", "message": "y"}',
            "fields": json.dumps(
                rng.choice(
                    [
                        {"t_s": "0", "kind": "x", "message": "y"},
                        {"t_s": 0.0, "kind": 5, "message": "y"},
                        {"t_s": 0.0, "kind": "x"},
                        {"t_s": 0.0, "kind": "x", "message": "y", "cycle": 1.5},
                        {"t_s": 0.0, "kind": "x", "message": "y", "axis": 3},
                        {"t_s": 1e400, "kind": "x", "message": "y"},
                    ]
                )
            ).replace("Infinity", "1e400"),
        }.get(how, "")
        lines.insert(rng.randrange(len(lines) + 1), bad)
        data = "\n".join(lines).encode("utf-8")
        if how == "latin1":
            data = data + '\n{"t_s": 0, "kind": "x", "message": "caf\u00e9"}'.encode("latin-1")
        elif how == "truncate":
            data = data[: rng.randrange(len(data))]
    write_record(rec, base.arrays, base.meta)
    (rec.parent / (rec.name + ".events.jsonl")).write_bytes(data)
    return f"events:{how}"


def m_part(rng: random.Random, base: Base, rec: Path) -> str:
    """A killed run's leftovers: NAME.npz.part and its meta sidecar, damaged or not."""
    cols = list(base.arrays)
    rows = (
        np.column_stack([base.arrays[c] for c in cols])
        if base.arrays["t_s"].size
        else np.zeros((0, len(cols)))
    )
    data = rows.astype(np.float64).tobytes()
    meta = {k: v for k, v in base.meta.items() if k != "result"}
    meta["columns"] = cols
    sidecar: bytes | None = json.dumps(json_safe(meta)).encode()
    how = rng.choice(["clean", "partial", "garbage_tail", "no_sidecar", "bad_sidecar", "columns", "empty"])
    if how == "partial" and data:
        data = data[: rng.randrange(len(data))]
    elif how == "garbage_tail":
        data += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
    elif how == "no_sidecar":
        sidecar = None
    elif how == "bad_sidecar":
        sidecar = rng.choice(
            [b"\xff\xfe\x00garbage", b"[1, 2, 3]", b"", _deep_json(rng).encode(), b'{"columns": 5}', b"{"]
        )
    elif how == "columns":
        meta["columns"] = rng.choice([[], ["t_s", "t_s"], cols[:-1], [*cols, "extra"], [1, 2], "t_s"])
        sidecar = json.dumps(meta).encode()
    elif how == "empty":
        data = b""
    part = rec.parent / (rec.name + ".npz.part")
    part.write_bytes(data)
    if sidecar is not None:
        (rec.parent / (rec.name + ".npz.part.meta.json")).write_bytes(sidecar)
    (rec.parent / (rec.name + ".events.jsonl")).write_text(_events_text(base.events))
    return f"part:{how}"


def m_result(rng: random.Random, base: Base, rec: Path) -> str:
    """``meta.result`` that contradicts the rows or has the wrong types."""
    meta = json.loads(json.dumps(base.meta))
    n = base.arrays["t_s"].size
    result = rng.choice(
        [
            {"completed": True, "cycles": -5},
            {"completed": True, "cycles": n + 1},
            {"completed": "yes", "cycles": n},
            {"cycles": n},
            {"completed": True, "cycles": n, "stop_reason": 5},
            {"completed": True, "cycles": float(n)},
            {"completed": False, "cycles": n, "aborted_before_start": True},
            {"completed": True, "cycles": n, "homed": "BC"},
            {"completed": True, "cycles": n, "phase_deg": "1.5"},
            [],
            "completed",
        ]
    )
    meta["result"] = result
    write_record(rec, base.arrays, meta, events=base.events)
    return f"result:{result!r}"[:60]


MUTATIONS: list[Mutation] = [
    m_bytes,
    m_bytes,
    m_array,
    m_array,
    m_meta,
    m_meta,
    m_motion,
    m_events,
    m_part,
    m_result,
]


# -- running a case ---------------------------------------------------------------------------
class CaseTimeout(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout(f"over the {CASE_BUDGET_S} s budget")


@dataclass
class Outcome:
    code: int
    out: str
    err: str
    seconds: float


def _run_cli(argv: list[str]) -> Outcome:
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return Outcome(code, out.getvalue(), err.getvalue(), time.perf_counter() - t0)


def _check_error(o: Outcome) -> list[str]:
    """An exit-2 message: ``error:`` and every problem line naming a file and a key."""
    lines = o.err.splitlines()
    errors = [ln for ln in lines if ": error: " in ln]
    if not errors:
        return [f"exit 2 without an error line: {o.err[:300]!r}"]
    problems = [PROBLEM_LINE.match(ln) for ln in lines if ln.startswith("  - ")]
    if not problems or not all(problems):
        return [f"exit 2 without problems naming a file and a key: {o.err[:300]!r}"]
    return []


def _check_accepted(rec: Path, o: Outcome, command: str) -> list[str]:
    """A record a command accepted reads back consistently (``inspect`` reads no events)."""
    arrays, meta = load(rec)[:2] if command == "replay" else read_record(rec)
    t = arrays["t_s"]
    bad = []
    if t.size >= 2 and not (np.diff(t) > 0).all():
        bad.append("t_s not increasing")
    for name in ("t_s", "sync_error_um"):
        if not np.isfinite(arrays[name]).all():
            bad.append(f"{name} not finite")
    for name, a in arrays.items():
        if a.shape != t.shape:
            bad.append(f"{name} shape {a.shape}")
        if name.startswith(("act_", "cmd_")):
            known = a[np.argmax(~np.isnan(a)) :] if (~np.isnan(a)).any() else a[:0]
            if not np.isfinite(known).all():
                bad.append(f"{name} has NaN or inf after its first known value")
    if command == "replay" and (o.code == 0) != (run_outcome(meta) == "completed"):
        bad.append(f"replay exit {o.code} but the outcome is {run_outcome(meta)}")
    if command == "inspect":
        if o.code != 0:
            bad.append(f"inspect exit {o.code}")
        if o.out.lstrip().startswith("{"):
            report = json.loads(o.out)
            if report["summary"]["teeth"] != meta["gear"]["teeth"]:
                bad.append("inspected a gear of another tooth count than the meta's")
            if not 1 <= report["iso1328_2013"]["overall_class"] <= 12:
                bad.append("class out of 1..12")
    return bad


@dataclass
class Tally:
    cases: int = 0
    runs: int = 0
    exit_codes: Counter[str] = field(default_factory=Counter)
    kinds: Counter[str] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    slowest_s: float = 0.0

    def text(self, seed: int, seconds: float) -> str:
        codes = ", ".join(f"{k}: {v}" for k, v in sorted(self.exit_codes.items()))
        return (
            f"record fuzzer seed {seed}: {self.cases} cases, {self.runs} command runs in {seconds:.1f} s "
            f"(slowest {self.slowest_s:.2f} s); exits {codes}; "
            f"tracebacks and bad outcomes: {len(self.failures)}"
        )


def _one_case(rng: random.Random, base: Base, folder: Path, tally: Tally) -> None:
    mutation = rng.choice(MUTATIONS)
    folder.mkdir()
    rec = folder / "rec"
    label = f"{base.name} {mutation(rng, base, rec)}"
    tally.kinds[label.split(":")[0]] += 1
    commands = ["inspect", "replay"]
    if label.split()[1].startswith("part:"):
        # each command must recover a .part itself: give each its own copy
        twin = folder / "twin"
        twin.mkdir()
        for f in folder.iterdir():
            if f.is_file():
                (twin / f.name).write_bytes(f.read_bytes())
        plan = [("inspect", rec), ("replay", twin / "rec")]
    else:
        plan = [(c, rec) for c in commands]
    for command, path in plan:
        argv = [command, str(path)]
        if command == "inspect":
            argv += INSPECT_ARGS + (["--json"] if rng.random() < 0.5 else [])
        signal.setitimer(signal.ITIMER_REAL, CASE_BUDGET_S)
        try:
            o = _run_cli(argv)
        except BaseException as exc:  # the fuzzer's finding: any exception is a failure
            tally.failures.append(f"{label}: {command} raised\n{traceback.format_exc(limit=-6)}")
            if isinstance(exc, KeyboardInterrupt):
                raise
            continue
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        tally.runs += 1
        tally.slowest_s = max(tally.slowest_s, o.seconds)
        tally.exit_codes[f"{command} {o.code}"] += 1
        if o.code not in (0, 1, 2):
            tally.failures.append(f"{label}: {command} exit {o.code}")
        elif o.code == 2:
            tally.failures += [f"{label}: {command}: {b}" for b in _check_error(o)]
        else:
            try:
                bad = _check_accepted(path, o, command)
            except Exception:
                bad = [f"accepted, but does not read back:\n{traceback.format_exc(limit=-4)}"]
            tally.failures += [f"{label}: {command}: {b}" for b in bad]


def test_record_fuzzer(tmp_path: Path, record_property: Any) -> None:
    seed = int(os.environ.get("HOBSYNC_FUZZ_SEED", random.SystemRandom().randrange(2**31)))
    rng = random.Random(seed)
    bases = _bases()
    for b in bases:
        b.npz_bytes = write_record(tmp_path / f"base-{b.name}", b.arrays, b.meta).read_bytes()
        assert (
            read_events(write_record(tmp_path / f"ev-{b.name}", b.arrays, b.meta, events=b.events))
            == b.events
        )
    old = signal.signal(signal.SIGALRM, _alarm)
    tally = Tally()
    t0 = time.perf_counter()
    try:
        for i in range(CASES):
            _one_case(rng, rng.choice(bases), tmp_path / f"case{i:04d}", tally)
            tally.cases += 1
    finally:
        signal.signal(signal.SIGALRM, old)
    seconds = time.perf_counter() - t0
    summary = tally.text(seed, seconds)
    record_property("record_fuzzer", summary)
    print(summary, dict(tally.kinds))
    assert not tally.failures, summary + "\n" + "\n".join(tally.failures[:20])
    assert tally.cases >= 300, summary
    assert tally.exit_codes["replay 2"] + tally.exit_codes["inspect 2"] > 0, summary
    assert tally.exit_codes["replay 0"] + tally.exit_codes["replay 1"] > 0, summary
