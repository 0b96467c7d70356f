"""Bounded readers of record files, which are untrusted input: a ``.npz`` read member by
member (no pickles, every size checked before anything is allocated), bounded UTF-8 text,
and JSON of bounded nesting with finite numbers only.

Every failure is a :class:`~hobsync.controller.errors.Problem` (file, ``table.key``,
rule) raised in a :class:`~hobsync.controller.errors.ProfileError`; nothing read here
is trusted further than these checks.  The limits (:data:`MAX_RECORD_BYTES` ...) are
stated in :mod:`hobsync.controller.record.format`.
"""

from __future__ import annotations

import io
import json
import math
import re
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

from hobsync.controller.errors import Problem, ProfileError

#: the largest record: the ``.npz`` file, the sum of its members unpacked and a ``.part``
#: (10 million rows of the runtime's 26 columns: 5.7 hours of 2 ms cycles)
MAX_RECORD_BYTES = 2 * 2**30
#: the most members (arrays) a ``.npz`` record may hold
MAX_MEMBERS = 256
#: the largest meta JSON (in the ``.npz`` or the ``.part`` sidecar)
MAX_META_BYTES = 4 * 2**20
#: the largest events file, and the longest event line
MAX_EVENTS_BYTES = 64 * 2**20
MAX_EVENT_LINE_BYTES = 2**20
#: the deepest nesting of JSON arrays and objects
MAX_JSON_DEPTH = 32
#: the largest .npy header (numpy's own default)
MAX_NPY_HEADER_BYTES = 10_000
#: JSON integers beyond this magnitude are refused (they would not convert to float)
MAX_JSON_INT = 2**63

#: what a damaged zip archive raises inside :mod:`zipfile` (a bit flip, a truncation)
ZIP_ERRORS: tuple[type[BaseException], ...] = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    struct.error,
    OverflowError,
    NotImplementedError,  # "zip file version 10.9", an unknown compression method
)

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_depth(text: str) -> int:
    """The deepest nesting of arrays and objects in JSON ``text`` (strings left out),
    counted without recursion."""
    if text.count("[") + text.count("{") <= 1:
        return int("[" in text or "{" in text)
    bare = _JSON_STRING.sub('""', text).encode("utf-8", "surrogatepass")
    b = np.frombuffer(bare, dtype=np.uint8)
    step = np.zeros(b.size, dtype=np.int64)
    step[(b == ord("[")) | (b == ord("{"))] = 1
    step[(b == ord("]")) | (b == ord("}"))] = -1
    return int(np.cumsum(step).max(initial=0))


def _finite_float(s: str) -> float:
    v = float(s)
    if not math.isfinite(v):
        raise ValueError(f"the number {s[:30]} is out of range")
    return v


def _bounded_int(s: str) -> int:
    if len(s) > 20 or abs(v := int(s)) >= MAX_JSON_INT:
        raise ValueError(f"the integer {s[:30]}... is out of range (|n| < 2**63)")
    return v


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON (a non-finite number is written as null)")


def parse_json(text: str) -> Any:
    """JSON ``text`` parsed; ``ValueError`` (a plain message) when it is not JSON, nests
    deeper than :data:`MAX_JSON_DEPTH` or holds a non-finite or out-of-range number."""
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise ValueError(f"nested {depth} levels deep (at most {MAX_JSON_DEPTH})")
    try:
        return json.loads(
            text, parse_float=_finite_float, parse_int=_bounded_int, parse_constant=_no_constant
        )
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON: {exc}") from exc


def read_text(path: Path, limit_bytes: int, key: str = "(file)") -> str:
    """The UTF-8 text of ``path``, at most ``limit_bytes`` long (ProfileError otherwise)."""
    disp = str(path)
    try:
        size = path.stat().st_size
        if size > limit_bytes:
            raise ProfileError(
                [Problem(disp, key, f"{size} bytes, more than a record allows ({limit_bytes})")]
            )
        data = path.read_bytes()[:limit_bytes]
    except OSError as exc:
        raise ProfileError([Problem(disp, key, f"cannot be read: {exc.strerror or exc}")]) from exc
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProfileError([Problem(disp, key, f"not UTF-8 text (byte {exc.start})")]) from exc


def read_npz(npz: Path) -> dict[str, np.ndarray]:
    """Every array of a ``.npz`` record by name, read without pickles and within the
    bounds above; every problem of the archive or of a member raised together."""
    disp = str(npz)
    try:
        size = npz.stat().st_size
    except OSError as exc:
        raise ProfileError([Problem(disp, "(file)", f"cannot be read: {exc.strerror or exc}")]) from exc
    if size > MAX_RECORD_BYTES:
        raise ProfileError(
            [Problem(disp, "(file)", f"{size} bytes: more than a record allows ({MAX_RECORD_BYTES})")]
        )
    problems: list[Problem] = []
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(npz) as zf:
            infos = _members(disp, zf.infolist(), problems)
            for name, info in infos.items():
                try:
                    out[name] = _npy_array(zf.read(info))
                except ValueError as exc:
                    problems.append(Problem(disp, _member_key(name), f"not a readable array: {exc}"))
    except ZIP_ERRORS as exc:
        raise ProfileError(
            [Problem(disp, "(file)", f"not a readable .npz record ({type(exc).__name__}: {exc})")]
        ) from exc
    if problems:
        raise ProfileError(problems)
    return out


def _member_key(name: str) -> str:
    return "meta_json" if name == "meta_json" else f"arrays.{name}"


def _members(disp: str, infos: list[zipfile.ZipInfo], problems: list[Problem]) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by array name, checked before any is read."""
    if len(infos) > MAX_MEMBERS:
        raise ProfileError(
            [Problem(disp, "(file)", f"{len(infos)} members: more than a record holds ({MAX_MEMBERS})")]
        )
    total = sum(i.file_size for i in infos)
    if total > MAX_RECORD_BYTES:
        raise ProfileError(
            [
                Problem(
                    disp,
                    "(file)",
                    f"unpacks to {total} bytes: more than a record allows ({MAX_RECORD_BYTES})",
                )
            ]
        )
    out: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
        key = _member_key(name)
        if not info.filename.endswith(".npy"):
            problems.append(Problem(disp, key, f"the member {info.filename!r} is not a .npy array"))
        elif name in out:
            problems.append(Problem(disp, key, "appears twice in the archive"))
        elif info.flag_bits & 0x1:
            problems.append(Problem(disp, key, "is encrypted"))
        elif info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            problems.append(Problem(disp, key, f"uses the unsupported zip compression {info.compress_type}"))
        else:
            out[name] = info
    return out


def _npy_array(data: bytes) -> np.ndarray:
    """One ``.npy`` member parsed from its bytes: header checked, no object dtype (no
    pickle is ever loaded), the data exactly as long as the header says."""
    fp = io.BytesIO(data)
    version = npy_format.read_magic(fp)
    if version == (1, 0):
        shape, fortran, dtype = npy_format.read_array_header_1_0(fp, max_header_size=MAX_NPY_HEADER_BYTES)
    elif version == (2, 0):
        shape, fortran, dtype = npy_format.read_array_header_2_0(fp, max_header_size=MAX_NPY_HEADER_BYTES)
    else:
        raise ValueError(f".npy format version {version} is not supported")
    if dtype.hasobject:
        raise ValueError("an object array (a pickle): refused")
    count = math.prod(shape)
    need = count * dtype.itemsize
    offset = fp.tell()
    if len(data) - offset != need:
        raise ValueError(f"holds {len(data) - offset} bytes of data, its header {shape} {dtype} needs {need}")
    if dtype.itemsize == 0:
        raise ValueError(f"the data type {dtype} has no size")
    flat = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return flat.reshape(shape, order="F" if fortran else "C")
