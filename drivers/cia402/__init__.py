"""CiA 402 drives over CANopen (``canopen`` for NMT/SDO/PDO/EMCY, ``python-can`` below).

The package is the ``cia402`` driver; importing it imports no protocol library (the
registry loads it for every profile that names the driver).  Where to look:

==================  =========================================================================
module              what it holds
==================  =========================================================================
``plugin``          :class:`Cia402Plugin`, the entry point (re-exported here)
``objects``         every CiA 301 / 402 object index, COB-ID, bit and code, named once
``keys``            the declared keys of a drive profile (pure data): loader and JSON Schema
``profile``         the drive-profile loader (pure), :class:`~.profile.Cia402Profile`
``busspec``         bus specs and node ids (pure)
``sm``              the CiA 402 power state machine as tables (pure)
``emcy``            EMCY codes as readable messages (pure)
``transport``       python-can / canopen plumbing shared with the simulator
``bus``             :class:`~.bus.Cia402Bus`: the channel, its SYNC cycle and lockstep
``drive``           :class:`~.drive.Cia402Drive`: one axis, its monitors and state machine
``setup``           the EDS checks and the SDO configuration of one node
``rx``              what the receive thread records for one drive
``monitor``         the EMCY, heartbeat and TPDO-age monitors of one drive
==================  =========================================================================
"""

from .plugin import Cia402Plugin

__all__ = ["Cia402Plugin"]
