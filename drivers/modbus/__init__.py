"""Modbus RTU / TCP drives (``pymodbus`` below), in velocity mode through register maps.

The package is the ``modbus`` driver; importing it imports no protocol library (the
registry loads it for every profile that names the driver).  Where to look:

==================  =========================================================================
module              what it holds
==================  =========================================================================
``plugin``          :class:`ModbusPlugin`, the entry point (re-exported here)
``objects``         function codes, exception codes and texts, register types and roles
``keys``            the declared keys of a register map (pure data): loader and JSON Schema
``regmap``          the register-map loader (pure), :class:`~.regmap.RegisterMap`, RTU timing
``busspec``         bus specs and device ids (pure)
``transport``       one transaction: the request, the checks of its answer, the typed errors
``bus``             :class:`~.bus.ModbusBus`: the channel and its I/O thread
``drive``           :class:`~.drive.ModbusDrive`: one axis
==================  =========================================================================
"""

from .plugin import ModbusPlugin

__all__ = ["ModbusPlugin"]
