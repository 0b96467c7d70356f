"""The digital inputs 0x60FD (a tooth-gap probe) in the CiA 402 drive profile, the EDS and
the PDO codec; the simulator's pre-cut gear that sets the probe bit."""

from __future__ import annotations

import struct
from pathlib import Path

import canopen
import pytest

from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402.keys import OBJECT_NAMES
from hobsync.drivers.cia402.profile import load_drive_profile
from hobsync.drivers.cia402.transport import PdoCodec, import_od
from hobsync.simulators.probe_gear import PrecutGear

DRIVES = Path(__file__).resolve().parents[3] / "profiles" / "drives"
PROBE = DRIVES / "hobsync-cia402-probe.toml"


def tpdo3(profile_path: Path) -> canopen.pdo.PdoMap:
    profile = load_drive_profile(str(profile_path))
    node = canopen.RemoteNode(2, import_od(profile.eds_path, 2))
    spec = next(p for p in profile.tpdos if p.number == 3)
    m = node.tpdo.map[3]
    m.clear()
    for ob in spec.objects:
        m.add_variable(ob.index, ob.subindex, ob.bits)
    return m


def test_the_object_and_the_eds() -> None:
    assert o.DIGITAL_INPUTS == 0x60FD
    assert OBJECT_NAMES["digital_inputs"] == (0x60FD, 0, 32, False)  # UNSIGNED32
    od = import_od(load_drive_profile(str(PROBE)).eds_path, 2)
    var = od[0x60FD]
    assert var.data_type == canopen.objectdictionary.UNSIGNED32 and var.pdo_mappable
    assert var.access_type == "ro"


def test_probe_profile_maps_the_inputs_every_sync() -> None:
    probe = load_drive_profile(str(PROBE))
    assert probe.maps_digital_inputs
    spec = next(p for p in probe.tpdos if p.number == 3)
    assert spec.transmission == 1 and spec.payload_bytes == 4
    for other in ("hobsync-cia402.toml", "hobsync-cia402-csp.toml"):
        assert not load_drive_profile(str(DRIVES / other)).maps_digital_inputs


def test_slow_inputs_are_not_a_probe(tmp_path: Path) -> None:
    """0x60FD in a TPDO every 10th SYNC is mapped but useless for the midpoint rule."""
    lines = PROBE.read_text().splitlines()
    at = max(i for i, line in enumerate(lines) if line.startswith("transmission = 1 "))  # TPDO3's
    lines[at] = "transmission = 10"
    text = "\n".join(lines) + "\n"
    assert "transmission = 10" in text
    (tmp_path / "hobsync-cia402.eds").write_text((DRIVES / "hobsync-cia402.eds").read_text())
    slow = tmp_path / "slow.toml"
    slow.write_text(text)
    assert not load_drive_profile(str(slow)).maps_digital_inputs


@pytest.mark.parametrize("value", [0, 1 << 16, 1 << 31, 0xFFFFFFFF, 0x0001_0005])
def test_codec_carries_unsigned32(value: int) -> None:
    m = tpdo3(PROBE)
    codec = PdoCodec(m)
    codec.encode({o.DIGITAL_INPUTS: value})
    assert bytes(m.data) == struct.pack("<I", value)  # little endian, CiA 301
    assert codec.decode() == {o.DIGITAL_INPUTS: value}
    with pytest.raises((ValueError, struct.error)):
        codec.encode({o.DIGITAL_INPUTS: -1})


def test_precut_gear_geometry() -> None:
    """Gap centre at 1000 counts, pitch 3 145 728, half of it reads as gap: the tooth edges
    are at +-786 432 counts from each gap centre."""
    g = PrecutGear(3145728, 1000, 0.5, 16)
    quarter = 3145728 // 4
    assert g.inputs(1000) == 0 and g.inputs(1000 + 3145728 * 7) == 0  # gap centres
    assert g.inputs(1000 + quarter - 1) == 0 and g.inputs(1000 + quarter) == 1 << 16  # the edge
    assert g.inputs(1000 - quarter) == 1 << 16 and g.inputs(1000 - quarter + 1) == 0
    assert g.inputs(1000 + 3145728 // 2) == 1 << 16  # tooth centre
    for bad in ({"input_bit": 15}, {"input_bit": 32}, {"gap_fraction": 1.0}, {"pitch_counts": 0}):
        kw = {"pitch_counts": 3145728, "gap_centre_counts": 0, **bad}
        with pytest.raises(ValueError, match=next(iter(bad))):
            PrecutGear(**kw)
