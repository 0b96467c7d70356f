"""The drive side of hobsync: one interface (:mod:`.base`), the driver registry
(:mod:`.registry`) and a package per protocol (:mod:`.cia402`, :mod:`.modbus`)."""
