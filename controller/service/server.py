"""``hobsync serve``: the controller of one machine, served over HTTP (:mod:`.app`).

* **Where it listens.**  ``127.0.0.1:8470`` by default.  Any address that is not a loopback
  address needs ``--token-file``: then every request must carry
  ``Authorization: Bearer TOKEN`` (the file's first line, at least
  :data:`MIN_TOKEN_CHARS` characters), else the answer is 401 and nothing happens.  A
  token file also protects a loopback service.
* **The clock.**  On the embedded simulators the cycle runs on
  :class:`~hobsync.controller.runtime.engine.PacedSimClock`: the deterministic lockstep
  clock, paced to the wall clock, so a person sees real time and the records equal those of
  ``hobsync run``.  On real drives (``--bus``, a machine without simulated buses, or
  ``--realtime``) it runs on the wall clock.
* **Threads.**  The cycle runs in its own thread; uvicorn serves in the main thread.  The
  interpreter's thread switch interval is lowered to :data:`SWITCH_INTERVAL_S`, so that a
  request never holds the cycle off for the default 5 ms.
* **Shutdown** (Ctrl-C, SIGTERM): a machine that moves gets the synchronized stop and
  retract first (at most :data:`TIMEOUT_SHUTDOWN_STOP_S`), then the drives are released.
"""

from __future__ import annotations

import contextlib
import ipaddress
import signal
import socket
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hobsync.controller.errors import Problem, ProfileError

if TYPE_CHECKING:
    from hobsync.controller.hosts import HostServer

DEFAULT_LISTEN = "127.0.0.1:8470"
MIN_TOKEN_CHARS = 16
SWITCH_INTERVAL_S = 0.0005
TIMEOUT_SHUTDOWN_STOP_S = 120.0


def parse_listen(listen: str) -> tuple[str, int]:
    """``HOST:PORT`` (IPv6 in brackets) to its parts; ProfileError when malformed."""
    host, sep, port = listen.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ProfileError([Problem("(arguments)", "--listen", f"must be HOST:PORT, got {listen!r}")])
    return host, int(port)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def read_token(path: str | None, host: str) -> str | None:
    """The token of ``--token-file`` (None: no token).  A host that is not a loopback
    address needs one."""
    if path is None:
        if not is_loopback(host):
            raise ProfileError(
                [
                    Problem(
                        "(arguments)",
                        "--token-file",
                        f"listening on {host} (not a loopback address) needs a token file",
                    )
                ]
            )
        return None
    p = Path(path)
    if not p.is_file():
        raise ProfileError([Problem(path, "--token-file", "the file does not exist")])
    lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    token = lines[0].strip() if lines else ""
    if len(token) < MIN_TOKEN_CHARS or any(ch.isspace() or not ch.isprintable() for ch in token):
        raise ProfileError(
            [
                Problem(
                    path,
                    "--token-file",
                    f"its first line must be a token of at least {MIN_TOKEN_CHARS} "
                    "printable characters without spaces",
                )
            ]
        )
    return token


def serve(
    machine_ref: str,
    listen: str = DEFAULT_LISTEN,
    *,
    token_file: str | None = None,
    record_dir: Path = Path("."),
    jobs_dir: Path | None = None,
    profiles_dir: Path | None = None,
    bus: str | None = None,
    realtime: bool = False,
    hosts: Sequence[HostServer] = (),
    announce: Callable[[str], None] = print,
) -> int:
    """Run the service until interrupted; returns the exit code.  ProfileError: bad input
    (nothing was opened).  ``hosts``: protocol servers (Modbus TCP, OPC UA) that serve the
    same controller beside the HTTP API; their options are checked first, they start once
    the machine is open and stop before it shuts down."""
    import uvicorn

    from hobsync.controller.config.profiles import load_machine, resolve_path
    from hobsync.controller.control.controller import MachineController
    from hobsync.controller.runtime.engine import PacedSimClock, WallClock
    from hobsync.controller.runtime.machine import MachineRuntime

    from .app import make_app

    host, port = parse_listen(listen)
    token = read_token(token_file, host)
    problems = [p for h in hosts for p in h.check()]
    if problems:
        raise ProfileError(problems)
    machine = load_machine(resolve_path(machine_ref, "machines"))
    if not record_dir.is_dir():
        raise ProfileError([Problem(str(record_dir), "--records", "the folder does not exist")])
    if profiles_dir is not None and profiles_dir.exists() and not profiles_dir.is_dir():
        raise ProfileError([Problem(str(profiles_dir), "--profiles", "is a file, not a folder")])
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(socket.SOMAXCONN)  # connections wait in the backlog until uvicorn serves
    except OSError as exc:
        raise ProfileError([Problem("(arguments)", "--listen", f"cannot listen on {listen}: {exc}")]) from exc
    rt = MachineRuntime(machine, bus_override=bus)
    wall = bool(realtime or bus or not rt.simulated)
    ctl = MachineController(
        machine, WallClock() if wall else PacedSimClock(), record_dir=record_dir, runtime=rt
    )
    ctl.open()  # DriveError: the machine did not start
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    ctl.start_thread()
    started: list[HostServer] = []
    try:
        for h in hosts:
            h.start(ctl, announce)
            started.append(h)
        app = make_app(ctl, token=token, jobs_dir=jobs_dir, profiles_dir=profiles_dir)
        config = uvicorn.Config(
            app,
            log_level="warning",
            lifespan="off",
            access_log=False,
            http=_fastest("httptools", "h11"),
            loop=_fastest("uvloop", "asyncio"),
        )
        server = uvicorn.Server(config)
        bound = sock.getsockname()
        shown = f"[{bound[0]}]" if family == socket.AF_INET6 else bound[0]
        clock = "wall clock" if wall else "simulated clock paced to the wall clock"
        announce(f"hobsync serve: listening on http://{shown}:{bound[1]} (machine {machine.file}, {clock})")
        # uvicorn shuts down on SIGINT and SIGTERM and raises the signal again afterwards:
        # both end up here as KeyboardInterrupt, a normal shutdown
        signal.signal(signal.SIGTERM, _interrupt)
        with contextlib.suppress(KeyboardInterrupt):
            server.run(sockets=[sock])
    finally:
        try:
            for h in reversed(started):
                h.stop()
        finally:
            ctl.shutdown(TIMEOUT_SHUTDOWN_STOP_S)  # whatever a host did: the machine stops
    return 0


def _fastest(module: str, fallback: str) -> str:
    """uvicorn's C-based HTTP parser and event loop when installed (Linux: the project's
    dependencies), else the pure-Python ones: every request costs the cycle less CPU."""
    try:
        __import__(module)
    except ImportError:
        return fallback
    return module


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt
