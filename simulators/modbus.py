"""Modbus drive simulator on pymodbus's server (``SimDevice`` / ``SimData``), over TCP on
loopback or RTU over a serial port (in tests: one end of a ``socat`` pty pair).

Each simulated drive has a device id, a register map (the same TOML data the driver
loads, :mod:`hobsync.drivers.modbus.regmap`) and a :class:`~hobsync.simulators.drive_model.DriveModel`.
pymodbus keeps the register words; the simulator's ``action`` hook runs before every
request and

* advances every model to ``clock()`` (the injected clock: tests pass a simulated clock
  they step, so results are deterministic; the process entry point uses
  ``time.monotonic`` and also steps the models every 5 ms);
* applies writes to the model: ``control`` values enable / disable / reset / quick-stop,
  ``mode`` selects csv or pv, ``velocity_target`` sets the model's target (counts/s after
  the map's scale).  A write of a value the map does not define for the control or mode
  register is refused with exception 03; writing half of a 32-bit register with 02;
* refreshes the feedback registers (status bits per the map's masks, alarm = the model's
  fault code, position INT32-wrapped, velocity);
* enforces the map's access limits like a real drive: function codes not listed -> 01,
  more words than ``max_read_words`` / ``max_write_words`` -> 03, unlisted or read-only
  addresses -> 02 (pymodbus).

Fault injection (:meth:`ModbusDriveSimulator.inject`): ``drop`` answers (the request is
still executed: a dropped write took effect), ``delay`` answers, return an ``exception``
code, answer a write with a ``wrong_echo`` (the write took effect, its echo names another
register, FC06 value or FC16 count), raise a drive ``fault`` code (alarm register),
``disconnect`` (the server closes: TCP connections drop; an RTU port goes silent) and
``restore``; ``clear`` removes the transport injections.  Requests for a device id the
simulator does not have are not answered, as on a real RS-485 line (pymodbus 3.16 would
answer them with exception 04).
An error in the simulator's own code is kept in ``errors`` and raised by
:meth:`ModbusDriveSimulator.check` (pymodbus would only log it).

**Embedded** (:func:`embedded`, the ``modbus`` driver's
:attr:`~hobsync.drivers.base.DriverFactory.simulator`): a simulator on 127.0.0.1 (a free
port) for a machine profile's bus with ``simulate = true``, on a clock of its own that
moves one period per cycle (:meth:`ModbusEmbedded.after_cycle`).

Run as a process::

    python -m hobsync.simulators.modbus --tcp 127.0.0.1:5020 --device-id 1 --device-id 2
    python -m hobsync.simulators.modbus --rtu /dev/pts/5 --baud 115200 --device-id 1
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.pdu import ModbusPDU
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from hobsync.drivers.base import Fault, SimAxis
from hobsync.drivers.modbus.objects import (
    ADDRESS_MAX,
    FC_READ_HOLDING,
    FC_WRITE_MULTIPLE,
    FC_WRITE_SINGLE,
    FUNCTION_CODE_MASK,
    WORD_MAX,
)
from hobsync.drivers.modbus.regmap import MODE_KEYS, Register, RegisterMap, load_register_map

from .drive_model import DriveModel, add_preset_option, params_for, preset_params
from .drive_params import DriveModelParams
from .embedded import ErrorLog, SimulatorAdapter

GENERIC_MAP = Path(__file__).resolve().parent.parent / "profiles" / "drives" / "generic-modbus.toml"
LOOPBACK = "127.0.0.1"
DEFAULT_FAULT_CODE = 0x2310  #: the alarm an injected ``fault`` raises (CiA 301: overcurrent)
TIMEOUT_START_S = 5.0  #: server start / stop
REALTIME_STEP_S = 0.005  #: process mode: models are stepped at least this often
_MODEL_MODE = {"csv": "csv", "profile_velocity": "pv"}
INJECTIONS = ("drop", "delay", "exception", "wrong_echo", "fault", "disconnect", "restore", "clear")
#: ``wrong_echo`` variants: what the echo of a write names wrongly
WRONG_ECHOES = ("address", "value", "count")


@dataclass
class _Injection:
    kind: str  #: drop, delay, exception or wrong_echo
    device_id: int | None  #: None: every device
    function_code: int | None  #: None: every function code
    remaining: int | None  #: None: until cleared
    address: int | None = None  #: None: every start address
    delay_s: float = 0.0
    code: int = 0
    echo: str = "address"  #: wrong_echo: the field that lies (:data:`WRONG_ECHOES`)

    def matches(self, device_id: int, fc: int, address: int | None) -> bool:
        if self.remaining is not None and self.remaining <= 0:
            return False
        if self.device_id is not None and self.device_id != device_id:
            return False
        if self.address is not None and address is not None and self.address != address:
            return False
        return self.function_code is None or self.function_code == fc

    def use(self) -> None:
        if self.remaining is not None:
            self.remaining -= 1


@dataclass
class SimulatedDrive:
    """One drive on the simulated line or gateway."""

    device_id: int
    map: RegisterMap
    model: DriveModel
    mode_key: str = ""  #: "csv" or "profile_velocity": the mode selected through the map
    requests: list[tuple[int, int, int]] = field(default_factory=list)  #: (fc, address, count) seen
    last_address: int | None = None  #: start address of the last request

    def __post_init__(self) -> None:
        if not self.mode_key:
            self.mode_key = next(k for k, m in MODE_KEYS.items() if m in self.map.modes)


class ModbusDriveSimulator(ErrorLog):
    """A Modbus server with simulated drives.  Use ``with`` or ``start()`` / ``stop()``.

    ``tcp=(host, port)`` (port 0 picks a free one: read :attr:`port`) or ``rtu=DEVICE``.
    ``clock`` returns seconds; the models advance by its differences."""

    def __init__(
        self,
        drives: list[SimulatedDrive],
        *,
        tcp: tuple[str, int] | None = None,
        rtu: str | None = None,
        baudrate: int = 115200,
        clock: Callable[[], float] = time.monotonic,
        realtime: bool = False,
    ):
        if (tcp is None) == (rtu is None):
            raise ValueError("give exactly one of tcp=(host, port) or rtu=DEVICE")
        if tcp is not None and not tcp[0].startswith("127."):
            raise ValueError(f"the simulator serves on loopback only, not {tcp[0]}")
        ids = [d.device_id for d in drives]
        if not drives or len(set(ids)) != len(ids) or not all(1 <= i <= 247 for i in ids):
            raise ValueError(f"need drives with distinct device ids in 1..247, got {ids}")
        self.drives = {d.device_id: d for d in drives}
        self.tcp = tcp
        self.rtu = rtu
        self.baudrate = baudrate
        self.clock = clock
        self.realtime = realtime
        self.port = tcp[1] if tcp else 0
        self._lock = threading.Lock()  # models and injections (server thread vs. test thread)
        self._last_t = clock()
        self._injections: list[_Injection] = []
        self._drop_next = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: ModbusTcpServer | ModbusSerialServer | None = None
        self._ticker: asyncio.Task[None] | None = None
        self.errors: list[tuple[str, BaseException]] = []  #: (where, error) in the simulator's own code

    # -- convenience -----------------------------------------------------------------
    @classmethod
    def single(
        cls,
        *,
        device_id: int = 1,
        map_path: str | Path = GENERIC_MAP,
        params: DriveModelParams | None = None,
        **kwargs: object,
    ) -> ModbusDriveSimulator:
        """One drive with the given map and model parameters."""
        rmap = load_register_map(map_path)
        return cls([SimulatedDrive(device_id, rmap, DriveModel(params))], **kwargs)  # type: ignore[arg-type]

    @property
    def model(self) -> DriveModel:
        """The model of the first drive (the only one, usually)."""
        return next(iter(self.drives.values())).model

    def drive(self, device_id: int) -> SimulatedDrive:
        return self.drives[device_id]

    # -- lifecycle -------------------------------------------------------------------
    def __enter__(self) -> ModbusDriveSimulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start the server thread and wait until it listens."""
        if self._thread is not None:
            return
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name="modbus-sim", daemon=True)
        self._thread.start()
        self._call(self._serve())
        if self.realtime:
            self._call(self._start_ticker())

    def stop(self) -> None:
        if self._loop is None:
            return
        try:
            self._call(self._shutdown(final=True))
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            if self._thread is not None:
                self._thread.join(TIMEOUT_START_S)
            self._loop.close()
            self._loop = None
            self._thread = None

    def _call(self, coro: object) -> object:
        assert self._loop is not None
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(TIMEOUT_START_S)  # type: ignore[arg-type]

    async def _serve(self) -> None:
        devices = [self._sim_device(d) for d in self.drives.values()]
        server: ModbusTcpServer | ModbusSerialServer
        if self.tcp is not None:
            server = ModbusTcpServer(
                devices,
                address=(self.tcp[0], self.port),
                framer=FramerType.SOCKET,
                trace_pdu=self._trace_pdu,
                trace_packet=self._trace_packet,
            )
        else:
            assert self.rtu is not None
            server = ModbusSerialServer(
                devices,
                port=self.rtu,
                framer=FramerType.RTU,
                baudrate=self.baudrate,
                trace_pdu=self._trace_pdu,
                trace_packet=self._trace_packet,
            )
        await server.serve_forever(background=True)
        self._server = server
        if self.tcp is not None and self.port == 0:
            transport = server.transport
            sockets = getattr(transport, "sockets", None) or []
            self.port = int(sockets[0].getsockname()[1])

    async def _shutdown(self, *, final: bool = False) -> None:
        if self._ticker is not None:
            self._ticker.cancel()
            self._ticker = None
        if self._server is not None:
            server, self._server = self._server, None
            await server.shutdown()
        if final:  # answers still being delayed are abandoned, not left pending
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _start_ticker(self) -> None:
        self._ticker = asyncio.get_running_loop().create_task(self._tick())

    async def _tick(self) -> None:
        while True:
            await asyncio.sleep(REALTIME_STEP_S)
            with self._lock:
                self._advance()

    # -- fault injection -------------------------------------------------------------
    def inject(
        self,
        name: str,
        *,
        device_id: int | None = None,
        function_code: int | None = None,
        address: int | None = None,
        count: int | None = None,
        delay_s: float = 0.0,
        code: int = 0,
        echo: str = "address",
    ) -> None:
        """Inject a fault.  ``drop`` / ``delay`` / ``exception`` / ``wrong_echo`` apply to
        ``count`` answers (None: until ``clear``) to requests matching ``device_id``,
        ``function_code`` and start ``address`` (None: any);
        ``exception`` returns ``code``; ``wrong_echo`` answers a write (FC06 / FC16 only)
        with an echo whose ``echo`` field (address, FC06 value, FC16 count) is off by one;
        ``fault`` sets drive fault ``code`` (default 0x2310)
        on ``device_id`` (default: every drive); ``disconnect`` closes the server,
        ``restore`` opens it again; ``clear`` removes drop/delay/exception injections."""
        if name not in INJECTIONS:
            raise ValueError(f"unknown injection {name!r}; known: {', '.join(INJECTIONS)}")
        if name == "disconnect":
            self._call(self._shutdown())
            return
        if name == "restore":
            if self._server is None:
                self._call(self._serve())
            return
        with self._lock:
            if name == "clear":
                self._injections.clear()
            elif name == "fault":
                self._advance()
                targets = [self.drives[device_id]] if device_id is not None else list(self.drives.values())
                for d in targets:
                    d.model.inject_fault(code or DEFAULT_FAULT_CODE)
            elif name == "exception":
                if code not in {c.value for c in ExcCodes}:
                    raise ValueError(
                        f"exception code must be one of {sorted(c.value for c in ExcCodes)}, is {code}"
                    )
                self._injections.append(_Injection(name, device_id, function_code, count, address, code=code))
            elif name == "wrong_echo":
                if echo not in WRONG_ECHOES:
                    raise ValueError(
                        f"wrong_echo: echo must be one of {', '.join(WRONG_ECHOES)}, is {echo!r}"
                    )
                self._injections.append(_Injection(name, device_id, function_code, count, address, echo=echo))
            elif name == "delay":
                if delay_s <= 0:
                    raise ValueError("delay needs delay_s > 0")
                self._injections.append(
                    _Injection(name, device_id, function_code, count, address, delay_s=delay_s)
                )
            else:
                self._injections.append(_Injection(name, device_id, function_code, count, address))

    def _take(self, kind: str, device_id: int, fc: int, address: int | None = None) -> _Injection | None:
        for inj in self._injections:
            if inj.kind == kind and inj.matches(device_id, fc, address):
                inj.use()
                return inj
        return None

    def _trace_pdu(self, sending: bool, pdu: ModbusPDU) -> ModbusPDU:
        fc = pdu.function_code & FUNCTION_CODE_MASK
        drive = self.drives.get(pdu.dev_id)
        with self._lock:
            if not sending:  # a request: log it (also the ones pymodbus itself refuses)
                if drive is not None:
                    address = int(getattr(pdu, "address", 0) or 0)
                    count = int(getattr(pdu, "count", 0) or len(getattr(pdu, "registers", []) or []))
                    drive.requests.append((fc, address, count))
                    drive.last_address = address
            elif drive is None:
                self._drop_next = True  # a real RS-485 line stays silent for unknown ids
            else:
                self._drop_next = self._take("drop", pdu.dev_id, fc, drive.last_address) is not None
                if fc in (FC_WRITE_SINGLE, FC_WRITE_MULTIPLE) and not pdu.isError():
                    wrong = self._take("wrong_echo", pdu.dev_id, fc, drive.last_address)
                    if wrong is not None:
                        _falsify_echo(pdu, wrong.echo)
        return pdu

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        if sending and self._drop_next:
            self._drop_next = False
            return b""
        return data

    # -- the drive -------------------------------------------------------------------
    def _sim_device(self, d: SimulatedDrive) -> SimDevice:
        simdata = [
            SimData(
                reg.address, count=reg.words, values=0, datatype=DataType.REGISTERS, readonly=reg.read_only
            )
            for reg in d.map.registers.values()
        ]
        regs = list(d.map.registers.values())
        return SimDevice(d.device_id, simdata=simdata, action=functools.partial(self._action, d, regs))

    async def _action(
        self,
        d: SimulatedDrive,
        regs: list[Register],
        fc: int,
        start: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """pymodbus's action hook for drive ``d`` (runs before pymodbus reads or stores the
        words).  An error in the simulator itself is kept in ``errors`` (for the tests) and
        answered as a device failure."""
        try:
            with self._lock:
                delay = self._take("delay", d.device_id, fc, address)
                injected = self._take("exception", d.device_id, fc, address)
            if delay is not None:
                await asyncio.sleep(delay.delay_s)
            if injected is not None:
                return ExcCodes(injected.code)
            access = d.map.access
            if fc not in access.function_codes:
                return ExcCodes.ILLEGAL_FUNCTION
            if count > (access.max_read_words if fc == FC_READ_HOLDING else access.max_write_words):
                return ExcCodes.ILLEGAL_VALUE
            with self._lock:
                self._advance()
                if values is not None and fc != FC_READ_HOLDING:
                    veto = self._apply_write(d, regs, address, [int(v) for v in values])
                    if veto is not None:
                        return veto
                self._refresh(d, regs, start, registers)
            return None
        except Exception as exc:
            self.record_error(exc, f"device {d.device_id} action hook")
            return ExcCodes.DEVICE_FAILURE

    def _advance(self) -> None:
        now = self.clock()
        dt = now - self._last_t
        if dt > 0:
            for d in self.drives.values():
                d.model.step(dt)
            self._last_t = now

    def _apply_write(
        self, d: SimulatedDrive, regs: list[Register], address: int, words: list[int]
    ) -> ExcCodes | None:
        end = address + len(words)
        touched = [r for r in regs if r.address < end and r.end > address]
        for r in touched:
            if r.address < address or r.end > end:
                return ExcCodes.ILLEGAL_ADDRESS  # half of a 32-bit register
        c = d.map.control
        model = d.model
        for r in touched:
            value = r.decode(words[r.address - address : r.end - address])
            if r.name == c.mode:
                key = next((k for k, m in MODE_KEYS.items() if d.map.modes.get(m) == value), None)
                if key is None:
                    return ExcCodes.ILLEGAL_VALUE
                d.mode_key = key
                if model.mode not in ("off", "quick_stop"):
                    model.set_mode(_MODEL_MODE[key])
            elif r.name == c.control:
                if value == c.enable_value:
                    if model.fault_code == 0:
                        model.set_mode(_MODEL_MODE[d.mode_key])
                        model.set_enabled(True)
                elif value == c.disable_value:
                    model.set_enabled(False)
                elif value == c.fault_reset_value:
                    if model.fault_code:
                        model.clear_fault()
                elif c.quick_stop_value is not None and value == c.quick_stop_value:
                    if model.power_stage_on:
                        model.quick_stop()
                else:
                    return ExcCodes.ILLEGAL_VALUE
            elif r.name == c.velocity_target:
                v = round(value)
                if d.mode_key == "csv":
                    model.set_csv_target(v)
                else:
                    model.set_pv_target(v)
        return None

    def _refresh(self, d: SimulatedDrive, regs: list[Register], start: int, registers: list[int]) -> None:
        """Write the model's state into the feedback registers."""
        c = d.map.control
        model = d.model
        status = 0
        if model.power_stage_on and not model.fault_code:
            status |= c.enabled_mask
        if model.fault_code:
            status |= c.fault_mask
        values: dict[str, int] = {c.status: status, c.position_actual: model.position_counts}
        if c.alarm:
            values[c.alarm] = model.fault_code
        if c.velocity_actual:
            values[c.velocity_actual] = model.velocity_counts_per_s
        for name, value in values.items():
            reg = d.map.registers[name]
            words = _encode_wrapped(reg, value)
            offset = reg.address - start
            if offset >= 0 and offset + reg.words <= len(registers):
                registers[offset : offset + reg.words] = words


def _falsify_echo(pdu: ModbusPDU, echo: str) -> None:
    """Make a write response name the next register (``address``), or the written value +1
    (``value``, FC06) or count +1 (``count``, FC16)."""
    if echo == "address":
        pdu.address = (pdu.address + 1) & ADDRESS_MAX
    elif echo == "value" and pdu.function_code == FC_WRITE_SINGLE:
        pdu.registers = [(pdu.registers[0] + 1) & WORD_MAX]
    elif echo == "count" and pdu.function_code == FC_WRITE_MULTIPLE:
        pdu.count += 1
    else:  # a value echo of FC16 / a count echo of FC06: the address lies instead
        pdu.address = (pdu.address + 1) & ADDRESS_MAX


def _encode_wrapped(reg: Register, value: float) -> list[int]:
    """Encode like a drive's register: integers wrap to the register width (position
    counters roll over), floats are stored as they are."""
    if reg.type == "f32":
        return reg.encode(value)
    bits = 16 * reg.words
    raw = round(value / reg.scale) % (1 << bits)
    if reg.type.startswith("i") and raw >= 1 << (bits - 1):
        raw -= 1 << bits
    return reg.encode(raw * reg.scale)


# -- pty pair for RTU tests ------------------------------------------------------------


class PtyPair:
    """Two connected pseudo-terminals made by ``socat`` (``a`` for the simulator, ``b``
    for the driver).  ``close()`` kills socat: both ends see the line disappear."""

    def __init__(self, timeout_s: float = TIMEOUT_START_S):
        exe = shutil.which("socat")
        if exe is None:
            raise FileNotFoundError("socat is not installed (apt-get install socat)")
        self._proc = subprocess.Popen(
            [exe, "-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"],
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            text=True,
        )
        paths: list[str] = []
        deadline = time.monotonic() + timeout_s
        assert self._proc.stderr is not None
        while len(paths) < 2 and time.monotonic() < deadline:
            line = self._proc.stderr.readline()
            if not line:
                break
            m = re.search(r"PTY is (\S+)", line)
            if m:
                paths.append(m.group(1))
        if len(paths) < 2:
            self.close()
            raise RuntimeError(f"socat did not report two ptys within {timeout_s} s")
        self.a, self.b = paths
        self._drain = threading.Thread(target=self._proc.stderr.read, daemon=True)
        self._drain.start()

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(TIMEOUT_START_S)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()

    def __enter__(self) -> PtyPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- embedded in a run ------------------------------------------------------------------


class ModbusEmbedded(SimulatorAdapter):
    """The embedded simulator of one ``modbus`` bus: a :class:`ModbusDriveSimulator` on
    127.0.0.1 (a free port: :attr:`spec` is valid after :meth:`start`) with one drive per
    present axis, each with its axis's register map; its clock is its own and moves one
    period per :meth:`after_cycle`.

    Fault kinds (:meth:`inject`): ``drive-fault`` (``code``: the alarm register, and so the
    map's fault bit, of every device of ``nodes``) and ``drop-frames`` (``count``: that many
    requests of each device go unanswered).  The other kinds are CAN ones."""

    fault_kinds = frozenset({"drive-fault", "drop-frames"})

    def __init__(self, profile_spec: str, axes: list[SimAxis], run_id: str):
        self.spec = profile_spec  #: ``tcp:127.0.0.1:PORT`` once started
        self.clock_s = 0.0  #: the simulated drives' clock, s
        params = {a.axis: params_for(a) for a in axes}
        drives = [
            SimulatedDrive(a.address, load_register_map(a.profile_path), DriveModel(params[a.axis]))
            for a in axes
            if a.present
        ]
        self.simulator: ModbusDriveSimulator = ModbusDriveSimulator(
            drives, tcp=(LOOPBACK, 0), clock=self._clock
        )
        self.nodes: dict[str, Any] = {a.axis: self.simulator.drive(a.address) for a in axes if a.present}

    def _clock(self) -> float:
        return self.clock_s

    def start(self) -> None:
        super().start()
        self.spec = f"tcp:{LOOPBACK}:{self.simulator.port}"

    def after_cycle(self, period_s: float) -> None:
        self.clock_s += period_s

    def inject(self, fault: Fault | str, **kw: Any) -> None:  # type: ignore[override]
        """Inject a :class:`~hobsync.drivers.base.Fault` of :attr:`fault_kinds` (ValueError
        for another kind, an unknown or bad parameter or a device id with no drive).  A
        string names an injection of :meth:`ModbusDriveSimulator.inject` instead (tests)."""
        if isinstance(fault, str):
            self.simulator.inject(fault, **kw)
            return
        if fault.kind not in self.fault_kinds:
            kinds = ", ".join(sorted(self.fault_kinds))
            raise ValueError(f"the modbus simulator cannot inject {fault.kind!r} (it injects: {kinds})")
        key = "code" if fault.kind == "drive-fault" else "count"
        unknown = sorted(set(fault.params) - {key})
        value = fault.params.get(key)
        if unknown or not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ValueError(
                f"fault {fault.kind} takes one parameter {key} (a positive integer), got {fault.params!r}"
            )
        if fault.kind == "drive-fault" and value > WORD_MAX:
            raise ValueError(f"fault drive-fault: code must be 1..0xFFFF, is {value:#x}")
        ids = sorted(self.simulator.drives) if fault.all_nodes else list(dict.fromkeys(fault.nodes))
        absent = [i for i in ids if i not in self.simulator.drives]
        if not ids or absent:
            devices = sorted(self.simulator.drives)
            raise ValueError(
                f"fault {fault.kind}: no simulated device at {absent or 'no address'} (devices: {devices})"
            )
        for i in ids:
            if fault.kind == "drive-fault":
                self.simulator.inject("fault", device_id=i, code=value)
            else:
                self.simulator.inject("drop", device_id=i, count=value)


def embedded(profile_spec: str, axes: list[SimAxis], run_id: str) -> ModbusEmbedded:
    """The ``modbus`` driver's :data:`~hobsync.drivers.base.SimulatorFactory` (not started)."""
    return ModbusEmbedded(profile_spec, axes, run_id)


# -- process entry point ---------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m hobsync.simulators.modbus", description=__doc__.split("\n")[0]
    )
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--tcp", metavar="127.0.0.1:PORT", help="serve Modbus TCP on loopback")
    where.add_argument("--rtu", metavar="DEVICE", help="serve Modbus RTU on a serial device or pty")
    ap.add_argument("--baud", type=int, default=115200, help="RTU baud rate (default 115200)")
    ap.add_argument(
        "--device-id", type=int, action="append", help="device id to simulate (repeatable; default 1)"
    )
    ap.add_argument("--map", default=str(GENERIC_MAP), help="register map TOML (default: generic-modbus)")
    add_preset_option(ap)
    args = ap.parse_args(argv)
    rmap = load_register_map(args.map)
    params = preset_params(args.preset)
    drives = [SimulatedDrive(i, rmap, DriveModel(params)) for i in (args.device_id or [1])]
    tcp = None
    if args.tcp:
        host, _, port = args.tcp.rpartition(":")
        tcp = (host, int(port))
    sim = ModbusDriveSimulator(drives, tcp=tcp, rtu=args.rtu, baudrate=args.baud, realtime=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with sim:
        where_txt = f"tcp {tcp[0]}:{sim.port}" if tcp else f"rtu {args.rtu} at {args.baud} baud"
        print(
            f"modbus simulator ready: {where_txt}, devices {sorted(sim.drives)}, map {rmap.name}", flush=True
        )
        while not stop.wait(0.5):
            if sim.errors:
                where, exc = sim.errors[-1]
                print(f"simulator error in {where}: {exc!r}", file=sys.stderr, flush=True)
                sim.errors.clear()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
