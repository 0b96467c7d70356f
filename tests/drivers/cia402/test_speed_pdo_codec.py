"""PdoCodec (the per-cycle PDO encoding) gives the same bytes and values as canopen's
``Variable.raw`` path, on the real PDO maps of both drive profiles and a bit-field map."""

from __future__ import annotations

import random

import canopen
import pytest

from hobsync.drivers.cia402.profile import load_drive_profile
from hobsync.drivers.cia402.transport import PdoCodec, import_od
from tests.helpers.pair_cia402 import LEAN_PROFILE, PROFILE


def maps_for(profile_path: str) -> list[canopen.pdo.PdoMap]:
    """The profile's RPDO and TPDO maps built on a RemoteNode's object dictionary."""
    profile = load_drive_profile(profile_path)
    node = canopen.RemoteNode(5, import_od(profile.eds_path, 5))
    out = []
    for pdos, maps in ((profile.rpdos, node.rpdo.map), (profile.tpdos, node.tpdo.map)):
        for p in pdos:
            m = maps[p.number]
            m.clear()
            for o in p.objects:
                m.add_variable(o.index, o.subindex, o.bits)
            out.append(m)
    return out


def random_value(var: canopen.pdo.PdoVariable, rnd: random.Random) -> int:
    bits = var.length
    signed = var.od.data_type in (
        canopen.objectdictionary.INTEGER8,
        canopen.objectdictionary.INTEGER16,
        canopen.objectdictionary.INTEGER32,
    )
    return (
        rnd.randint(-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else rnd.randint(0, (1 << bits) - 1)
    )


@pytest.mark.parametrize("profile_path", [PROFILE, LEAN_PROFILE])
def test_codec_matches_variable_raw(profile_path: str) -> None:
    rnd = random.Random(7)
    maps = maps_for(profile_path)
    assert maps
    for m in maps:
        codec = PdoCodec(m)
        assert codec.indices == tuple(v.index for v in m.map)
        for _ in range(50):
            values = {v.index: random_value(v, rnd) for v in m.map}
            codec.encode(values)
            fast = bytes(m.data)
            for v in m.map:
                v.raw = values[v.index]
            assert fast == bytes(m.data)
            assert codec.decode() == {v.index: int(v.raw) for v in m.map} == values


def test_codec_handles_bit_fields_through_variable_raw() -> None:
    path = load_drive_profile(PROFILE).eds_path

    def bit_field_map() -> canopen.pdo.PdoMap:
        m = canopen.RemoteNode(5, import_od(path, 5)).rpdo.map[1]
        m.clear()
        m.add_variable(0x6040, 0, 16)
        m.add_variable(0x6060, 0, 4)  # a 4-bit field: not whole bytes
        m.add_variable(0x607A, 0, 32)
        return m

    m, ref = bit_field_map(), bit_field_map()
    codec = PdoCodec(m)
    values = {0x6040: 0x000F, 0x6060: 0x8, 0x607A: -123456}
    codec.encode(values)
    for v in ref.map:
        v.raw = values[v.index]
    assert bytes(m.data) == bytes(ref.data)
    assert codec.decode() == values


def test_codec_refuses_values_that_do_not_fit_and_short_frames() -> None:
    m = next(m for m in maps_for(LEAN_PROFILE) if any(v.index == 0x607A for v in m.map))
    codec = PdoCodec(m)
    with pytest.raises(ValueError, match="0x607A"):
        codec.encode({0x607A: 1 << 31})
    m.data = bytearray(2)  # as if a too-short frame had been received
    with pytest.raises(canopen.objectdictionary.ObjectDictionaryError, match="data bytes"):
        codec.decode()


def test_import_od_gives_every_caller_its_own_copy() -> None:
    path = load_drive_profile(PROFILE).eds_path
    a, b = import_od(path, 9), import_od(path, 9)
    assert a is not b and a[0x6040] is not b[0x6040]
    a[0x1017].default = 4321
    assert b[0x1017].default != 4321 and import_od(path, 9)[0x1017].default != 4321
    fresh = canopen.import_od(path, 9)
    assert sorted(fresh) == sorted(b)
    assert [
        (o.index, getattr(o, "default", None))
        for o in (b[i] for i in fresh if isinstance(b[i], canopen.objectdictionary.ODVariable))
    ] == [
        (o.index, getattr(o, "default", None))
        for o in (fresh[i] for i in fresh if isinstance(fresh[i], canopen.objectdictionary.ODVariable))
    ]
