"""The ``modbus`` entry point: Modbus RTU / TCP drives behind one class.

:class:`ModbusPlugin` is what the ``hobsync.drivers`` entry point ``modbus`` names.  Its
register-map loader and its checks are pure; :meth:`ModbusPlugin.create_bus` and
:meth:`ModbusPlugin.create_drive` import the pymodbus side
(:mod:`~hobsync.drivers.modbus.bus`, :mod:`~hobsync.drivers.modbus.drive`) when called.
"""

from __future__ import annotations

from hobsync.controller.config.collector import Layout
from hobsync.controller.errors import DriveConfigError
from hobsync.drivers.base import Bus, Drive, DriverFactory, DriveSpec

from .busspec import bus_spec_problem, device_id_problem
from .keys import LAYOUT
from .regmap import PROTOCOL, RegisterMap, load_register_map


class ModbusPlugin(DriverFactory):
    """Modbus over TCP or RTU: buses ``tcp:HOST:PORT`` / ``rtu:DEVICE[:BAUD]``, device ids
    1..247, register maps with ``protocol = "modbus"``, and the embedded simulator."""

    name = PROTOCOL
    simulator = "hobsync.simulators.modbus:embedded"

    @classmethod
    def create_bus(cls, spec: str, options: dict[str, object]) -> Bus:
        from .bus import ModbusBus

        return ModbusBus(spec, options)

    @classmethod
    def create_drive(cls, drive: DriveSpec, bus: Bus) -> Drive:
        from .bus import ModbusBus
        from .drive import ModbusDrive

        if not isinstance(bus, ModbusBus):
            raise DriveConfigError(
                f"the modbus driver needs a ModbusBus, got {type(bus).__name__}", axis=drive.axis
            )
        return ModbusDrive(drive, bus)

    @classmethod
    def load_profile(cls, path: str) -> RegisterMap:
        return load_register_map(path)

    @classmethod
    def profile_layout(cls) -> Layout:
        return LAYOUT

    @classmethod
    def bus_spec_problem(cls, spec: str) -> str | None:
        return bus_spec_problem(spec)

    @classmethod
    def address_problem(cls, address: int) -> str | None:
        return device_id_problem(address)
