"""Hosts and panels above the controller: each speaks its own protocol and drives the one
:class:`~hobsync.controller.control.controller.MachineController` through its control API
(the same commands as the HTTP service), never around it.

=================  ==============================================  =========================
module             what                                            started by
=================  ==============================================  =========================
:mod:`.modbus_panel`  Modbus TCP server for operator panels         ``hobsync serve --modbus``
:mod:`.opcua`         OPC UA server for the plant                    ``hobsync serve --opcua``
:mod:`.linuxcnc`      LinuxCNC userspace HAL component               ``hobsync hal``
=================  ==============================================  =========================

A server that ``hobsync serve`` runs beside its HTTP API is a :class:`HostServer`; its
module offers ``add_arguments(parser)`` (the ``serve`` options, import-light: no protocol
library is imported for the help text) and ``from_args(args) -> HostServer | None`` (None:
not asked for).  Each protocol library is imported by its own module only.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from typing import Any, Protocol

from hobsync.controller.errors import Problem

#: the servers ``hobsync serve`` can run beside its HTTP API (module names, in option order)
SERVE_HOSTS: tuple[str, ...] = ("hobsync.controller.hosts.modbus_panel", "hobsync.controller.hosts.opcua")


class HostServer(Protocol):
    """A protocol server on the controller, run by ``hobsync serve``."""

    name: str  #: for messages: "Modbus TCP", "OPC UA"

    def check(self) -> list[Problem]:
        """Every problem of its options (address, files, limits) before anything opens:
        ``hobsync serve`` refuses them with exit 2."""
        ...

    def start(self, ctl: Any, announce: Callable[[str], None]) -> None:
        """Start serving ``ctl`` (in its own thread); announce the address it listens on."""
        ...

    def stop(self) -> None:
        """Stop serving and release the address (called before the machine shuts down)."""
        ...


def _modules() -> list[Any]:
    return [importlib.import_module(m) for m in SERVE_HOSTS]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hobsync serve`` options of every host server."""
    for m in _modules():
        m.add_arguments(parser)


def from_args(args: argparse.Namespace) -> list[HostServer]:
    """The host servers ``hobsync serve`` was asked to run."""
    return [h for h in (m.from_args(args) for m in _modules()) if h is not None]
