"""Driver lookup through the hobsync.drivers entry points: found, loaded lazily, clear errors."""

import subprocess
import sys
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from hobsync.controller.errors import DriverLoadError
from hobsync.drivers import registry
from hobsync.drivers.base import DriverFactory
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.modbus import ModbusPlugin

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["cia402", "modbus"])
def test_shipped_drivers_can_be_found_and_loaded(name: str) -> None:
    assert name in registry.available()
    cls = registry.load(name)
    assert issubclass(cls, DriverFactory)


def test_drivers_are_imported_only_when_used() -> None:
    code = (
        "import sys; import hobsync.drivers.registry as r; r.available(); "
        "import hobsync.controller.config.profiles; "
        "assert 'canopen' not in sys.modules and 'pymodbus' not in sys.modules, sorted(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_loaded_drivers_check_specs_and_profiles_without_their_protocol_libraries() -> None:
    """A profile check loads the driver and validates with it; only a bus imports canopen
    or pymodbus."""
    code = """
import sys
from pathlib import Path
import hobsync.drivers.registry as r
drives = Path("profiles/drives")
for name, profile, spec, address in (
    ("cia402", "hobsync-cia402.toml", "virtual:x", 5),
    ("modbus", "generic-modbus.toml", "tcp:127.0.0.1:5020", 1),
):
    plugin = r.load(name)
    assert plugin.load_profile(str(drives / profile)).protocol == name
    assert plugin.bus_spec_problem(spec) is None and plugin.address_problem(address) is None
    assert plugin.bus_spec_problem("%%%:::") is not None
bad = [m for m in sys.modules if m.split(".")[0] in ("canopen", "pymodbus")]
assert not bad, bad
"""
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60, cwd=ROOT)


def fake(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    ep = EntryPoint(name="broken", value=value, group=registry.GROUP)
    monkeypatch.setattr(registry, "entry_points", lambda group: [ep] if group == registry.GROUP else [])


def test_unknown_driver_names_the_known_ones() -> None:
    with pytest.raises(DriverLoadError, match=r"driver 'nope' is not installed .*known: .*cia402"):
        registry.load("nope")


def test_missing_module_names_driver_module_and_class(monkeypatch: pytest.MonkeyPatch) -> None:
    fake(monkeypatch, "hobsync.drivers.no_such_module:NoSuchDrive")
    with pytest.raises(
        DriverLoadError,
        match=r"driver 'broken': cannot import module 'hobsync.drivers.no_such_module' "
        r"\(class 'NoSuchDrive'\)",
    ):
        registry.load("broken")


def test_missing_class_and_wrong_class(monkeypatch: pytest.MonkeyPatch) -> None:
    fake(monkeypatch, "hobsync.drivers.base:NoSuchDrive")
    with pytest.raises(DriverLoadError, match=r"module 'hobsync.drivers.base' has no class 'NoSuchDrive'"):
        registry.load("broken")
    fake(monkeypatch, "hobsync.drivers.base:Actuals")
    with pytest.raises(DriverLoadError, match=r"hobsync.drivers.base:Actuals does not implement"):
        registry.load("broken")


# -- embedded simulators -----------------------------------------------------------------
@pytest.mark.parametrize("plugin", [Cia402Plugin, ModbusPlugin], ids=lambda p: p.name)
def test_shipped_simulators_load_lazily(plugin: type[DriverFactory]) -> None:
    factory = registry.load_simulator(plugin)
    assert callable(factory) and factory.__module__ == plugin.simulator.partition(":")[0]


def _driver(simulator: str) -> type[DriverFactory]:
    return type("FakePlugin", (Cia402Plugin,), {"name": "fake", "simulator": simulator})


def test_a_driver_without_a_simulator_says_so() -> None:
    with pytest.raises(DriverLoadError, match=r"^driver 'fake' has no embedded simulator$"):
        registry.load_simulator(_driver(""))


def test_missing_simulator_module_names_driver_module_and_callable() -> None:
    with pytest.raises(
        DriverLoadError,
        match=r"driver 'fake': cannot import module 'hobsync.simulators.no_such' \(callable 'embedded'\)",
    ):
        registry.load_simulator(_driver("hobsync.simulators.no_such:embedded"))


def test_missing_or_uncallable_simulator_factory() -> None:
    with pytest.raises(DriverLoadError, match=r"module 'hobsync.simulators.cia402' has no callable 'nope'"):
        registry.load_simulator(_driver("hobsync.simulators.cia402:nope"))
    with pytest.raises(DriverLoadError, match=r"hobsync.simulators.cia402:DEFAULT_EDS is not callable"):
        registry.load_simulator(_driver("hobsync.simulators.cia402:DEFAULT_EDS"))
    with pytest.raises(DriverLoadError, match=r"simulator 'embedded' is not 'module:callable'"):
        registry.load_simulator(_driver("embedded"))
