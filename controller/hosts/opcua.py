"""``hobsync serve --opcua opc.tcp://127.0.0.1:4840``: an OPC UA server for the plant, on the
one :class:`~hobsync.controller.control.controller.MachineController` of ``hobsync serve``.

* **The address space** (docs/opcua.md) is built by hand in the namespace
  :data:`NAMESPACE_URI`, with the BrowseNames of OPC 40501 (UA for Machine Tools) where they
  fit: ``Objects/Machines/{machine}`` with ``Identification``, ``Monitoring``,
  ``Production/ActiveProgram`` and ``Notification/Messages``, and the ``HobsyncControl``
  object with the methods ``Start``, ``Hold``, ``Resume``, ``Stop`` and ``Reset``.  (The
  companion nodeset itself cannot be loaded into asyncua 2.1.)
* **Threads.**  The server runs in a thread of its own with its own asyncio loop.  Every
  :data:`UPDATE_PERIOD_S` it takes a copy of the status snapshot (``ctl.status()``, never
  blocks the cycle) and the new alarms of the event log, and writes the values that changed.
* **Who may do what.**  Anonymous sessions read, browse and subscribe; they may not call a
  method (``BadUserAccessDenied``).  Sessions that log in with a user of ``--opcua-users``
  (lines ``user:scrypt$N$r$p$SALT$HASH``, made by ``python -m hobsync.controller.hosts.opcua
  hash-password USER``) may also call the methods; a wrong password ends the session's
  activation.  A command the controller refuses answers ``BadInvalidState`` (a bad value:
  ``BadInvalidArgument``) and its reason, as the method's output ``Message`` and in
  ``HobsyncControl/LastCommandResult``.
* **Where it listens.**  A loopback address by default; any other address needs
  ``--opcua-users`` (refused before anything opens, like ``--listen`` without a token file).
  Port 0 takes an ephemeral port; the announced line names the real one.

asyncua is imported only here, and only when the server starts.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import hashlib
import hmac
import importlib.util
import re
import secrets
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from hobsync.controller.errors import HobsyncError, Problem, ProfileError

NAMESPACE_URI = "urn:hobsync:opcua"  #: our namespace: the BrowseNames follow OPC 40501
UPDATE_PERIOD_S = 0.05  #: the variables are updated from the status snapshot at 20 Hz
ALARMS_SHOWN = 10  #: Notification/Messages holds the newest alarms
ROTATING_MIN_DEG_PER_S = 0.5  #: the hob spindle counts as rotating above this speed
HOB_AXIS = "B"  #: the hob spindle's axis letter (ISO 841, README)
TIMEOUT_START_S = 60.0  #: asyncua's Server.init() takes 2-6 s on the 2-core reference host
TIMEOUT_STOP_S = 10.0
SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**14, 8, 1  #: the password hash (65-73 ms per login, docs/opcua.md)
INSTALL_RULE = "needs asyncua: install hobsync[opcua]"
USER_NAME = re.compile(r"[A-Za-z0-9_.@-]{1,64}")
PASSWORD_HASH = re.compile(r"scrypt\$(\d+)\$(\d+)\$(\d+)\$([0-9a-f]{16,128})\$([0-9a-f]{64})")
#: the controller's state -> OPC 40501 ChannelState (0 Active, 1 Interrupted, 2 Reset)
CHANNEL_STATE = {"homing": 0, "running": 0, "stopping": 0, "hold": 1, "awaiting": 1}
#: the controller's state -> the CurrentState of OPC 40501's ProductionStateMachine; in idle
#: and ready: the last job's outcome (Initializing: none yet, Ended: completed, Aborted: stopped)
PROGRAM_STATE = {
    "homing": "Running",
    "running": "Running",
    "stopping": "Running",
    "hold": "Interrupted",
    "awaiting": "Interrupted",
    "fault": "Aborted",
    "estop": "Aborted",
}
#: method -> its description (the node's Description attribute)
METHODS: dict[str, str] = {
    "Start": "cycle start (homes first when needed); input Unattended confirms the prompts as they come",
    "Hold": "feed hold",
    "Resume": "resume the feed after a hold",
    "Stop": "the synchronized stop and retract",
    "Reset": "reset the drives' faults after a fault or an emergency stop",
}


# -- options ------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hobsync serve`` options (no asyncua import here)."""
    group = parser.add_argument_group("OPC UA server for the plant (docs/opcua.md)")
    group.add_argument(
        "--opcua",
        metavar="opc.tcp://HOST:PORT",
        help="also serve OPC UA (OPC 40501 names; anonymous: read-only); loopback unless --opcua-users",
    )
    group.add_argument(
        "--opcua-users",
        metavar="FILE",
        help="users who may call the OPC UA methods: lines user:scrypt$... "
        "(python -m hobsync.controller.hosts.opcua hash-password USER)",
    )


def from_args(args: argparse.Namespace) -> OpcUaServer | None:
    if getattr(args, "opcua", None) is None:
        if getattr(args, "opcua_users", None) is not None:
            return OpcUaServer("", args.opcua_users)  # check() names the missing --opcua
        return None
    return OpcUaServer(args.opcua, getattr(args, "opcua_users", None))


def parse_endpoint(url: str) -> tuple[str, int] | None:
    """``opc.tcp://HOST:PORT`` (IPv6 in brackets) to its parts; None when malformed."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        return None
    if parts.scheme != "opc.tcp" or not parts.hostname or port is None or parts.path not in ("", "/"):
        return None
    if parts.query or parts.fragment or parts.username is not None:
        return None
    return parts.hostname, port


def _is_loopback(host: str) -> bool:
    from hobsync.controller.service.server import is_loopback

    return is_loopback(host)


# -- users --------------------------------------------------------------------------------
def hash_password(password: str, salt: bytes | None = None) -> str:
    """The ``scrypt$N$r$p$SALT$HASH`` line part of ``password`` (a fresh salt by default)."""
    salt = salt if salt is not None else secrets.token_bytes(16)
    digest = hashlib.scrypt(password.encode(), salt=salt, n=SCRYPT_N, r=SCRYPT_R, p=SCRYPT_P, dklen=32)
    return f"scrypt${SCRYPT_N}${SCRYPT_R}${SCRYPT_P}${salt.hex()}${digest.hex()}"


def verify_password(stored: str, password: str) -> bool:
    m = PASSWORD_HASH.fullmatch(stored)
    if m is None:
        return False
    n, r, p = (int(g) for g in m.groups()[:3])
    salt, expected = bytes.fromhex(m.group(4)), bytes.fromhex(m.group(5))
    digest = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=len(expected))
    return hmac.compare_digest(digest, expected)


def _cost_ok(n: int, r: int, p: int) -> bool:
    """scrypt parameters that hashlib takes: N a power of 2, within its default memory limit."""
    return n >= 2 and not n & (n - 1) and r >= 1 and 1 <= p <= 16 and 128 * n * r <= 32 * 2**20


def read_users(path: str) -> tuple[dict[str, str], list[Problem]]:
    """The users of an ``--opcua-users`` file (name -> hash) and every problem of it."""
    p = Path(path)
    if not p.is_file():
        return {}, [Problem(path, "--opcua-users", "the file does not exist")]
    users: dict[str, str] = {}
    problems: list[Problem] = []
    rule = "must be user:scrypt$N$r$p$SALT$HASH (python -m hobsync.controller.hosts.opcua hash-password USER)"
    for no, raw in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, _, stored = line.partition(":")
        m = PASSWORD_HASH.fullmatch(stored)
        if not USER_NAME.fullmatch(name) or m is None or not _cost_ok(*(int(g) for g in m.groups()[:3])):
            problems.append(Problem(path, f"line {no}", rule))
        elif name in users:
            problems.append(Problem(path, f"line {no}", f"user {name!r} is given twice"))
        else:
            users[name] = stored
    if not users and not problems:
        problems.append(Problem(path, "--opcua-users", "has no user"))
    return users, problems


# -- the host server ----------------------------------------------------------------------
class OpcUaServer:
    """The OPC UA server of ``hobsync serve`` (a :class:`~hobsync.controller.hosts.HostServer`)."""

    name = "OPC UA"

    def __init__(self, url: str, users_file: str | None = None):
        self.url = url
        self.users_file = users_file
        self.users: dict[str, str] = {}
        self.endpoint = ""  #: the URL it listens on (the real port), once started
        self.start_s = 0.0  #: wall time from start() to listening
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def check(self) -> list[Problem]:
        if not self.url:
            return [Problem("(arguments)", "--opcua-users", "needs --opcua opc.tcp://HOST:PORT")]
        where = parse_endpoint(self.url)
        if where is None:
            return [Problem("(arguments)", "--opcua", f"must be opc.tcp://HOST:PORT, got {self.url!r}")]
        host, port = where
        problems: list[Problem] = []
        if self.users_file is not None:
            self.users, problems = read_users(self.users_file)
        elif not _is_loopback(host):
            rule = f"listening on {host} (not a loopback address) needs --opcua-users"
            problems.append(Problem("(arguments)", "--opcua-users", rule))
        if importlib.util.find_spec("asyncua") is None:
            problems.append(Problem("(arguments)", "--opcua", INSTALL_RULE))
        if not problems:
            problems += _probe(host, port)
        return problems

    def start(self, ctl: Any, announce: Callable[[str], None]) -> None:
        t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, args=(ctl,), name="hobsync-opcua", daemon=True)
        self._thread.start()
        if not self._ready.wait(TIMEOUT_START_S):
            raise HobsyncError(f"the OPC UA server did not start within {TIMEOUT_START_S:g} s")
        if self._error is not None:
            if isinstance(self._error, ImportError):
                raise ProfileError([Problem("(arguments)", "--opcua", INSTALL_RULE)])
            if isinstance(self._error, OSError):
                rule = f"cannot listen on {self.url}: {self._error}"
                raise ProfileError([Problem("(arguments)", "--opcua", rule)])
            raise self._error
        if not self.endpoint:  # the thread ended before it listened (its error is on stderr)
            raise HobsyncError("the OPC UA server did not start")
        self.start_s = time.monotonic() - t0
        who = f"{len(self.users)} user(s) may call methods" if self.users else "anonymous, read-only"
        announce(
            f"hobsync serve: opcua listening on {self.endpoint} ({who}; started in {self.start_s:.1f} s)"
        )

    def stop(self) -> None:
        loop, stopping, thread = self._loop, self._stopping, self._thread
        if loop is not None and stopping is not None and thread is not None and thread.is_alive():
            with contextlib.suppress(RuntimeError):  # the loop closed in the meantime
                loop.call_soon_threadsafe(stopping.set)
        if thread is not None:
            thread.join(TIMEOUT_STOP_S)

    def _run(self, ctl: Any) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main(ctl))
        except Exception as exc:  # after it started: said on stderr, the server is gone
            print(f"hobsync serve: error: the OPC UA server stopped: {exc!r}", file=sys.stderr, flush=True)
            raise
        finally:
            self._ready.set()
            loop.close()

    async def _main(self, ctl: Any) -> None:
        self._stopping = asyncio.Event()
        try:
            space = await _open(ctl, self.url, self.users)
        except (ImportError, OSError) as exc:
            self._error = exc
            return
        except BaseException as exc:
            self._error = exc
            raise
        self.endpoint = space.endpoint
        self._ready.set()
        try:
            await space.run(self._stopping)
        finally:
            await space.server.stop()


def _probe(host: str, port: int) -> list[Problem]:
    """Whether ``host:port`` can be listened on, before anything opens."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        family, kind, proto, _, addr = infos[0]
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(addr)
    except OSError as exc:
        return [Problem("(arguments)", "--opcua", f"cannot listen on {host}:{port}: {exc}")]
    return []


# -- the address space (asyncua from here on) ------------------------------------------------
def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _monitoring(st: dict[str, Any], alarms: list[dict[str, Any]]) -> dict[str, Any]:
    """The values of the variables from one status snapshot and the newest alarms
    (``{"message", "time"}``, newest first): path -> value."""
    hob = (st.get("axes") or {}).get(HOB_AXIS) or {}
    overrides = st.get("overrides") or {}
    state = st["state"]
    last = st.get("last_result")
    outcome = "Initializing" if last is None else "Ended" if last.get("completed") else "Aborted"
    return {
        "Monitoring/ControllerState": state,
        "Monitoring/Channel1/ChannelState": CHANNEL_STATE.get(state, 2),
        "Monitoring/Channel1/FeedOverride": float(overrides.get("feed", 1.0)) * 100.0,
        "Monitoring/Hob/IsRotating": abs(hob.get("velocity") or 0.0) > ROTATING_MIN_DEG_PER_S,
        "Monitoring/Hob/Override": float(overrides.get("hob", 1.0)) * 100.0,
        "Monitoring/SyncError_um": float(st.get("sync_error_um") or 0.0),
        "Monitoring/SyncErrorRms_um": float(st.get("sync_error_rms_um") or 0.0),
        "Monitoring/PassFraction": float(st.get("pass_fraction") or 0.0),
        "Monitoring/Part": int(st.get("part") or 0),
        "Monitoring/Parts": int(st.get("parts") or 0),
        "Monitoring/Coupled": bool(st.get("coupled")),
        "Monitoring/TimeLeft_s": float(st.get("time_left_s") or 0.0),
        "Monitoring/MachineTime_s": float(st.get("t_s") or 0.0),
        "Production/ActiveProgram/Name": st.get("job") or "",
        "Production/ActiveProgram/State/CurrentState": PROGRAM_STATE.get(state, outcome),
        "Notification/Messages/AlarmTexts": [a["message"] for a in alarms],
        "Notification/Messages/AlarmTimes": [a["time"] for a in alarms],
    }


class _Space:
    """The running server, its nodes and the update loop."""

    def __init__(self, server: Any, ctl: Any, ns: int, root: str, endpoint: str):
        from asyncua import ua

        self.ua = ua
        self.server, self.ctl, self.ns, self.root, self.endpoint = server, ctl, ns, root, endpoint
        self.nodes: dict[str, Any] = {}  #: path under the machine -> NodeId
        self.types: dict[str, Any] = {}  #: path -> VariantType
        self.last: dict[str, Any] = {}
        self.alarms: list[dict[str, Any]] = []
        self.seq = 0

    def node_id(self, path: str) -> Any:
        return self.ua.NodeId(f"{self.root}/{path}", self.ns)

    async def run(self, stopping: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        due = loop.time()
        while not stopping.is_set():
            await self.update()
            due = max(due + UPDATE_PERIOD_S, loop.time())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stopping.wait(), due - loop.time())

    async def update(self) -> None:
        """Write the variables that changed since the last update."""
        ua = self.ua
        st = self.ctl.status()
        for e in self.ctl.events_since(self.seq):
            self.seq = e["seq"]
            if e.get("kind") == "alarm":
                when = dt.datetime.fromtimestamp(e["time_unix_s"], dt.UTC)
                self.alarms.insert(0, {"message": str(e.get("message", "")), "time": when})
        del self.alarms[ALARMS_SHOWN:]
        now = _now()
        for path, value in _monitoring(st, self.alarms).items():
            if self.last.get(path, ...) == value:
                continue
            self.last[path] = value if not isinstance(value, list) else list(value)
            if self.types[path] == ua.VariantType.LocalizedText:
                value = ua.LocalizedText(value)
            dv = ua.DataValue(ua.Variant(value, self.types[path]), SourceTimestamp=now, ServerTimestamp=now)
            await self.server.write_attribute_value(self.nodes[path], dv)

    async def call(self, name: str, *args: Any) -> Any:
        """A method: the controller's command in a worker thread; its answer as the result."""
        from hobsync.controller.control.state import BadCommand, CommandRefused

        ua, ctl = self.ua, self.ctl
        wanted = 1 if name == "Start" else 0  # Start(Unattended: Boolean), the others nothing
        bad = (
            ua.StatusCodes.BadArgumentsMissing
            if len(args) < wanted
            else ua.StatusCodes.BadTooManyArguments
            if len(args) > wanted
            else ua.StatusCodes.BadTypeMismatch
            if args and args[0].VariantType != ua.VariantType.Boolean
            else None
        )
        if bad is not None:
            return ua.CallMethodResult(StatusCode=ua.StatusCode(bad))
        commands: dict[str, Callable[[], Any]] = {
            "Start": lambda: ctl.start(unattended=bool(args[0].Value)),
            "Hold": ctl.hold,
            "Resume": ctl.resume,
            "Stop": ctl.stop,
            "Reset": ctl.reset,
        }
        code = ua.StatusCodes.Good
        try:
            out = await asyncio.to_thread(commands[name])
            message = f"{name}: accepted" + (f" (record {out.name})" if isinstance(out, Path) else "")
        except CommandRefused as exc:
            code, message = ua.StatusCodes.BadInvalidState, str(exc)
        except BadCommand as exc:
            code, message = ua.StatusCodes.BadInvalidArgument, str(exc)
        except HobsyncError as exc:  # the machine refused it otherwise (HTTP: 409)
            refused = f"{name.lower()} refused in state {ctl.state.value}: {exc}"
            code, message = ua.StatusCodes.BadInvalidState, refused
        result = ua.Variant(message, ua.VariantType.String)
        await self.server.write_attribute_value(
            self.node_id("HobsyncControl/LastCommandResult"), ua.DataValue(result, SourceTimestamp=_now())
        )
        return ua.CallMethodResult(StatusCode=ua.StatusCode(code), OutputArguments=[result])


async def _open(ctl: Any, url: str, users: dict[str, str]) -> _Space:
    """asyncua's server with our address space, listening (ImportError: no asyncua)."""
    import logging

    from asyncua import Server, ua

    from hobsync.controller import __version__

    logging.getLogger("asyncua").setLevel(logging.ERROR)  # its warnings about the defaults we change
    server = Server(user_manager=_user_manager(users))
    await server.init()
    server.set_endpoint(url)
    server.set_server_name(f"hobsync {ctl.machine.name}")
    server.set_security_policy([ua.SecurityPolicyType.NoSecurity], permission_ruleset=_ruleset())
    tokens = [ua.AnonymousIdentityToken, *([ua.UserNameIdentityToken] if users else [])]
    server.set_identity_tokens(tokens)
    ns = await server.register_namespace(NAMESPACE_URI)
    machine = ctl.machine.name
    space = _Space(server, ctl, ns, f"Machines/{machine}", "")
    await _build(space, machine, __version__)
    await space.update()  # the first values before any client can read
    await server.start()
    host, port = parse_endpoint(url) or ("", 0)
    bound = server.bserver.port if server.bserver is not None else port
    space.endpoint = f"opc.tcp://{f'[{host}]' if ':' in host else host}:{bound}"
    return space


async def _build(space: _Space, machine: str, version: str) -> None:
    """The nodes: OPC 40501's names, our namespace, string NodeIds ``Machines/{machine}/...``."""
    ua, server, ns = space.ua, space.server, space.ns
    vt = ua.VariantType
    objects = server.nodes.objects
    folder = await objects.add_folder(ua.NodeId("Machines", ns), ua.QualifiedName("Machines", ns))
    top = await folder.add_object(ua.NodeId(space.root, ns), ua.QualifiedName(machine, ns))
    made: dict[str, Any] = {"": top}

    async def parent(path: str) -> Any:
        head, _, name = path.rpartition("/")
        if path not in made:
            up = await parent(head)
            made[path] = await up.add_object(space.node_id(path), ua.QualifiedName(name, ns))
        return made[path]

    async def variable(path: str, value: Any, kind: Any) -> Any:
        head, _, name = path.rpartition("/")
        up = await parent(head)
        node = await up.add_variable(space.node_id(path), ua.QualifiedName(name, ns), value, varianttype=kind)
        space.nodes[path], space.types[path] = node.nodeid, kind
        return node

    await variable("Identification/Manufacturer", ua.LocalizedText("hobsync"), vt.LocalizedText)
    await variable("Identification/Model", ua.LocalizedText(machine), vt.LocalizedText)
    await variable("Identification/SoftwareRevision", version, vt.String)
    kinds = {str: vt.String, bool: vt.Boolean, int: vt.Int32, float: vt.Double}
    for path, value in _monitoring({"state": "idle"}, []).items():
        if path.endswith("CurrentState"):
            await variable(path, ua.LocalizedText(value), vt.LocalizedText)
        elif path.endswith("AlarmTexts"):
            await variable(path, [], vt.String)
        elif path.endswith("AlarmTimes"):
            await variable(path, [], vt.DateTime)
        else:
            await variable(path, value, kinds[type(value)])
    await variable("HobsyncControl/LastCommandResult", "", vt.String)
    control = await parent("HobsyncControl")
    message = ua.Argument(Name="Message", DataType=ua.NodeId(ua.ObjectIds.String), ValueRank=-1)
    message.Description = ua.LocalizedText("accepted, or the controller's reason for refusing")
    unattended = ua.Argument(Name="Unattended", DataType=ua.NodeId(ua.ObjectIds.Boolean), ValueRank=-1)
    unattended.Description = ua.LocalizedText("confirm the operator prompts as they come (like run --yes)")
    for name, what in METHODS.items():
        handler = _handler(space, name)
        inputs = [unattended] if name == "Start" else []
        node = await control.add_method(
            space.node_id(f"HobsyncControl/{name}"), ua.QualifiedName(name, ns), handler, inputs, [message]
        )
        await node.write_attribute(
            ua.AttributeIds.Description, ua.DataValue(ua.Variant(ua.LocalizedText(what)))
        )


def _handler(space: _Space, name: str) -> Callable[..., Any]:
    async def handler(_parent: Any, *args: Any) -> Any:
        return await space.call(name, *args)

    return handler


def _user_manager(users: dict[str, str]) -> Any:
    from asyncua.crypto.permission_rules import User, UserRole

    class Users:
        """Anonymous: read-only; a user of --opcua-users with the right password: User."""

        def get_user(
            self,
            iserver: Any,
            username: str | None = None,
            password: str | None = None,
            certificate: Any = None,
        ) -> Any:
            # certificate: the secure channel's peer (no X509 user tokens are offered)
            if not username:
                return User(role=UserRole.Anonymous)
            stored = users.get(username)
            if stored is None or password is None or not verify_password(stored, password):
                return None  # the session's activation is refused (BadUserAccessDenied)
            return User(role=UserRole.User, name=username)

    return Users()


def _ruleset() -> Any:
    from asyncua import ua
    from asyncua.crypto.permission_rules import USER_TYPES, SimpleRoleRuleset, UserRole

    class Rules(SimpleRoleRuleset):
        """Users: every session service; anonymous: the same without Call and Write."""

        def __init__(self) -> None:
            user = {ua.NodeId(t) for t in USER_TYPES}
            refused = {
                ua.ObjectIds.CallRequest_Encoding_DefaultBinary,
                ua.ObjectIds.WriteRequest_Encoding_DefaultBinary,
            }
            self._permission_dict = {
                UserRole.User: user,
                UserRole.Anonymous: user - {ua.NodeId(t) for t in refused},
            }

        def check_validity(self, user: Any, action_type_id: Any, body: Any) -> bool:
            return action_type_id in self._permission_dict.get(user.role, set())

    return Rules()


def main(argv: list[str] | None = None) -> int:
    """``python -m hobsync.controller.hosts.opcua hash-password USER``: a line of a users file
    (the password is asked for, or read from stdin when it is not a terminal)."""
    import getpass

    args = argv if argv is not None else sys.argv[1:]
    if len(args) != 2 or args[0] != "hash-password" or not USER_NAME.fullmatch(args[1]):
        print("usage: python -m hobsync.controller.hosts.opcua hash-password USER", file=sys.stderr)
        return 2
    password = getpass.getpass() if sys.stdin.isatty() else sys.stdin.readline().rstrip("\n")
    if not password:
        print("hash-password: error: an empty password", file=sys.stderr)
        return 2
    print(f"{args[1]}:{hash_password(password)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
