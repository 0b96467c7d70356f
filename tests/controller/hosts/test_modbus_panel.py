"""``hobsync serve --modbus``: the real service as its own process on loopback ports (HTTP
and Modbus TCP, both port 0, announced), talked to with pymodbus's stock
``ModbusTcpClient`` and, for the fuzz, a raw socket.  The machine is the runtime tests'
simulated 5-axis machine on the paced simulated clock; the job a short spur job.

Every register against GET /api/status; both word orders (the classic 2.3e-41 of a float
read in the wrong order); the command handshake through a whole cycle (load by index,
start, prompts confirmed, hold, resume, stop) and a refused command's acknowledgement;
exceptions 01, 02 and 03 with nothing changed; malformed frames the server survives; bad
options exit 2; the CSV export against the server's registers.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import random
import re
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymodbus.client import ModbusTcpClient

from hobsync.controller.hosts import panel_map as pm
from tests.helpers.runtime import DATA
from tests.helpers.service import ROOT, Service, start_service

MACHINE = DATA / "test-5axis-sim.toml"
MODBUS_LINE = re.compile(r"modbus listening on 127\.0\.0\.1:(\d+)")
TIMEOUT_S = 60.0
F32 = ModbusTcpClient.DATATYPE.FLOAT32
U32 = ModbusTcpClient.DATATYPE.UINT32


def _modbus_port(svc: Service) -> int:
    for line in svc.output:
        m = MODBUS_LINE.search(line)
        if m:
            return int(m.group(1))
    raise AssertionError("no modbus line:\n" + "".join(svc.output))


def _start(tmp: Path, *extra: str) -> tuple[Service, ModbusTcpClient]:
    jobs = tmp / "jobs"
    jobs.mkdir(exist_ok=True)
    (jobs / "panel-spur.toml").write_text(f'[job]\nextends = "{DATA / "spur.toml"}"\n', encoding="utf-8")
    records = tmp / "records"
    records.mkdir(exist_ok=True)
    svc = start_service(
        "--machine", str(MACHINE), "--records", str(records), "--jobs", str(jobs), "--modbus", "127.0.0.1:0",
        *extra,
    )  # fmt: skip
    client = ModbusTcpClient("127.0.0.1", port=_modbus_port(svc), timeout=5)
    assert client.connect()
    return svc, client


@pytest.fixture(scope="module")
def panel(tmp_path_factory: pytest.TempPathFactory):
    svc, client = _start(tmp_path_factory.mktemp("panel"))
    yield svc, client
    client.close()
    assert svc.stop() == 0, "".join(svc.output)


@pytest.fixture(scope="module")
def cdab(tmp_path_factory: pytest.TempPathFactory):
    svc, client = _start(tmp_path_factory.mktemp("cdab"), "--modbus-word-order", "CDAB", "--modbus-read-only")
    yield svc, client
    client.close()
    assert svc.stop() == 0, "".join(svc.output)


def _inputs(client: ModbusTcpClient, base: int | None = None) -> list[int]:
    r = (
        client.read_input_registers(0, count=pm.INPUT_WORDS)
        if base is None
        else client.read_holding_registers(base, count=pm.INPUT_WORDS)
    )
    assert not r.isError(), r
    return list(r.registers)


def _values(words: list[int], order: str = "ABCD") -> dict[str, Any]:
    return {r.name: pm.decode(r, words[r.address : r.end], order) for r in pm.INPUT}


def _ack(client: ModbusTcpClient) -> dict[str, Any]:
    r = client.read_holding_registers(0, count=pm.ACK_END)
    assert not r.isError(), r
    words = r.registers
    reason = pm.by_name(pm.HOLDING, "ack_reason")
    return {
        "command_reg": words[0],
        "result": words[6],
        "seq": words[7],
        "command": words[8],
        "reason": pm.decode(reason, words[reason.address : reason.end]),
    }


def _command(client: ModbusTcpClient, code: int, job_index: int | None = None) -> dict[str, Any]:
    """The handshake: the sequence before, the write, the acknowledgement after it."""
    seq = _ack(client)["seq"]
    if job_index is None:
        w = client.write_register(0, code)
        assert not w.isError() and w.registers == [code], w  # the answer echoes the write
    else:
        w = client.write_registers(0, [code, job_index])
        assert not w.isError(), w
    ack = _ack(client)
    assert ack["seq"] == (seq + 1) & 0xFFFF and ack["command"] == code, ack
    assert ack["command_reg"] == 0, "holding 0 is cleared once the command is handled"
    return ack


def _wait_state(client: ModbusTcpClient, names: set[str], timeout_s: float = TIMEOUT_S) -> dict[str, Any]:
    codes = {pm.STATE_CODES[s] for s in pm.STATE_CODES if s.value in names}
    t_end = time.monotonic() + timeout_s
    while True:
        v = _values(_inputs(client))
        if v["state"] in codes:
            return v
        if time.monotonic() > t_end:
            raise AssertionError(f"state code {v['state']} is not one of {names}: {v}")
        time.sleep(0.02)


def _job_index(svc: Service, name: str) -> int:
    jobs = svc.get("/api/jobs").json()["jobs"]
    return 1 + [j["name"] for j in jobs].index(name)


def _assert_agrees(v: dict[str, Any], st: dict[str, Any], jobs: int, *, moving: bool = False) -> None:
    """The registers agree with the API's snapshot taken just after them: exactly while
    nothing moves; ``moving``: within what a cut changes in the registers' age (at most
    one refresh, 50 ms, plus the read)."""
    tol = {"progress": 0.3, "sync_error_um": 5.0, "time_left_s": 1.0} if moving else {}
    assert v["state"] == pm.STATE_CODES[next(s for s in pm.STATE_CODES if s.value == st["state"])]
    assert (v["alarm"] > 0) == bool(st["alarms"])
    assert v["progress"] == pytest.approx(st["pass_fraction"], abs=tol.get("progress", 1e-6))
    assert v["sync_error_um"] == pytest.approx(st["sync_error_um"], abs=tol.get("sync_error_um", 1e-3))
    assert (v["part"], v["parts"], v["cut"]) == (st["part"], st["parts"], st["cut"])
    assert v["prompt"] == (int(st["prompt"]["id"][1:]) if st["prompt"] else 0)
    assert v["job"] == (st["job"] or "")[:32]
    assert v["feed_override"] == pytest.approx(st["overrides"]["feed"], abs=1e-6)
    assert v["hob_override"] == pytest.approx(st["overrides"]["hob"], abs=1e-6)
    assert v["job_count"] == jobs
    assert v["flags"] == int(st["referenced"]) | 2 * int(st["coupled"])
    assert v["time_left_s"] == pytest.approx(st["time_left_s"], abs=tol.get("time_left_s", 0.1))


def test_every_register_agrees_with_the_api_and_the_mirror(panel) -> None:
    svc, client = panel
    jobs = len(svc.get("/api/jobs").json()["jobs"])
    v = _values(_inputs(client))
    _assert_agrees(v, svc.status(), jobs)
    assert v["state"] == pm.STATE_CODES[pm.State.IDLE] == 1 and v["job"] == "" and v["cut"] == -1
    assert v["feed_override"] == 1.0 and v["job_count"] == jobs > 1
    # the mirror at 100+ has the same words (the heartbeat may have moved between the reads)
    a, m = _inputs(client), _inputs(client, base=pm.MIRROR_BASE)
    hb = pm.by_name(pm.INPUT, "heartbeat")
    assert a[: hb.address] == m[: hb.address] and a[hb.end :] == m[hb.end :]
    # the heartbeat counts up, about 20 per second (the refresh every 50 ms finds new snapshots)
    h0 = v["heartbeat"]
    time.sleep(0.5)
    h1 = _values(_inputs(client))["heartbeat"]
    assert 3 <= h1 - h0 <= 30, (h0, h1)
    # the overrides read back in holding 2..5 as the ones in force
    r = client.read_holding_registers(2, count=4)
    assert client.convert_from_registers(r.registers[:2], F32) == 1.0
    # unmapped addresses: 02
    for read in (lambda: client.read_holding_registers(50, count=1), lambda: client.read_input_registers(36)):
        e = read()
        assert e.isError() and e.exception_code == 2, e


def test_a_float_read_in_the_wrong_word_order(panel, cdab) -> None:
    """ABCD and CDAB servers show feed override 1.0 (0x3F800000) with the words swapped; the
    stock client's decoding agrees with each when told the order, and reading CDAB as
    ABCD gives the classic tiny number."""
    (_, abcd_client), (cdab_svc, cdab_client) = panel, cdab
    feed = pm.by_name(pm.INPUT, "feed_override")
    w_abcd = _inputs(abcd_client)[feed.address : feed.end]
    w_cdab = _inputs(cdab_client)[feed.address : feed.end]
    assert w_abcd == [0x3F80, 0] and w_cdab == [0, 0x3F80]
    assert cdab_client.convert_from_registers(w_cdab, F32, word_order="little") == 1.0
    wrong = cdab_client.convert_from_registers(w_cdab, F32, word_order="big")
    assert wrong == pytest.approx(2.2776e-41, rel=1e-3)  # 0x00003F80: a denormal, not 1.0
    # the u32 heartbeat and the f32 time left follow the order too
    v = _values(_inputs(cdab_client), "CDAB")
    hb = pm.by_name(pm.INPUT, "heartbeat")
    words = _inputs(cdab_client)[hb.address : hb.end]
    assert cdab_client.convert_from_registers(words, U32, word_order="little") >= v["heartbeat"] > 0
    _assert_agrees(v, cdab_svc.status(), len(cdab_svc.get("/api/jobs").json()["jobs"]))


def test_read_only_refuses_every_write_with_01(cdab) -> None:
    svc, client = cdab
    for write in (
        lambda: client.write_register(0, 1),
        lambda: client.write_registers(0, [7, 1]),
        lambda: client.write_registers(2, client.convert_to_registers(0.5, F32, word_order="little")),
    ):
        e = write()
        assert e.isError() and e.exception_code == 1, e
    e = client.read_coils(0, count=1)
    assert e.isError() and e.exception_code == 1, e
    assert _ack(client)["seq"] == 0 and svc.status()["job"] is None  # nothing happened


def test_exceptions_02_and_03_change_nothing(panel) -> None:
    svc, client = panel
    before = _ack(client)
    cases = [
        (2, lambda: client.write_register(pm.MIRROR_BASE, 1)),  # the read-only mirror
        (2, lambda: client.write_register(6, 1)),  # the acknowledgement
        (2, lambda: client.write_registers(5, [0, 0])),  # hob override's low word + ack_result
        (2, lambda: client.write_register(2, 0x3F80)),  # half of a float
        (2, lambda: client.write_register(60, 1)),  # unmapped
        (3, lambda: client.write_register(0, 42)),  # no such command
        (3, lambda: client.write_register(1, 999)),  # no such job
        (3, lambda: client.write_registers(2, client.convert_to_registers(5.0, F32))),  # feed > 1.5
        (3, lambda: client.write_registers(4, client.convert_to_registers(0.1, F32))),  # hob < 0.5
        (3, lambda: client.write_registers(2, client.convert_to_registers(math.nan, F32))),
        (3, lambda: client.write_registers(0, [1, 999])),  # a good command with a bad job: neither
    ]
    for code, write in cases:
        e = write()
        assert e.isError() and e.exception_code == code, (code, e)
    after = _ack(client)
    assert after == before, "an exception must not be acknowledged"
    st = svc.status()
    assert st["state"] == "idle" and st["overrides"] == {"feed": 1.0, "hob": 1.0}


def test_refused_command_ack_carries_the_controllers_reason(panel) -> None:
    svc, client = panel
    ack = _command(client, 5)  # reset in idle
    assert ack["result"] == pm.ACK_REFUSED and ack["reason"] == "legal only in estop, fault", ack
    r = svc.post("/api/reset")
    assert r.status_code == 409 and r.json()["error"].endswith(ack["reason"])
    ack = _command(client, 2)  # hold without a job
    assert ack["result"] == pm.ACK_REFUSED and ack["reason"].startswith("load a job first"), ack
    assert r.status_code == 409 and svc.post("/api/cycle/hold").json()["error"].endswith(ack["reason"])
    ack = _command(client, 7, job_index=0)  # load: no job selected
    assert ack["result"] == pm.ACK_BAD_VALUE and "job_index 0" in ack["reason"], ack
    assert svc.status()["state"] == "idle"


def test_the_handshake_through_a_cycle(panel) -> None:
    """Load by index, start (homing, then the prompts confirmed with command 6), hold,
    resume, stop; each acknowledged, each seen in the state code."""
    svc, client = panel
    ack = _command(client, 7, job_index=_job_index(svc, "panel-spur"))
    assert ack["result"] == pm.ACK_ACCEPTED and ack["reason"] == "", ack
    t_end = time.monotonic() + TIMEOUT_S
    while _values(_inputs(client))["job"] != "test spur":
        assert time.monotonic() < t_end
        time.sleep(0.02)
    assert client.read_holding_registers(1, count=1).registers == [_job_index(svc, "panel-spur")]
    assert _command(client, 1)["result"] == pm.ACK_ACCEPTED
    confirmed = []
    t_end = time.monotonic() + TIMEOUT_S
    while True:
        v = _wait_state(client, {"awaiting", "running"})
        if v["state"] == pm.STATE_CODES[pm.State.RUNNING]:
            break
        if v["prompt"] not in confirmed:
            assert svc.status()["prompt"]["id"] == f"p{v['prompt']}"
            assert _command(client, 6)["result"] == pm.ACK_ACCEPTED
            confirmed.append(v["prompt"])
        assert time.monotonic() < t_end
        time.sleep(0.05)
    assert len(confirmed) == 2 and 0 not in confirmed  # tool change and swivel on this machine
    # while it runs: the registers follow the snapshot
    v, st = _values(_inputs(client)), svc.status()
    _assert_agrees(v, st, len(svc.get("/api/jobs").json()["jobs"]), moving=True)
    assert (v["job"], v["part"], v["parts"]) == ("test spur", 1, 1) and v["flags"] & pm.FLAG_REFERENCED
    # hold, resume
    assert _command(client, 2)["result"] == pm.ACK_ACCEPTED
    _wait_state(client, {"hold"})
    assert svc.status()["state"] == "hold"
    ack = _command(client, 2)  # a second hold is refused, nothing moves
    assert ack["result"] == pm.ACK_REFUSED and "legal only in running" in ack["reason"]
    assert _command(client, 3)["result"] == pm.ACK_ACCEPTED
    _wait_state(client, {"running"})
    # an override through the registers, acknowledged as 10 and read back as in force
    seq = _ack(client)["seq"]
    assert not client.write_registers(2, client.convert_to_registers(0.8, F32)).isError()
    ack = _ack(client)
    assert ack["seq"] == (seq + 1) & 0xFFFF
    assert (ack["command"], ack["result"]) == (pm.ACK_OVERRIDE, pm.ACK_ACCEPTED)
    t_end = time.monotonic() + 5.0
    while svc.status()["overrides"]["feed"] != pytest.approx(0.8):
        assert time.monotonic() < t_end
        time.sleep(0.02)
    time.sleep(2 * 0.05)  # the next refresh of the registers
    assert _values(_inputs(client))["feed_override"] == pytest.approx(0.8, abs=1e-6)
    # stop: stopping, then ready
    assert _command(client, 4)["result"] == pm.ACK_ACCEPTED
    v = _wait_state(client, {"ready"})
    st = svc.status()
    assert st["state"] == "ready" and st["last_result"]["completed"] is False
    assert v["alarm"] == pm.ALARM_CODES["operator"]  # the operator stop is the newest alarm
    _assert_agrees(_values(_inputs(client)), svc.status(), len(svc.get("/api/jobs").json()["jobs"]))


def _frames(rng: random.Random) -> list[bytes]:
    """Malformed Modbus TCP frames: bad lengths, bad function codes, truncated headers,
    another protocol id, garbage."""

    def mbap(tid: int, length: int, unit: int = 1, proto: int = 0) -> bytes:
        return struct.pack(">HHHB", tid, proto, length, unit)

    out = [
        b"",
        b"\x00",
        b"\x00\x01\x00",
        b"\x00\x01\x00\x00\x00",  # truncated MBAP
        mbap(1, 0),
        mbap(2, 1),
        mbap(3, 2) + b"\x03",  # lengths that leave no PDU
        mbap(4, 6) + b"\x03\x00\x00",  # says 6, carries 4
        mbap(5, 300) + b"\x03\x00\x00\x00\x01",  # says 300
        mbap(6, 0xFFFF) + bytes(40),
        mbap(7, 6, proto=5) + b"\x03\x00\x00\x00\x01",  # not Modbus
        mbap(8, 6) + b"\x03\x00\x00\x00\x00",  # count 0
        mbap(9, 6) + b"\x03\x00\x00\x00\x7e",  # count 126 > 125
        mbap(10, 6) + b"\x04\xff\xff\x00\x7d",  # past the end
        mbap(11, 7) + b"\x10\x00\x00\x00\x02\x04\x00",  # FC16, byte count 4, data 1
        mbap(12, 9) + b"\x10\x00\x00\x00\x7c\xf8\x00\x01",  # FC16, count 124
    ]
    for fc in (0, 7, 8, 11, 17, 20, 43, 0x41, 0x7F, 0x80, 0x83, 0xFF):
        out.append(mbap(100 + fc, 6) + bytes([fc]) + b"\x00\x00\x00\x01")
    for _ in range(60):
        body = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 20)))
        out.append(mbap(rng.randrange(65536), rng.randrange(0, 40), rng.randrange(256)) + body)
        out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30))))
    return out


def test_malformed_frames_are_survived(panel) -> None:
    svc, client = panel
    port = _modbus_port(svc)
    frames = _frames(random.Random(12))
    answers: dict[bytes, bytes] = {}
    for k, frame in enumerate(frames):
        with socket.create_connection(("127.0.0.1", port), timeout=2.0) as s:
            s.settimeout(0.05)
            s.sendall(frame)
            if k % 3 == 0:  # sometimes a good request behind the bad one on the same connection
                s.sendall(struct.pack(">HHHBBHH", 0xBEEF, 0, 6, 1, 4, 0, 1))
            with contextlib.suppress(TimeoutError, ConnectionResetError):
                answers[frame] = s.recv(1024)
    unknown_fc = struct.pack(">HHHB", 100 + 0x41, 0, 6, 1) + b"\x41\x00\x00\x00\x01"
    assert answers[unknown_fc][7] & 0x80 and answers[unknown_fc][8] == 1  # exception 01
    assert svc.proc.poll() is None, "".join(svc.output)
    # a good read afterwards, on a fresh raw connection and through the stock client
    with socket.create_connection(("127.0.0.1", port), timeout=2.0) as s:
        s.sendall(struct.pack(">HHHBBHH", 0x1234, 0, 6, 1, 4, 0, 1))
        answer = s.recv(1024)
    tid, proto, length, unit, fc, nbytes, word = struct.unpack(">HHHBBBH", answer)
    assert (tid, proto, length, unit, fc, nbytes) == (0x1234, 0, 5, 1, 4, 2)
    assert word == pm.STATE_CODES[pm.State(svc.status()["state"])]
    assert not client.read_input_registers(0, count=pm.INPUT_WORDS).isError()
    assert len(frames) > 100


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--modbus", "0.0.0.0:5020"], "--modbus: listening on 0.0.0.0 (not a loopback address) needs "
         "--modbus-allow-remote"),
        (["--modbus", "127.0.0.1"], "--modbus: must be HOST:PORT"),
        (["--modbus", "127.0.0.1:70000"], "--modbus: must be HOST:PORT"),
        (["--modbus-read-only"], "--modbus-read-only: needs --modbus HOST:PORT"),
    ],
)  # fmt: skip
def test_bad_options_exit_2(tmp_path: Path, args: list[str], says: str) -> None:
    cmd = [sys.executable, "-m", "hobsync.controller", "serve", "--listen", "127.0.0.1:0", *args]
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert says in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert "listening" not in p.stdout and not list(tmp_path.iterdir())  # nothing opened or written


def test_a_port_in_use_exits_2(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        cmd = [sys.executable, "-m", "hobsync.controller", "serve", "--listen", "127.0.0.1:0"]
        p = subprocess.run(
            [*cmd, "--modbus", f"127.0.0.1:{port}"], cwd=tmp_path, capture_output=True, text=True, timeout=60
        )
    assert p.returncode == 2 and f"--modbus: cannot listen on 127.0.0.1:{port}" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and "listening" not in p.stdout


def test_bad_word_order_exits_2() -> None:
    cmd = [sys.executable, "-m", "hobsync.controller", "serve", "--modbus", "127.0.0.1:0"]
    p = subprocess.run([*cmd, "--modbus-word-order", "BADC"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--modbus-word-order: invalid choice: 'BADC'" in p.stderr, p.stderr


def test_the_csv_export_matches_the_server(panel) -> None:
    """``hobsync panel-map --csv``: every value the server has, at its address, of its width."""
    _, client = panel
    cmd = [sys.executable, "-m", "hobsync.controller", "panel-map", "--csv", "--word-order", "CDAB"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(io.StringIO(p.stdout)))
    assert [r["name"] for r in rows[:3]] == ["state", "alarm", "progress"]
    assert len(rows) == len(pm.INPUT) + len(pm.HOLDING)
    for r in rows:
        address, words = int(r["address"]), int(r["words"])
        assert int(r["modicon5"]) == (30001 if r["table"] == "input" else 40001) + address
        assert r["word_order"] == ("CDAB" if words == 2 else "")
        read = client.read_input_registers if r["table"] == "input" else client.read_holding_registers
        answer = read(address, count=words)
        assert not answer.isError() and len(answer.registers) == words, r
