"""The OPC UA server of ``hobsync serve --opcua``: the real service as its own process on
loopback ports, talked to with asyncua's client (a stock client) and httpx.

The address space's BrowseNames (OPC 40501 names in our namespace), values that agree with
``GET /api/status``, a subscription at >= 10 Hz while a job cuts, the methods refused to an
anonymous session and to a wrong password, accepted for a user of ``--opcua-users`` (Start
and Stop change the state; an illegal one answers BadInvalidState with the controller's
reason), bad options (exit 2, no traceback), and SIGINT (exit 0, the port is free again).
"""

from __future__ import annotations

import asyncio
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402

from hobsync.controller import __version__  # noqa: E402
from tests.helpers.runtime import DATA  # noqa: E402
from tests.helpers.service import ROOT, Service, start_service  # noqa: E402

MACHINE = DATA / "test-5axis-sim.toml"
MACHINE_NAME = "test-5axis-sim"
NS_URI = "urn:hobsync:opcua"
OPCUA_LINE = re.compile(r"opcua listening on (opc\.tcp://127\.0\.0\.1:(\d+))")
USER, PASSWORD = "operator", "correct horse battery"
TIMEOUT_STATE_S = 60.0
NOTIFY_WINDOW_S = 2.0


def _job(tmp: Path) -> Path:
    """The spur job with a sixth of its feed: the cut lasts some seconds on the paced clock."""
    (tmp / "jobs").mkdir()
    slow = "[[cuts]]\ndepth_mm = 1.0\nfeed_mm_per_rev = 2.0\nhob_speed_rpm = 900.0\n"
    text = f'[job]\nextends = "{DATA / "spur.toml"}"\nname = "slow spur"\n\n{slow}'
    (tmp / "jobs" / "slow.toml").write_text(text, encoding="utf-8")
    return tmp / "jobs"


def _users(tmp: Path) -> Path:
    out = subprocess.run(
        [sys.executable, "-m", "hobsync.controller.hosts.opcua", "hash-password", USER],
        input=PASSWORD + "\n",
        capture_output=True,
        text=True,
        check=True,
    )
    path = tmp / "users.txt"
    path.write_text("# who may call the methods\n" + out.stdout, encoding="utf-8")
    return path


def _endpoint(svc: Service) -> str:
    for line in svc.output:
        m = OPCUA_LINE.search(line)
        if m:
            return m.group(1)
    raise AssertionError("no opcua line:\n" + "".join(svc.output))


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("opcua")
    records = tmp / "records"
    records.mkdir()
    s = start_service(
        "--machine", str(MACHINE), "--records", str(records), "--jobs", str(_job(tmp)),
        "--opcua", "opc.tcp://127.0.0.1:0", "--opcua-users", str(_users(tmp)),
    )  # fmt: skip
    s.opcua = _endpoint(s)  # type: ignore[attr-defined]
    yield s
    assert s.stop() == 0, "".join(s.output)


@asynccontextmanager
async def _connect(url: str, user: str | None = None, password: str | None = None) -> AsyncIterator[Any]:
    c = Client(url, timeout=10)
    if user is not None:
        c.set_user(user)
        c.set_password(password or "")
    async with c:
        c.ns = await c.get_namespace_index(NS_URI)  # type: ignore[attr-defined]
        yield c


def _node(c: Any, path: str) -> Any:
    return c.get_node(ua.NodeId(f"Machines/{MACHINE_NAME}/{path}", c.ns))


async def _read(c: Any, path: str) -> Any:
    return await _node(c, path).read_value()


async def _call(c: Any, name: str, *args: ua.Variant) -> ua.CallMethodResult:
    """The raw result (status and outputs: a Bad status still carries the reason)."""
    req = ua.CallMethodRequest()
    req.ObjectId = _node(c, "HobsyncControl").nodeid
    req.MethodId = _node(c, f"HobsyncControl/{name}").nodeid
    req.InputArguments = list(args)
    (res,) = await c.uaclient.call([req])
    return res


async def _wait_state(c: Any, states: set[str], timeout_s: float = TIMEOUT_STATE_S) -> str:
    t_end = time.monotonic() + timeout_s
    while True:
        st = await _read(c, "Monitoring/ControllerState")
        if st in states:
            return st
        assert time.monotonic() < t_end, f"state {st}, waited for {states}"
        await asyncio.sleep(0.05)


def test_the_address_space_has_the_40501_names(svc) -> None:
    async def go() -> None:
        async with _connect(svc.opcua) as c:
            path = [f"{c.ns}:Machines", f"{c.ns}:{MACHINE_NAME}"]
            top = await c.nodes.objects.get_child(path)
            for rel in (
                "Identification/Manufacturer", "Identification/SoftwareRevision", "Identification/Model",
                "Monitoring/ControllerState", "Monitoring/Hob/IsRotating", "Monitoring/SyncError_um",
                "Monitoring/PassFraction", "Monitoring/Part", "Monitoring/Parts", "Monitoring/Coupled",
                "Monitoring/Channel1/ChannelState", "Production/ActiveProgram/Name",
                "Production/ActiveProgram/State/CurrentState", "Notification/Messages/AlarmTexts",
                "Notification/Messages/AlarmTimes", "HobsyncControl/Start", "HobsyncControl/Hold",
                "HobsyncControl/Resume", "HobsyncControl/Stop", "HobsyncControl/Reset",
            ):  # fmt: skip
                node = await top.get_child([f"{c.ns}:{p}" for p in rel.split("/")])  # browse by name
                assert node.nodeid == _node(c, rel).nodeid, rel
            manufacturer = await _read(c, "Identification/Manufacturer")
            assert manufacturer.Text == "hobsync"
            assert await _read(c, "Identification/SoftwareRevision") == __version__
            start = _node(c, "HobsyncControl/Start")
            assert await start.read_node_class() == ua.NodeClass.Method

    asyncio.run(go())


def test_values_agree_with_the_http_status(svc) -> None:
    async def go() -> None:
        async with _connect(svc.opcua) as c:
            st = svc.status()
            await asyncio.sleep(0.2)  # one update period and more
            assert await _read(c, "Monitoring/ControllerState") == st["state"] == "idle"
            state = await _read(c, "Production/ActiveProgram/State/CurrentState")
            assert state.Text == "Initializing"  # no job ran yet
            assert await _read(c, "Production/ActiveProgram/Name") == ""
            assert await _read(c, "Monitoring/Parts") == st["parts"] == 0
            assert svc.post("/api/job", {"job": "slow"}).status_code == 200
            st = svc.wait(lambda s: s["job"] == "slow spur", timeout_s=10.0)
            await asyncio.sleep(0.2)
            assert await _read(c, "Production/ActiveProgram/Name") == st["job"]
            assert await _read(c, "Monitoring/ControllerState") == st["state"]
            assert await _read(c, "Monitoring/Parts") == st["parts"] == 1
            assert await _read(c, "Monitoring/Coupled") is st["coupled"] is False
            assert await _read(c, "Monitoring/Hob/IsRotating") is False
            assert await _read(c, "Monitoring/Channel1/FeedOverride") == 100.0 * st["overrides"]["feed"]
            times = await _read(c, "Notification/Messages/AlarmTimes")
            assert await _read(c, "Notification/Messages/AlarmTexts") == [] and times in ([], None)

    asyncio.run(go())


def test_anonymous_and_wrong_password_may_not_call(svc) -> None:
    async def go() -> None:
        async with _connect(svc.opcua) as c:
            ctl = _node(c, "HobsyncControl")
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                await ctl.call_method(f"{c.ns}:Start", ua.Variant(True, ua.VariantType.Boolean))
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                await ctl.call_method(f"{c.ns}:Reset")
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):  # variables are read-only
                await _node(c, "Monitoring/ControllerState").write_value("running")
        with pytest.raises(ua.uaerrors.BadUserAccessDenied):
            async with _connect(svc.opcua, USER, "wrong"):
                pass

    asyncio.run(go())
    assert svc.status()["state"] in ("idle", "ready")  # nothing started


def test_an_illegal_command_answers_bad_invalid_state_with_the_reason(svc) -> None:
    async def go() -> None:
        async with _connect(svc.opcua, USER, PASSWORD) as c:
            state = await _read(c, "Monitoring/ControllerState")
            res = await _call(c, "Hold")
            assert res.StatusCode.value == ua.StatusCodes.BadInvalidState
            (reason,) = [v.Value for v in res.OutputArguments]
            assert reason.startswith(f"hold refused in state {state}") and "legal only in running" in reason
            assert await _read(c, "HobsyncControl/LastCommandResult") == reason
            with pytest.raises(ua.uaerrors.BadInvalidState):  # the stock call raises the status
                await _node(c, "HobsyncControl").call_method(f"{c.ns}:Resume")
            assert (await _call(c, "Start")).StatusCode.value == ua.StatusCodes.BadArgumentsMissing
            no = ua.Variant("no", ua.VariantType.String)
            assert (await _call(c, "Start", no)).StatusCode.value == ua.StatusCodes.BadTypeMismatch
            assert (await _call(c, "Stop", no)).StatusCode.value == ua.StatusCodes.BadTooManyArguments
            assert await _read(c, "Monitoring/ControllerState") == state  # nothing happened

    asyncio.run(go())


def test_start_and_stop_through_opcua_with_a_prompt(svc) -> None:
    """Start (not unattended) waits at the first prompt; Stop ends it: ready again."""
    assert svc.post("/api/job", {"job": "slow"}).status_code == 200
    svc.wait(lambda s: s["state"] in ("idle", "ready") and s["job"] == "slow spur", timeout_s=10.0)

    async def go() -> None:
        async with _connect(svc.opcua, USER, PASSWORD) as c:
            res = await _call(c, "Start", ua.Variant(False, ua.VariantType.Boolean))
            assert res.StatusCode.is_good(), res
            assert res.OutputArguments[0].Value.startswith("Start: accepted (record ")
            assert await _wait_state(c, {"awaiting"}) == "awaiting"
            assert svc.status()["prompt"] is not None
            state = await _read(c, "Production/ActiveProgram/State/CurrentState")
            assert state.Text == "Interrupted"
            assert (await _call(c, "Stop")).StatusCode.is_good()
            await _wait_state(c, {"ready"})
            await asyncio.sleep(0.2)
            state = await _read(c, "Production/ActiveProgram/State/CurrentState")
            assert state.Text == "Aborted"  # stopped: the program did not end

    asyncio.run(go())
    assert svc.status()["state"] == "ready"


def test_subscription_at_10_hz_while_a_job_cuts(svc) -> None:
    """Start unattended through OPC UA; while it cuts, PassFraction's data changes are counted
    over NOTIFY_WINDOW_S (the server updates at 20 Hz); then Stop through OPC UA."""
    svc.wait(lambda s: s["state"] in ("idle", "ready"), timeout_s=30.0)
    assert svc.post("/api/job", {"job": "slow"}).status_code == 200

    class Counter:
        def __init__(self) -> None:
            self.times: list[float] = []
            self.values: list[float] = []

        def datachange_notification(self, node: Any, val: Any, data: Any) -> None:
            self.times.append(time.monotonic())
            self.values.append(val)

    async def go() -> tuple[float, list[float]]:
        async with _connect(svc.opcua, USER, PASSWORD) as c:
            assert (await _call(c, "Start", ua.Variant(True, ua.VariantType.Boolean))).StatusCode.is_good()
            t_end = time.monotonic() + TIMEOUT_STATE_S
            while not (
                await _read(c, "Monitoring/Coupled") and await _read(c, "Monitoring/PassFraction") > 0
            ):
                assert time.monotonic() < t_end, svc.status()
                await asyncio.sleep(0.02)
            assert await _read(c, "Monitoring/Hob/IsRotating") is True
            http = svc.status()
            assert http["state"] == "running" and http["coupled"] is True
            counter = Counter()
            sub = await c.create_subscription(20, counter)
            await sub.subscribe_data_change(_node(c, "Monitoring/PassFraction"))
            await asyncio.sleep(NOTIFY_WINDOW_S)
            running = await _read(c, "Monitoring/ControllerState")
            await sub.delete()
            assert running == "running", "the cut ended inside the window: make the job slower"
            assert (await _call(c, "Stop")).StatusCode.is_good()
            await _wait_state(c, {"ready", "stopping"})
            ts = counter.times[1:]  # the first one is the initial value
            return (len(ts) - 1) / (ts[-1] - ts[0]), counter.values

    rate_hz, values = asyncio.run(go())
    assert rate_hz >= 10.0, rate_hz
    assert values == sorted(values) and values[-1] > values[1]  # the pass goes on
    svc.wait(lambda s: s["state"] == "ready", timeout_s=30.0)


def test_sigint_exits_0_and_frees_the_port(tmp_path: Path) -> None:
    """Without --opcua-users: anonymous only; SIGINT stops both servers, exit 0."""
    s = start_service(
        "--machine", str(MACHINE), "--records", str(tmp_path), "--opcua", "opc.tcp://127.0.0.1:0"
    )
    try:
        url = _endpoint(s)
        assert "anonymous, read-only" in "".join(s.output)

        async def go() -> str:
            async with _connect(url) as c:
                return await _read(c, "Monitoring/ControllerState")

        assert asyncio.run(go()) == "idle"
    finally:
        s.proc.send_signal(signal.SIGINT)
        code = s.proc.wait(timeout=60)
    assert code == 0, "".join(s.output)
    assert "Traceback" not in "".join(s.output)
    port = int(url.rsplit(":", 1)[1])
    with pytest.raises(ConnectionRefusedError), socket.create_connection(("127.0.0.1", port), timeout=5):
        pass  # nobody listens there any more
    # a server may listen there again; SO_REUSEADDR (asyncua sets it too) passes the closed
    # connections' TIME_WAIT, which a server that closed its sessions itself keeps a while
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind(("127.0.0.1", port))
        probe.listen()


def _serve(*args: str, pre: str = "") -> subprocess.CompletedProcess[str]:
    code = f"import sys; {pre}from hobsync.controller.cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", code, "serve", "--listen", "127.0.0.1:0", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    ("args", "pre", "said"),
    [
        (["--opcua", "http://127.0.0.1:4840"], "", "--opcua: must be opc.tcp://HOST:PORT"),
        (["--opcua", "opc.tcp://127.0.0.1"], "", "--opcua: must be opc.tcp://HOST:PORT"),
        (["--opcua", "opc.tcp://0.0.0.0:4840"], "", "--opcua-users: listening on 0.0.0.0 (not a loopback"),
        (["--opcua", "opc.tcp://127.0.0.1:0", "--opcua-users", "/no/such"], "", "the file does not exist"),
        (["--opcua-users", "/no/such"], "", "--opcua-users: needs --opcua"),
        (["--opcua", "opc.tcp://127.0.0.1:0"], "sys.modules['asyncua'] = None; ", "install hobsync[opcua]"),
    ],
)
def test_bad_options_exit_2_before_anything_opens(args: list[str], pre: str, said: str) -> None:
    r = _serve(*args, pre=pre)
    assert r.returncode == 2, r.stdout + r.stderr
    assert said in r.stderr and "Traceback" not in r.stderr
    assert "listening" not in r.stdout


def test_bad_users_file_and_busy_port_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "users.txt"
    bad.write_text("operator:plain-password\n", encoding="utf-8")
    r = _serve("--opcua", "opc.tcp://127.0.0.1:0", "--opcua-users", str(bad))
    assert r.returncode == 2 and f"{bad}: line 1: must be user:scrypt$" in r.stderr, r.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = _serve("--opcua", f"opc.tcp://127.0.0.1:{port}")
    assert r.returncode == 2 and f"--opcua: cannot listen on 127.0.0.1:{port}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_an_alarm_reaches_notification_messages(tmp_path: Path) -> None:
    """In-process (``hobsync serve`` has no --fault): the server on a controller whose job
    faults a drive mid-cut; the alarm's text and time come in Notification/Messages."""
    from hobsync.controller.config.profiles import load_job
    from hobsync.controller.control.controller import MachineController
    from hobsync.controller.hosts.opcua import ALARMS_SHOWN, OpcUaServer
    from hobsync.controller.runtime.engine import PacedSimClock
    from hobsync.controller.runtime.faults import parse_faults
    from hobsync.controller.runtime.runner import RunOptions

    job = load_job(DATA / "spur.toml")
    ctl = MachineController(job.machine, PacedSimClock(), record_dir=tmp_path)
    host, lines = OpcUaServer("opc.tcp://127.0.0.1:0"), []
    assert host.check() == []
    ctl.open()
    ctl.start_thread()
    try:
        host.start(ctl, lines.append)
        url = OPCUA_LINE.search(lines[0]).group(1)  # type: ignore[union-attr]
        faults = parse_faults(["drive-fault:node=1,code=0x8611@cut:0.3"])
        assert ctl.load(job, RunOptions(unattended=True, faults=faults)) == []
        t_end = time.monotonic() + TIMEOUT_STATE_S
        while ctl.status().get("job") is None:  # loaded at the next cycle
            assert time.monotonic() < t_end
            time.sleep(0.01)
        ctl.start(unattended=True)
        t0 = time.time()

        async def go() -> tuple[list[str], list[Any], str]:
            async with _connect(url) as c:
                await _wait_state(c, {"fault"})
                await asyncio.sleep(0.2)
                texts = await _read(c, "Notification/Messages/AlarmTexts")
                times = await _read(c, "Notification/Messages/AlarmTimes")
                program = await _read(c, "Production/ActiveProgram/State/CurrentState")
                return texts, times, program.Text

        texts, times, program = asyncio.run(go())
    finally:
        host.stop()
        ctl.shutdown(30.0)
    alarms = [e for e in ctl.events_since(0) if e["kind"] == "alarm"]
    assert texts and texts == [e["message"] for e in reversed(alarms)][:ALARMS_SHOWN]  # newest first
    assert len(times) == len(texts) and all(t0 - 1 <= t.timestamp() <= time.time() for t in times)
    assert program == "Aborted"


def test_the_serve_options_do_not_import_asyncua() -> None:
    code = (
        "import sys; from hobsync.controller.cli import build_parser; "
        "a = build_parser().parse_args(['serve', '--opcua', 'opc.tcp://127.0.0.1:0']); "
        "print(a.opcua, 'asyncua' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.stdout.split() == ["opc.tcp://127.0.0.1:0", "False"], r.stdout + r.stderr
