"""Driver lookup through the ``hobsync.drivers`` entry-point group, imported lazily.

Like python-can's ``BACKENDS``: a machine profile names a driver (``cia402``,
``modbus``, or a third-party one registered by another package); the module is imported
only when a profile uses it, and every failure names the driver, module and class.  A
driver's embedded simulator (:attr:`DriverFactory.simulator`, ``"module:callable"``) is
imported the same way, only when a bus asks for simulation (:func:`load_simulator`).
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

from hobsync.controller.errors import DriverLoadError

from .base import DriverFactory, SimulatorFactory

GROUP = "hobsync.drivers"


def available() -> dict[str, str]:
    """Driver name -> ``module:Class`` for every installed driver."""
    return {ep.name: ep.value for ep in entry_points(group=GROUP)}


def _import(driver: str, target: str, what: str) -> Any:
    """The object ``"module:name"`` names; failures name the driver, the module and the
    ``what`` (``class`` / ``callable``)."""
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:
        raise DriverLoadError(
            f"driver {driver!r}: cannot import module {module_name!r} ({what} {attr!r}): {exc!r}"
        ) from exc
    try:
        return getattr(module, attr)
    except AttributeError as exc:
        raise DriverLoadError(f"driver {driver!r}: module {module_name!r} has no {what} {attr!r}") from exc


def load(name: str) -> type[DriverFactory]:
    """Import and return the driver class registered as ``name``."""
    eps = {ep.name: ep for ep in entry_points(group=GROUP)}
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none"
        raise DriverLoadError(f"driver {name!r} is not installed (entry-point group {GROUP}; known: {known})")
    value = eps[name].value
    cls = _import(name, value, "class")
    if not (isinstance(cls, type) and issubclass(cls, DriverFactory)):
        raise DriverLoadError(
            f"driver {name!r}: {value} does not implement hobsync.drivers.base.DriverFactory"
        )
    return cls


def load_simulator(factory: type[DriverFactory]) -> SimulatorFactory:
    """Import and return the embedded-simulator factory of the driver ``factory``
    (:data:`~hobsync.drivers.base.SimulatorFactory`; call it, then ``start()`` what it
    returns)."""
    name = factory.name or factory.__name__
    target = factory.simulator
    if not target:
        raise DriverLoadError(f"driver {name!r} has no embedded simulator")
    if target.count(":") != 1 or not all(target.partition(":")[::2]):
        raise DriverLoadError(f"driver {name!r}: simulator {target!r} is not 'module:callable'")
    fn = _import(name, target, "callable")
    if not callable(fn):
        raise DriverLoadError(f"driver {name!r}: {target} is not callable")
    return fn  # type: ignore[no-any-return]
