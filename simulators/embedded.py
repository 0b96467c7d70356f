"""What the simulators of both protocols share: their error log, and the embedded adapter.

* :class:`ErrorLog`: an error a simulator meets in its own code (a protocol library's
  callback or hook would only log it) is kept, and :meth:`ErrorLog.check` raises it;
* :class:`SimulatorAdapter` is the :class:`~hobsync.drivers.base.EmbeddedSimulator` half
  that does not depend on the protocol; :class:`~hobsync.simulators.cia402.Cia402Embedded`
  and :class:`~hobsync.simulators.modbus.ModbusEmbedded` add the simulator, its spec and
  nodes.
"""

from __future__ import annotations

from typing import Protocol

from hobsync.drivers.base import EmbeddedSimulator


class ErrorLog:
    """The errors a simulator met in its own code, as (where, exception)."""

    errors: list[tuple[str, BaseException]]

    def record_error(self, exc: BaseException, where: str) -> None:
        self.errors.append((where, exc))

    def check(self) -> None:
        """Raise the first error kept (the protocol library would have logged and dropped it)."""
        if self.errors:
            where, exc = self.errors[0]
            raise RuntimeError(f"simulator error in {where}: {exc!r}") from exc


class Simulator(Protocol):
    """A protocol simulator as the adapters use it."""

    errors: list[tuple[str, BaseException]]

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def record_error(self, exc: BaseException, where: str) -> None: ...


class SimulatorAdapter(EmbeddedSimulator):
    """An :class:`EmbeddedSimulator` around one protocol simulator (``simulator``)."""

    simulator: Simulator

    def start(self) -> None:
        self.simulator.start()

    def stop(self) -> None:
        self.simulator.stop()

    @property
    def errors(self) -> list[tuple[str, BaseException]]:
        """(where, exception) of every error met in the simulator's own code."""
        return self.simulator.errors

    def record_error(self, exc: BaseException, where: str) -> None:
        """Keep an error for :meth:`check` (the simulator's callbacks do this)."""
        self.simulator.record_error(exc, where)

    def check(self) -> None:
        """Raise the first error met in the simulator's own code, as ``RuntimeError("WHERE:
        ERROR")`` with the error as its cause."""
        if self.errors:
            where, exc = self.errors[0]
            raise RuntimeError(f"{where}: {exc!r}") from exc
