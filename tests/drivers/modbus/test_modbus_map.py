"""Register maps as data: loading, validation errors, value coding, request planning, RTU timing."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import pytest

from hobsync.controller.errors import ProfileError
from hobsync.drivers.base import Mode
from hobsync.drivers.modbus.objects import EXCEPTION_CODES, describe_exception
from hobsync.drivers.modbus.regmap import (
    Register,
    load_register_map,
    rtu_cycle_s,
    rtu_read_frame_bytes,
    rtu_transaction_s,
    rtu_write_frame_bytes,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DRIVES = ROOT / "profiles" / "drives"
SHIPPED = [DRIVES / "generic-modbus.toml", DRIVES / "delta-asda-b2.toml"]
BAD = sorted((HERE / "modbus_bad_maps").glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_maps_load(path: Path) -> None:
    rmap = load_register_map(path)
    assert rmap.modes
    # every cycle-read register is covered by exactly one planned request
    covered = [r.name for b in rmap.plan_reads(rmap.feedback_registers()) for r in b.registers]
    assert sorted(covered) == sorted(r.name for r in rmap.feedback_registers())


def _expectations(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    return [line.split(":", 1)[1].strip() for line in lines if line.startswith("# expect:")]


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.name)
def test_bad_map_is_refused_with_every_expected_problem(path: Path) -> None:
    expected = _expectations(path)
    assert expected, f"{path.name} has no '# expect:' line"
    with pytest.raises(ProfileError) as info:
        load_register_map(path)
    problems = [str(p) for p in info.value.problems]
    for want in expected:
        assert any(want in p for p in problems), f"{want!r} not among {problems}"
    assert all(p.startswith(f"{path}: ") for p in problems), "every problem names the file"
    # nothing reported beyond the expectations: no follow-on noise
    assert len(problems) == len(expected)


def test_bad_maps_cover_the_required_rules() -> None:
    names = {p.name for p in BAD}
    assert {"overlap.toml", "last_address.toml", "unknown_type.toml", "readonly_control.toml"} <= names


def test_missing_file_is_a_profile_error() -> None:
    with pytest.raises(ProfileError, match=r"nope\.toml: \(file\): cannot read"):
        load_register_map(HERE / "nope.toml")


@pytest.mark.parametrize(
    ("rtype", "order", "value", "words"),
    [
        ("i32", "high_first", 0x00010002, [0x0001, 0x0002]),
        ("i32", "low_first", 0x00010002, [0x0002, 0x0001]),
        ("i32", "high_first", -2, [0xFFFF, 0xFFFE]),
        ("i32", "low_first", -2, [0xFFFE, 0xFFFF]),
        ("u32", "low_first", 3000, [0x0BB8, 0x0000]),  # Delta's example: 0BB8H then 0000H at 0112H
        ("i16", "high_first", -1, [0xFFFF]),
        ("u16", "high_first", 0xABCD, [0xABCD]),
    ],
)
def test_word_order_and_sign(rtype: str, order: str, value: int, words: list[int]) -> None:
    reg = Register("r", 0x10, rtype, word_order=order)
    assert reg.encode(value) == words
    assert reg.decode(words) == value


def test_f32_both_word_orders() -> None:
    hi, lo = struct.unpack(">HH", struct.pack(">f", 1.5))
    assert Register("f", 0, "f32").encode(1.5) == [hi, lo]
    assert Register("f", 0, "f32", word_order="low_first").encode(1.5) == [lo, hi]
    assert Register("f", 0, "f32", word_order="low_first").decode([lo, hi]) == 1.5


def test_scale_converts_drive_units_to_register_units() -> None:
    # Delta P1-09: 0.1 r/min per raw unit at 100 000 counts/rev = 166.67 counts/s per raw unit
    reg = Register("speed", 0x0112, "i32", scale=100_000 / 600, word_order="low_first")
    words = reg.encode(500_000)  # 300 r/min
    assert words == [3000, 0]
    assert reg.decode(words) == pytest.approx(500_000)


@pytest.mark.parametrize(("rtype", "value"), [("i16", 40_000), ("u16", -1), ("i32", 1 << 31), ("u32", -5)])
def test_encode_refuses_values_that_do_not_fit(rtype: str, value: int) -> None:
    with pytest.raises(ValueError, match="does not fit"):
        Register("r", 0, rtype).encode(value)


def test_plan_reads_merges_consecutive_registers_within_the_word_limit() -> None:
    rmap = load_register_map(ROOT / "profiles" / "drives" / "generic-modbus.toml")
    blocks = rmap.plan_reads(rmap.feedback_registers())
    assert [(b.start, b.count) for b in blocks] == [(0x10, 6)]
    small = dataclasses.replace(rmap, access=dataclasses.replace(rmap.access, max_read_words=4))
    planned = small.plan_reads(small.feedback_registers())
    assert [(b.start, b.count) for b in planned] == [(0x10, 4), (0x14, 2)]


def test_plan_reads_does_not_read_across_gaps() -> None:
    rmap = load_register_map(ROOT / "profiles" / "drives" / "delta-asda-b2.toml")
    blocks = rmap.plan_reads(rmap.feedback_registers())
    assert [(b.start, b.count) for b in blocks] == [(0x0002, 1), (0x0012, 4), (0x005C, 1)]
    assert all(b.count <= rmap.access.max_read_words for b in blocks)


def test_rtu_frame_sizes_and_times_at_115200_baud() -> None:
    # 115200 8N1: 86.8 µs per character, t3.5 fixed at 1.75 ms (Modbus over serial line V1.0)
    assert rtu_transaction_s(*rtu_write_frame_bytes(6, 1), 115200) == pytest.approx(4.89e-3, abs=0.01e-3)
    assert rtu_transaction_s(*rtu_write_frame_bytes(16, 2), 115200) == pytest.approx(5.32e-3, abs=0.01e-3)
    assert rtu_transaction_s(*rtu_read_frame_bytes(6), 115200) == pytest.approx(5.67e-3, abs=0.01e-3)
    # Delta's 10 ms silence before and after each message pushes an FC06 past 20 ms
    assert rtu_transaction_s(8, 8, 115200, silence_s=0.010) == pytest.approx(21.39e-3, abs=0.01e-3)
    # at 9600 baud t3.5 is 3.5 characters, not the fixed 1.75 ms
    assert rtu_transaction_s(8, 8, 9600) == pytest.approx(16 * 10 / 9600 + 2 * 3.5 * 10 / 9600)


def test_rtu_cycle_of_the_shipped_maps() -> None:
    generic = load_register_map(ROOT / "profiles" / "drives" / "generic-modbus.toml")
    delta = load_register_map(ROOT / "profiles" / "drives" / "delta-asda-b2.toml")
    # generic: FC16 of the 32-bit setpoint + FC03 of 6 words, 0.2 ms turnaround each
    assert rtu_cycle_s(generic, 115200) == pytest.approx(5.32e-3 + 5.67e-3 + 0.4e-3, abs=0.02e-3)
    assert rtu_cycle_s(delta, 115200) > 0.08  # 4 transactions of > 20 ms
    assert rtu_cycle_s(generic, 9600) > rtu_cycle_s(generic, 115200)
    assert set(delta.modes) == {Mode.PROFILE_VELOCITY}


@pytest.mark.parametrize(
    ("code", "words"),
    [
        (0x01, "illegal function"),
        (0x02, "illegal data address"),
        (0x03, "illegal data value"),
        (0x04, "server device failure"),
        (0x05, "acknowledge"),
        (0x06, "busy"),
        (0x08, "memory parity"),
        (0x0A, "gateway path unavailable"),
        (0x0B, "gateway target device failed to respond"),
    ],
)
def test_exception_codes_are_decoded(code: int, words: str) -> None:
    text = describe_exception(code)
    assert words in text
    assert f"{code:02X}" in text


def test_unknown_exception_code_is_named_not_hidden() -> None:
    assert "not a standard" in describe_exception(0x42)
    assert set(EXCEPTION_CODES) == {1, 2, 3, 4, 5, 6, 8, 0x0A, 0x0B}
