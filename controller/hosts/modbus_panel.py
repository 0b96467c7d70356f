"""``hobsync serve --modbus HOST:PORT``: the control API as a Modbus TCP server, for the
operator panel of a retrofitted machine's PLC (docs/panels.md).

The register map is data (:mod:`.panel_map`, exported by ``hobsync panel-map --csv``).
This module is the only one of hobsync's hosts that imports pymodbus (3.16), and only
when the server starts (:meth:`ModbusPanelServer.start`): ``add_arguments`` and the help
text do not import it.  (The drive side imports pymodbus in ``drivers/modbus/bus.py`` and
``simulators/modbus.py``, nowhere else.)

* **Threads.**  pymodbus serves in a thread of its own with its own asyncio event loop.
  It reads the controller only through ``ctl.status()`` (a copy of the snapshot, which never
  blocks the cycle thread), every :data:`REFRESH_S`, into the registers' image; a read
  request is answered from that image.  A command is the controller's method, called in
  the server's thread (as an HTTP route calls it): the controller checks it against its
  state and queues it for the cycle thread.
* **Writes.**  A value out of its range is answered with exception 03 (ILLEGAL DATA
  VALUE) and nothing happens; a write to a read-only register (the acknowledgement, the
  mirror at 100+) or to half of a 32-bit value with 02 (ILLEGAL DATA ADDRESS).  A command
  that is illegal in the present state is answered normally and refused in the
  acknowledgement registers (docs/panels.md: the handshake), with the controller's reason.
  ``--modbus-read-only``: every write is answered with 01 (ILLEGAL FUNCTION).  Coils and
  discrete inputs do not exist: 01.
* **Where it listens.**  A loopback address unless ``--modbus-allow-remote`` (Modbus TCP has
  no authentication: anyone who reaches the port can start the machine).  Port 0 picks a
  free port; the line ``hobsync serve: modbus listening on HOST:PORT`` announces it.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import socket
import sys
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hobsync.controller.errors import HobsyncError, Problem, ProfileError

from . import panel_map as pm

OPTION = "--modbus"
REFRESH_S = 0.05  #: the status image (and the heartbeat) is refreshed this often
JOB_COUNT_EVERY = 20  #: refreshes between two counts of the job list (1 s)
TIMEOUT_START_S = 10.0  #: the server thread starts / stops within this
FC_WRITES = frozenset({5, 6, 15, 16, 22, 23})
FC_BITS = frozenset({1, 2, 5, 15})  #: coils and discrete inputs: not offered


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hobsync serve`` options (import-light: no pymodbus)."""
    g = parser.add_argument_group("Modbus TCP server for operator panels (docs/panels.md)")
    g.add_argument(OPTION, metavar="HOST:PORT", help="serve the control API as Modbus TCP (port 0: any free)")
    g.add_argument(
        "--modbus-word-order",
        choices=pm.WORD_ORDERS,
        default=None,
        help="order of the two words of 32-bit values (default ABCD: high word first)",
    )
    g.add_argument(
        "--modbus-read-only", action="store_true", help="status only: every write gets exception 01"
    )
    g.add_argument(
        "--modbus-allow-remote",
        action="store_true",
        help="allow a non-loopback --modbus address (Modbus TCP has no authentication)",
    )


def from_args(args: argparse.Namespace) -> ModbusPanelServer | None:
    """The server ``hobsync serve`` was asked for (None: no ``--modbus``).  ProfileError:
    a Modbus option without ``--modbus``."""
    listen = getattr(args, "modbus", None)
    others = {
        "--modbus-word-order": getattr(args, "modbus_word_order", None) is not None,
        "--modbus-read-only": bool(getattr(args, "modbus_read_only", False)),
        "--modbus-allow-remote": bool(getattr(args, "modbus_allow_remote", False)),
    }
    if listen is None:
        given = [opt for opt, on in others.items() if on]
        if given:
            raise ProfileError([Problem("(arguments)", o, f"needs {OPTION} HOST:PORT") for o in given])
        return None
    profiles = Path(getattr(args, "profiles", "hobsync-profiles"))
    return ModbusPanelServer(
        listen,
        word_order=args.modbus_word_order or "ABCD",
        read_only=args.modbus_read_only,
        allow_remote=args.modbus_allow_remote,
        job_dirs=[Path(getattr(args, "jobs", "jobs")), profiles / "jobs"],
    )


def parse_address(text: str) -> tuple[str, int] | None:
    """``HOST:PORT`` (IPv6 in brackets) to its parts; None when malformed."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not (sep and host and port.isdigit() and int(port) <= 65535):
        return None
    return host, int(port)


class ModbusPanelServer:
    """The Modbus TCP server of ``hobsync serve`` (a :class:`~hobsync.controller.hosts.HostServer`)."""

    name = "Modbus TCP"

    def __init__(
        self,
        listen: str,
        *,
        word_order: str = "ABCD",
        read_only: bool = False,
        allow_remote: bool = False,
        job_dirs: list[Path] | None = None,
    ):
        self.listen = listen
        self.word_order = word_order
        self.read_only = read_only
        self.allow_remote = allow_remote
        self.job_dirs = list(job_dirs or [])
        self.port = 0  #: the bound port, once started
        self.heartbeat = 0
        self._ctl: Any = None
        self._image = [0] * pm.INPUT_WORDS  #: the input registers, refreshed by the ticker
        self._ack = [0] * (pm.ACK_END - pm.ACK_FIRST)  #: holding ack_result .. ack_reason
        self._last_cycle: int | None = None
        self._job_count = 0
        self._ticks = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._ticker: asyncio.Task[None] | None = None
        self._failing = ""  #: the error the refresh reported last ("" : none)

    # -- options -------------------------------------------------------------------------
    def check(self) -> list[Problem]:
        """The address: well-formed, loopback unless allowed, and free to listen on."""
        from hobsync.controller.service.server import is_loopback

        where = parse_address(self.listen)
        if where is None:
            return [Problem("(arguments)", OPTION, f"must be HOST:PORT (port 0..65535), got {self.listen!r}")]
        host, port = where
        if not is_loopback(host) and not self.allow_remote:
            rule = (
                f"listening on {host} (not a loopback address) needs --modbus-allow-remote: "
                "Modbus TCP has no authentication"
            )
            return [Problem("(arguments)", OPTION, rule)]
        try:  # refused now, before the machine opens, rather than after
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            with socket.socket(family, socket.SOCK_STREAM) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((host, port))
        except OSError as exc:
            return [Problem("(arguments)", OPTION, f"cannot listen on {self.listen}: {exc}")]
        return []

    # -- lifecycle -----------------------------------------------------------------------
    def start(self, ctl: Any, announce: Callable[[str], None]) -> None:
        """Serve ``ctl`` in a thread of its own; announce the bound address."""
        where = parse_address(self.listen)
        assert where is not None, "check() first"
        self._ctl = ctl
        self._refresh()
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name="hobsync-modbus", daemon=True)
        self._thread.start()
        try:
            asyncio.run_coroutine_threadsafe(self._serve(*where), loop).result(TIMEOUT_START_S)
        except (OSError, RuntimeError) as exc:
            self.stop()
            problem = Problem("(arguments)", OPTION, f"cannot listen on {self.listen}: {exc}")
            raise ProfileError([problem]) from exc
        host = f"[{where[0]}]" if ":" in where[0] else where[0]
        mode = f"word order {self.word_order}" + (", read-only" if self.read_only else "")
        announce(f"hobsync serve: modbus listening on {host}:{self.port} ({mode})")

    def stop(self) -> None:
        loop = self._loop
        if loop is None:
            return
        try:
            if loop.is_running():
                asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(TIMEOUT_START_S)
        finally:
            loop.call_soon_threadsafe(loop.stop)
            if self._thread is not None:
                self._thread.join(TIMEOUT_START_S)
            loop.close()
            self._loop = self._thread = None

    async def _serve(self, host: str, port: int) -> None:
        from pymodbus.framer import FramerType
        from pymodbus.server import ModbusTcpServer
        from pymodbus.simulator import DataType, SimData, SimDevice

        def block(regs: tuple[pm.Register, ...]) -> list[SimData]:
            kind = DataType.REGISTERS
            return [SimData(r.address, count=r.words, datatype=kind, readonly=r.access == "r") for r in regs]

        bits = [SimData(0, values=False, datatype=DataType.BITS)]  # pymodbus needs every block: refused (01)
        tables = (bits, list(bits), block(pm.HOLDING), block(pm.INPUT))
        device = SimDevice(0, simdata=tables, action=self._action)  # device id 0: answers every unit id
        _one_line_logs()
        server = ModbusTcpServer([device], address=(host, port), framer=FramerType.SOCKET)
        await server.serve_forever(background=True)
        self._server = server
        sockets = getattr(server.transport, "sockets", None) or []
        self.port = int(sockets[0].getsockname()[1]) if sockets else port
        self._ticker = asyncio.get_running_loop().create_task(self._tick())

    async def _shutdown(self) -> None:
        ticker, server = self._ticker, self._server
        self._ticker = self._server = None
        if ticker is not None:
            ticker.cancel()
        if server is not None:
            await server.shutdown()  # closes the listener and every connection

    async def _tick(self) -> None:
        while True:
            await asyncio.sleep(REFRESH_S)
            try:
                self._refresh()
                self._failing = ""
            except Exception as exc:  # not swallowed: said on stderr (once); the next refresh tries again
                if repr(exc) != self._failing:
                    self._failing = repr(exc)
                    _report("status refresh")

    def _refresh(self) -> None:
        """The input registers from a copy of the controller's snapshot."""
        from hobsync.controller.service.catalog import job_list

        st = self._ctl.status()
        if not st:
            return
        if st.get("cycle") != self._last_cycle:
            self._last_cycle = st.get("cycle")
            self.heartbeat = (self.heartbeat + 1) % (1 << 32)
        if self._ticks % JOB_COUNT_EVERY == 0:
            self._job_count = len(job_list(self.job_dirs))
        self._ticks += 1
        alarm = pm.alarm_code(_alarm_kind(self._ctl, st))
        values = pm.status_values(st, heartbeat=self.heartbeat, job_count=self._job_count, alarm=alarm)
        self._image = pm.input_words(values, self.word_order)

    # -- requests (pymodbus's action hook, in the server's thread) ----------------------------
    async def _action(
        self,
        fc: int,
        start: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> Any:
        """Called before pymodbus reads or stores the words (``registers``: the whole block
        of the table, from ``start``).  Returns an exception code, or None to go on."""
        from pymodbus.constants import ExcCodes

        try:
            if fc in FC_BITS or (values is not None and self.read_only):
                return ExcCodes.ILLEGAL_FUNCTION
            if fc == 4:  # both blocks start at address 0 (start == 0)
                registers[: pm.INPUT_WORDS] = self._image
                return None
            if values is not None:
                return self._write(address, [int(v) for v in values], registers)
            self._show_holding(registers, keep_command=fc == 6)  # FC06's answer echoes the write
            return None
        except Exception:  # said on stderr, answered as a device failure (04)
            _report(f"request fc {fc} at {address}")
            return ExcCodes.DEVICE_FAILURE

    def _show_holding(self, registers: list[int], *, keep_command: bool) -> None:
        feed, hob = pm.by_name(pm.INPUT, "feed_override"), pm.by_name(pm.INPUT, "hob_override")
        registers[2:4] = self._image[feed.address : feed.end]
        registers[4:6] = self._image[hob.address : hob.end]
        registers[pm.ACK_FIRST : pm.ACK_END] = self._ack
        registers[pm.MIRROR_BASE : pm.MIRROR_BASE + pm.INPUT_WORDS] = self._image
        if not keep_command:
            registers[0] = 0  # the command was handled when its write was answered

    def _write(self, address: int, words: list[int], registers: list[int]) -> Any:
        """Check every value of a write (03 / 02, nothing done), then carry it out:
        the overrides first, the command last."""
        from pymodbus.constants import ExcCodes

        from hobsync.controller.control.state import BadCommand, check_override

        end = address + len(words)
        got: dict[str, Any] = {}
        for r in pm.WRITABLE:
            if r.address < end and r.end > address:
                if r.address < address or r.end > end:
                    return ExcCodes.ILLEGAL_ADDRESS  # half of a 32-bit value
                got[r.name] = pm.decode(r, words[r.address - address : r.end - address], self.word_order)
        command, job = got.get("command", 0), got.get("job_index")
        if command and command not in pm.COMMANDS:
            return ExcCodes.ILLEGAL_VALUE
        if job is not None and job > self._job_count and job > self._count_jobs():
            return ExcCodes.ILLEGAL_VALUE
        overrides = {k.removesuffix("_override"): v for k, v in got.items() if k.endswith("_override")}
        try:
            for name, value in overrides.items():
                check_override(self._ctl.machine.overrides, name, value)
        except BadCommand:
            return ExcCodes.ILLEGAL_VALUE
        if overrides:
            self._handle(pm.ACK_OVERRIDE, lambda: self._ctl.set_override(**overrides))
        if command:
            self._handle(command, lambda: self._command(command, registers[1] if job is None else job))
        return None

    def _count_jobs(self) -> int:
        from hobsync.controller.service.catalog import job_list

        self._job_count = len(job_list(self.job_dirs))
        return self._job_count

    def _command(self, code: int, job_index: int) -> str:
        """Run command ``code`` on the controller; returns a refusal of a bad value ("": none)."""
        ctl = self._ctl
        name = pm.COMMANDS[code]
        if name == "load":
            return self._load(job_index)
        if name == "confirm":
            prompt = ctl.status().get("prompt") or {}
            ctl.confirm(str(prompt.get("id") or ""))
        elif name == "start":
            ctl.start()  # attended: the panel confirms each prompt (command 6)
        else:
            getattr(ctl, name)()  # hold, resume, stop, reset, home, estop
        return ""

    def _load(self, job_index: int) -> str:
        from hobsync.controller.service.catalog import job_list

        jobs = job_list(self.job_dirs)
        if not 1 <= job_index <= len(jobs):
            return f"job_index {job_index} is not in 1..{len(jobs)}"
        job = jobs[job_index - 1]
        problems = self._ctl.load(job["name"] if job["source"] == "built-in" else job["source"])
        if problems:
            return f"{len(problems)} problem(s): {problems[0].key}: {problems[0].rule}"
        return ""

    def _handle(self, code: int, fn: Callable[[], Any]) -> None:
        """Run ``fn`` and acknowledge it (holding ack_result, ack_seq, ack_command, ack_reason)."""
        from hobsync.controller.control.state import BadCommand, CommandRefused

        try:
            bad = fn()
            result, reason = (pm.ACK_BAD_VALUE, bad) if bad else (pm.ACK_ACCEPTED, "")
        except CommandRefused as exc:
            result, reason = pm.ACK_REFUSED, exc.reason
        except BadCommand as exc:
            result, reason = pm.ACK_BAD_VALUE, str(exc)
        except HobsyncError as exc:  # another error of the controller: the panel shows it
            result, reason = pm.ACK_FAILED, str(exc)
            print(f"hobsync serve: modbus: command {code} failed: {exc}", file=sys.stderr, flush=True)
        seq = (self._ack[1] + 1) & 0xFFFF
        text = pm.encode(pm.by_name(pm.HOLDING, "ack_reason"), reason)
        self._ack = [result, seq, code, *text]


def _alarm_kind(ctl: Any, status: dict[str, Any]) -> str | None:
    """The kind of the snapshot's newest alarm (None: no alarm; "" when not found)."""
    alarms = status.get("alarms") or []
    if not alarms:
        return None
    runner = ctl.runner
    for al in reversed(list(runner.alarms) if runner is not None else []):
        if al.message == alarms[-1]:
            return str(al.kind)
    return ""


class _FirstLine(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return "hobsync serve: pymodbus: " + record.getMessage().split("\n", 1)[0]


def _one_line_logs() -> None:
    """pymodbus logs a malformed frame from a client as an error with its last frames
    appended (ten lines); here each stays one line on stderr."""
    log = logging.getLogger("pymodbus")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_FirstLine())
        log.addHandler(handler)
        log.propagate = False


def _report(where: str) -> None:
    print(f"hobsync serve: modbus: error in {where}:\n{traceback.format_exc()}", file=sys.stderr, flush=True)
