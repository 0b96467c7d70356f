"""The ``cia402`` entry point: CiA 402 drives over CANopen behind one class.

:class:`Cia402Plugin` is what the ``hobsync.drivers`` entry point ``cia402`` names.  Its
profile loader and its checks are pure (python-can is imported to list its interfaces,
canopen not at all); :meth:`Cia402Plugin.create_bus` and
:meth:`Cia402Plugin.create_drive` import the canopen side
(:mod:`~hobsync.drivers.cia402.bus`, :mod:`~hobsync.drivers.cia402.drive`) when called.
"""

from __future__ import annotations

from hobsync.controller.config.collector import Layout
from hobsync.controller.errors import DriveConfigError
from hobsync.drivers.base import Bus, Drive, DriverFactory, DriveSpec

from .busspec import bus_spec_problem, node_id_problem
from .keys import LAYOUT
from .profile import PROTOCOL, Cia402Profile, load_drive_profile


class Cia402Plugin(DriverFactory):
    """CiA 402 over CANopen: buses ``INTERFACE:CHANNEL`` (python-can), node ids 1..127,
    drive profiles with ``protocol = "cia402"``, and the embedded simulator."""

    name = PROTOCOL
    simulator = "hobsync.simulators.cia402:embedded"

    @classmethod
    def create_bus(cls, spec: str, options: dict[str, object]) -> Bus:
        from .bus import Cia402Bus

        return Cia402Bus(spec, options)

    @classmethod
    def create_drive(cls, drive: DriveSpec, bus: Bus) -> Drive:
        from .bus import Cia402Bus
        from .drive import Cia402Drive

        if not isinstance(bus, Cia402Bus):
            raise DriveConfigError(
                f"the cia402 driver needs a Cia402Bus, got {type(bus).__name__}", axis=drive.axis
            )
        return Cia402Drive(drive, bus)

    @classmethod
    def bus_options(cls, bitrate_bps: int) -> dict[str, object]:
        return {"bitrate": bitrate_bps}

    @classmethod
    def load_profile(cls, path: str) -> Cia402Profile:
        return load_drive_profile(path)

    @classmethod
    def profile_layout(cls) -> Layout:
        return LAYOUT

    @classmethod
    def bus_spec_problem(cls, spec: str) -> str | None:
        return bus_spec_problem(spec)

    @classmethod
    def address_problem(cls, address: int) -> str | None:
        return node_id_problem(address)
