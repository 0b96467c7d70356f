"""One Modbus channel (a TCP connection or an RTU line) shared by its drives, over pymodbus.

Bus specs (:mod:`hobsync.drivers.modbus.busspec`)::

    tcp:HOST:PORT           e.g. tcp:127.0.0.1:5020 (a drive or a gateway; device ids pick the drive)
    rtu:DEVICE[:BAUD]       e.g. rtu:/dev/ttyUSB0:115200 or rtu:/dev/pts/5 (19200 baud default)

Bus options (machine profile): ``baudrate``, ``parity`` ("N", "E", "O"), ``stopbits`` (1, 2),
``connect_timeout_s``.  Several drives (device ids 1..247) share one RTU line or one TCP
connection; all their traffic is serialised on that one channel.

The cycle (see :mod:`hobsync.drivers.base`): ``end_cycle(n)`` hands this cycle's requests
of every drive -- queued control writes, the velocity setpoint, the feedback reads -- to
the bus's I/O thread and returns at once; ``begin_cycle(n + 1, timeout_s)`` waits at most
``timeout_s`` for them and delivers the answers (actuals, errors, events) in the caller's
thread.  An answer that is late shows as ``Actuals.age_cycles > 0``; past the map's
``access.stale_limit_cycles`` it is a STALE_DATA event and a :class:`DriveTimeout` fault.
If the I/O thread is still busy at ``end_cycle``, that cycle's requests are not queued
(the next cycle's setpoint supersedes them; queued control writes wait) and
``ModbusBus.overruns`` counts it: late periods are skipped, never burst.
:meth:`ModbusBus.wait_idle` waits for the I/O thread (a simulated clock moves only after it).

Errors, never swallowed: an attempt fails on silence (``access.response_timeout_s``), a
garbled answer (also: a write echo that names another register, value or count than the
request: then a PROTOCOL event too), or an answer that belongs to another request (on RTU
a late answer can arrive during the next request: function code and register count are
checked).  Reads are
retried up to ``access.retries`` times, a write only when its register is marked
``idempotent`` in the map; every retry emits a RETRY event.  When the attempts are used up:
:class:`BusError` for a garbled answer, else :class:`DriveTimeout`.  An exception response
(never retried) -> the error of :mod:`hobsync.drivers.modbus.transport`, with the decoded
text and the code; a lost connection -> :class:`BusError`.  pymodbus's own retries are
switched off (``retries=0``) because it would repeat writes blindly.
"""

from __future__ import annotations

import threading
import time
from struct import error as struct_error
from typing import Protocol

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException
from pymodbus.framer import FramerType

from hobsync.controller.errors import BusError, DriveConfigError, DriveError, DriveTimeout
from hobsync.drivers.base import Bus, Drive, DriveEvent, EventKind

from .busspec import parse_bus_spec
from .regmap import RegisterMap, rtu_cycle_s
from .transport import Request, Result, call, check_response, echo_mismatch, mismatch

TIMEOUT_CONNECT_S = 1.0  #: default TCP connect / serial open timeout
BUS_OPTIONS = ("baudrate", "parity", "stopbits", "connect_timeout_s")
_RTU_POLL_MIN_S = 2e-4  #: poll interval of the serial client while a response arrives


class BusDrive(Protocol):
    """What :class:`ModbusBus` needs of the drives registered on it
    (:class:`~hobsync.drivers.modbus.drive.ModbusDrive`)."""

    axis: str
    device_id: int
    map: RegisterMap

    def cycle_requests(self) -> list[Request]: ...
    def run_requests(self, ops: list[Request], result: Result) -> dict[str, float | int]: ...
    def deliver(self, result: Result, cycle: int) -> None: ...
    def check_stale(self, cycle: int) -> None: ...


class ModbusBus(Bus):
    """One Modbus channel (a TCP connection or an RTU line) shared by its drives."""

    def __init__(self, spec: str, options: dict[str, object] | None = None):
        super().__init__(spec)
        options = dict(options or {})
        unknown = sorted(set(options) - set(BUS_OPTIONS))
        if unknown:
            raise DriveConfigError(f"bus {spec!r}: unknown option(s) {unknown}; known: {list(BUS_OPTIONS)}")
        self.address = parse_bus_spec(spec, options)
        self.parity = str(options.get("parity", "N"))
        self.stopbits = _int_option(spec, options, "stopbits", 1)
        if self.parity not in ("N", "E", "O") or self.stopbits not in (1, 2):
            raise DriveConfigError(f"bus {spec!r}: parity must be N, E or O and stopbits 1 or 2")
        timeout = options.get("connect_timeout_s", TIMEOUT_CONNECT_S)
        if not isinstance(timeout, int | float) or isinstance(timeout, bool) or timeout <= 0:
            raise DriveConfigError(f"bus {spec!r}: connect_timeout_s must be a number > 0")
        self.connect_timeout_s = float(timeout)
        self._client: ModbusTcpClient | ModbusSerialClient | None = None
        self._lock = threading.Lock()  # one transaction at a time on the channel
        self._last_io = 0.0  # monotonic time of the end of the last frame
        self.cycle = 0  #: the cycle of the last begin_cycle
        self.overruns = 0  #: end_cycle calls skipped because the previous batch was still running
        self.transactions = 0  #: requests sent (attempts, including retries)
        # I/O thread
        self._cond = threading.Condition()
        self._batch: list[tuple[BusDrive, list[Request]]] | None = None
        self._busy = False
        self._done: list[tuple[BusDrive, Result]] = []
        self._mb_drives: list[BusDrive] = []
        self._thread: threading.Thread | None = None
        self._stop = False

    # -- channel ---------------------------------------------------------------------
    @property
    def is_rtu(self) -> bool:
        return self.address.kind == "rtu"

    @property
    def bits_per_char(self) -> int:
        return 1 + 8 + (0 if self.parity == "N" else 1) + self.stopbits

    def open(self) -> None:
        if self._client is not None:
            return
        a = self.address
        client: ModbusTcpClient | ModbusSerialClient
        if a.kind == "tcp":
            client = ModbusTcpClient(a.host, port=a.port, timeout=self.connect_timeout_s, retries=0)
        else:
            client = ModbusSerialClient(
                a.device,
                framer=FramerType.RTU,
                baudrate=a.baudrate,
                parity=self.parity,
                stopbits=self.stopbits,
                timeout=self.connect_timeout_s,
                retries=0,
            )
            # pymodbus polls the port every max(4 characters, 1 ms) until the answer stops
            # growing; that alone costs 2 ms per answer.  Its frame reassembly tolerates
            # a shorter poll, so poll every 1.5 characters (at least 0.2 ms).
            if hasattr(client, "_recv_interval"):
                client._recv_interval = max(1.5 * self.bits_per_char / a.baudrate, _RTU_POLL_MIN_S)
        if not client.connect():
            client.close()
            where = f"{a.host}:{a.port}" if a.kind == "tcp" else a.device
            raise BusError(f"modbus bus {self.spec}: cannot connect to {where}")
        self._client = client
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=f"modbus-io {self.spec}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            if self._client is not None:
                self._client.close()
                self._client = None

    @property
    def is_open(self) -> bool:
        return self._client is not None

    def min_cycle_s(self) -> float:
        """Shortest cycle for all drives on this bus [s]: over RTU the wire time of every
        drive's streaming transactions (with gaps, silences and turnaround) at this baud
        rate; and never below any drive map's ``access.min_cycle_s``."""
        drives = self._mb_drives
        floor = max((d.map.access.min_cycle_s for d in drives), default=0.0)
        if not self.is_rtu:
            return floor
        wire = sum(rtu_cycle_s(d.map, self.address.baudrate, self.bits_per_char) for d in drives)
        return max(floor, wire)

    # -- transactions ----------------------------------------------------------------
    def transact(self, drive: BusDrive, op: Request, events: list[DriveEvent]) -> list[int]:
        """Run one request with the drive map's timeout and bounded retries; returns the
        registers read (empty for writes).  Blocks about ``attempts * timeout`` plus RTU
        silences at most (pymodbus checks its deadline between frames, so stale frames
        arriving late can stretch an attempt; ``begin_cycle`` never waits past its own
        timeout).  Raises a :class:`DriveError` subclass; RETRY events go to ``events``."""
        access = drive.map.access
        attempts = 1 + (access.retries if op.retryable else 0)
        with self._lock:
            client = self._client
            if client is None:
                raise BusError(f"modbus bus {self.spec} is not open", axis=drive.axis)
            client.comm_params.timeout_connect = access.response_timeout_s
            where = f"device {drive.device_id}: {op.label}"
            for attempt in range(1, attempts + 1):
                self._wait_silence(access.inter_frame_silence_s)
                self.transactions += 1
                garbled = False
                cause: BaseException | None = None
                try:
                    response = call(client, drive.device_id, op)
                except ConnectionException as exc:
                    client.close()
                    raise BusError(
                        f"modbus bus {self.spec}: connection lost: {exc}", axis=drive.axis
                    ) from exc
                except ModbusIOException as exc:
                    # silence (pymodbus also reports a TCP transaction-id mismatch this way)
                    failure, cause = "no answer", exc
                except (ModbusException, OSError, ValueError, struct_error) as exc:
                    failure, cause, garbled = f"garbled answer ({exc!r})", exc, True
                else:
                    self._last_io = time.monotonic()
                    why_not = mismatch(response, op)
                    echo = echo_mismatch(response, op) if why_not is None else None
                    if why_not is None and echo is None:
                        return check_response(response, drive.device_id, drive.axis, op)
                    if echo is not None:  # the drive answered, but not what was written
                        failure, garbled = f"garbled answer ({echo})", True
                        events.append(_protocol_event(drive, f"{where}: {echo}"))
                    else:  # on RTU a late answer to an earlier request can arrive now
                        failure = f"answer to another request ({why_not})"
                self._last_io = time.monotonic()
                if attempt < attempts:
                    events.append(
                        DriveEvent(
                            EventKind.RETRY,
                            drive.axis,
                            f"{where}: {failure} within {access.response_timeout_s} s, "
                            f"attempt {attempt + 1} of {attempts}",
                        )
                    )
                    continue
                why = "" if op.retryable else "; not retried: the map does not mark the register idempotent"
                err_cls = BusError if garbled else DriveTimeout
                raise err_cls(
                    f"{where}: {failure} after {attempts} attempt(s) of {access.response_timeout_s} s{why}",
                    axis=drive.axis,
                ) from cause
        raise AssertionError("unreachable")  # pragma: no cover

    def _wait_silence(self, silence_s: float) -> None:
        if self.is_rtu and silence_s > 0:
            wait = self._last_io + silence_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    # -- cycle -----------------------------------------------------------------------
    def begin_cycle(self, cycle: int, timeout_s: float) -> None:
        """Wait at most ``timeout_s`` for the previous ``end_cycle``'s answers, then deliver
        them to the drives (actuals, events, faults) in this thread."""
        self.cycle = cycle
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while self._busy or self._batch is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            done, self._done = self._done, []
        for target, result in done:
            target.deliver(result, cycle)
        for drive in list(self._mb_drives):
            drive.check_stale(cycle)

    def end_cycle(self, cycle: int) -> None:
        """Hand this cycle's requests of every drive to the I/O thread; never blocks.  If
        the previous batch is still running, the cycle is skipped and counted."""
        with self._cond:
            if self._busy or self._batch is not None:
                self.overruns += 1
                return
            batch = [(d, d.cycle_requests()) for d in self._mb_drives]
            batch = [(d, ops) for d, ops in batch if ops]
            if not batch:
                return
            self._batch = batch
            self._cond.notify_all()

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until the I/O thread has finished its batch (at most ``timeout_s``).
        For tests and shutdown; the engine uses ``begin_cycle``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._busy or self._batch is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._batch is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                batch, self._batch = self._batch, None
                self._busy = True
            results = self._run_batch(batch or [])
            with self._cond:
                self._done.extend(results)
                self._busy = False
                self._cond.notify_all()

    def _run_batch(self, batch: list[tuple[BusDrive, list[Request]]]) -> list[tuple[BusDrive, Result]]:
        results: list[tuple[BusDrive, Result]] = []
        bus_error: DriveError | None = None
        for drive, ops in batch:
            result = Result()
            results.append((drive, result))
            if bus_error is not None:
                result.error = BusError(str(bus_error), axis=drive.axis)
                continue
            try:
                result.feedback = drive.run_requests(ops, result)
            except BusError as exc:
                result.error = bus_error = exc
            except DriveError as exc:
                result.error = exc
            except Exception as exc:  # a bug must surface, not kill the I/O thread
                err = BusError(f"modbus I/O thread failed: {exc!r}", axis=drive.axis)
                err.__cause__ = exc
                result.error = err
        return results

    # -- registration ----------------------------------------------------------------
    def check_device_id(self, device_id: int, axis: str) -> None:
        """A second drive with ``device_id`` on this channel is refused."""
        for other in self._mb_drives:
            if other.device_id == device_id:
                raise DriveConfigError(
                    f"device id {device_id} is already used by axis {other.axis} on {self.spec}", axis=axis
                )

    def register(self, drive: BusDrive) -> None:
        """Put ``drive`` on this bus under its axis letter (its constructor does)."""
        self.check_device_id(drive.device_id, drive.axis)
        assert isinstance(drive, Drive)
        self.drives[drive.axis] = drive
        self._mb_drives.append(drive)


def _protocol_event(drive: BusDrive, text: str) -> DriveEvent:
    return DriveEvent(EventKind.PROTOCOL, drive.axis, text, error=BusError(text, axis=drive.axis))


def _int_option(spec: str, options: dict[str, object], key: str, default: int) -> int:
    value = options.get(key, default)
    if not isinstance(value, int) or isinstance(value, bool):
        raise DriveConfigError(f"bus {spec!r}: option {key} must be an integer, is {value!r}")
    return value
