"""The entry points of both protocols (``cia402``, ``modbus``): the checks a profile loader
runs before any traffic, the drive-profile loaders, the bus options and the factories."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hobsync.controller.errors import DriveConfigError, ProfileError
from hobsync.drivers.base import DriverFactory, DriveSpec, Mode
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.cia402.profile import Cia402Profile
from hobsync.drivers.modbus import ModbusPlugin
from hobsync.drivers.modbus.regmap import RegisterMap
from tests.helpers.pair_cia402 import LEAN_PROFILE, PROFILE, unique_channel
from tests.helpers.pair_modbus import DELTA, GENERIC

CIA, MB = Cia402Plugin, ModbusPlugin
BAD_MAPS = Path(__file__).resolve().parent / "modbus" / "modbus_bad_maps"
MISSING_PROTOCOL_MAP = BAD_MAPS / "missing_protocol.toml"


def _id(value: object) -> str:
    return value.name if isinstance(value, type) and issubclass(value, DriverFactory) else str(value)


@pytest.mark.parametrize(
    ("plugin", "spec"),
    [
        (CIA, "virtual:x"),
        (CIA, "socketcan:can0"),
        (CIA, "udp_multicast:ff15:7079::1"),
        (MB, "tcp:127.0.0.1:502"),
        (MB, "tcp:localhost:65535"),
        (MB, "rtu:/dev/ttyUSB0:115200"),
        (MB, "rtu:/dev/pts/5"),
    ],
    ids=_id,
)
def test_specs_of_the_protocol_are_accepted(plugin: type[DriverFactory], spec: str) -> None:
    assert plugin.bus_spec_problem(spec) is None


@pytest.mark.parametrize(
    ("plugin", "spec", "words"),
    [
        (CIA, "%%%:::", "python-can has no interface '%%%'"),
        (CIA, "nosuchinterface:x", "python-can has no interface 'nosuchinterface' (known: "),
        (CIA, "can0", "must be INTERFACE:CHANNEL"),
        (CIA, "virtual:", "must be INTERFACE:CHANNEL"),
        (CIA, ":x", "must be INTERFACE:CHANNEL"),
        (CIA, "tcp:127.0.0.1:0", "python-can has no interface 'tcp'"),
        (MB, "%%%:::", "the modbus driver knows tcp:HOST:PORT and rtu:DEVICE[:BAUD]"),
        (MB, "virtual:x", "the modbus driver knows tcp:HOST:PORT and rtu:DEVICE[:BAUD]"),
        (MB, "tcp:127.0.0.1:0", "PORT in 1..65535"),
        (MB, "tcp:host:99999", "PORT in 1..65535"),
        (MB, "tcp:127.0.0.1", "tcp:HOST:PORT"),
        (MB, "rtu:", "rtu:DEVICE[:BAUD]"),
        (CIA, "", "is empty"),
        (CIA, "   ", "is empty"),
        (MB, "", "is empty"),
        (CIA, "tcp:127.0.0.1:502", "a Modbus spec: the cia402 driver needs a CAN bus"),
        (CIA, "rtu:/dev/ttyUSB0:115200", "a Modbus spec: the cia402 driver needs a CAN bus"),
        (MB, "socketcan:can0", "INTERFACE:CHANNEL is a CAN bus of the cia402 driver"),
        (MB, "virtual:x", "INTERFACE:CHANNEL is a CAN bus of the cia402 driver"),
        (MB, "virtual:", "the modbus driver knows tcp:HOST:PORT"),
    ],
    ids=_id,
)
def test_bad_specs_are_named_never_raised(plugin: type[DriverFactory], spec: str, words: str) -> None:
    problem = plugin.bus_spec_problem(spec)
    assert problem is not None and words in problem and repr(spec) in problem


@pytest.mark.parametrize(
    ("plugin", "address", "problem"),
    [
        (CIA, 1, None),
        (CIA, 127, None),
        (CIA, 0, "CANopen node id must be 1..127, is 0"),
        (CIA, 128, "CANopen node id must be 1..127, is 128"),
        (CIA, 200, "CANopen node id must be 1..127, is 200"),
        (CIA, True, "CANopen node id must be 1..127, is True"),
        (MB, 1, None),
        (MB, 247, None),
        (MB, 0, "Modbus device id must be 1..247, is 0"),
        (MB, 248, "Modbus device id must be 1..247, is 248"),
    ],
    ids=_id,
)
def test_addresses(plugin: type[DriverFactory], address: int, problem: str | None) -> None:
    assert plugin.address_problem(address) == problem


@pytest.mark.parametrize(
    ("plugin", "path", "kind"),
    [
        (CIA, PROFILE, Cia402Profile),
        (CIA, LEAN_PROFILE, Cia402Profile),
        (MB, str(GENERIC), RegisterMap),
        (MB, str(DELTA), RegisterMap),
    ],
    ids=_id,
)
def test_load_profile_returns_a_drive_profile(plugin: type[DriverFactory], path: str, kind: type) -> None:
    p = plugin.load_profile(path)
    assert isinstance(p, kind)
    assert (p.path, p.protocol) == (path, plugin.name)
    assert p.min_cycle_s > 0 and p.modes and all(isinstance(m, Mode) for m in p.modes)


def test_register_map_min_cycle_is_its_access_limit() -> None:
    m = MB.load_profile(str(GENERIC))
    assert isinstance(m, RegisterMap) and m.min_cycle_s == m.access.min_cycle_s


def _without_protocol(tmp_path: Path) -> Path:
    text = Path(PROFILE).read_text().replace('protocol = "cia402"\n', "")
    eds = Path(PROFILE).parent / "hobsync-cia402.eds"
    f = tmp_path / "no-protocol.toml"
    f.write_text(text.replace('eds = "hobsync-cia402.eds"', f'eds = "{eds}"'))
    return f


@pytest.mark.parametrize("plugin", [CIA, MB], ids=_id)
def test_load_profile_requires_the_protocol_key(plugin: type[DriverFactory], tmp_path: Path) -> None:
    path = _without_protocol(tmp_path) if plugin is CIA else MISSING_PROTOCOL_MAP
    with pytest.raises(ProfileError) as info:
        plugin.load_profile(str(path))
    assert [(p.key, p.rule) for p in info.value.problems] == [("protocol", "missing required key")]


def test_a_profile_of_the_other_protocol_is_refused(tmp_path: Path) -> None:
    f = _without_protocol(tmp_path)
    f.write_text('protocol = "modbus"\n' + f.read_text())
    with pytest.raises(ProfileError, match=r"protocol: must be 'cia402', got 'modbus'"):
        CIA.load_profile(str(f))
    with pytest.raises(ProfileError, match=r"protocol: must be 'modbus', got 'cia402'"):
        MB.load_profile(PROFILE)


def test_bus_options_take_the_bitrate_on_can_only() -> None:
    assert CIA.bus_options(500_000) == {"bitrate": 500_000}
    assert MB.bus_options(500_000) == {}


def test_create_drive_needs_the_bus_of_its_protocol() -> None:
    can_bus = CIA.create_bus(unique_channel("plugins"), {})
    tcp_bus = MB.create_bus("tcp:127.0.0.1:1", {})
    with pytest.raises(DriveConfigError, match="needs a Cia402Bus, got ModbusBus"):
        CIA.create_drive(DriveSpec("C", 5, PROFILE, 0.002), tcp_bus)
    with pytest.raises(DriveConfigError, match="needs a ModbusBus, got Cia402Bus"):
        MB.create_drive(DriveSpec("B", 1, str(GENERIC), 0.004), can_bus)
    with pytest.raises(DriveConfigError, match=r"node id must be 1\.\.127, is 200"):
        CIA.create_drive(DriveSpec("C", 200, PROFILE, 0.002), can_bus)
    assert not can_bus.drives and not tcp_bus.drives


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (None, "not an INI file of [sections]"),  # the profile TOML itself
        ("[FileInfo]\nFileName=x.eds\n", "it has no object [1000], no object [6040], no object [6041]"),
        ("[1000]\nDataType=0x0007\n[6040]\n[6041]\n", "it has no [FileInfo] or [DeviceInfo]"),
        ("\x00\xff\xfe binary \x01", "not an INI file of [sections]"),
    ],
    ids=["toml", "no-objects", "no-fileinfo", "binary"],
)
def test_an_eds_that_is_not_an_eds_is_a_problem_on_eds(
    tmp_path: Path, content: str | None, words: str
) -> None:
    eds = tmp_path / "drive.eds"
    if content is None:
        eds = tmp_path / "other.toml"
        eds.write_text(Path(PROFILE).read_text())
    else:
        eds.write_bytes(content.encode("latin-1"))
    prof = tmp_path / "p.toml"
    prof.write_text(Path(PROFILE).read_text().replace('eds = "hobsync-cia402.eds"', f'eds = "{eds}"'))
    with pytest.raises(ProfileError) as info:
        CIA.load_profile(str(prof))
    eds_problems = [p for p in info.value.problems if p.key == "eds"]
    assert (
        len(eds_problems) == 1 and "is not an EDS" in eds_problems[0].rule and words in eds_problems[0].rule
    )


def test_the_eds_check_is_pure() -> None:
    code = (
        "import sys; from hobsync.drivers.cia402 import Cia402Plugin as P; "
        f"P.load_profile({PROFILE!r}); print('canopen' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
