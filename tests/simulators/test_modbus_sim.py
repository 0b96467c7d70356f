"""The Modbus drive simulator seen through pymodbus's own client (not our driver)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusIOException

from hobsync.drivers.modbus.regmap import load_register_map
from hobsync.simulators.drive_model import DriveModel
from hobsync.simulators.modbus import GENERIC_MAP, ModbusDriveSimulator, SimulatedDrive

ROOT = Path(__file__).resolve().parents[2]
CONTROL, MODE, VELOCITY, STATUS, ALARM, POSITION = 0x0000, 0x0001, 0x0002, 0x0010, 0x0011, 0x0012


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def sim(clock: Clock) -> Iterator[ModbusDriveSimulator]:
    rmap = load_register_map(GENERIC_MAP)
    drives = [SimulatedDrive(1, rmap, DriveModel()), SimulatedDrive(2, rmap, DriveModel())]
    with ModbusDriveSimulator(drives, tcp=("127.0.0.1", 0), clock=clock) as s:
        yield s


@pytest.fixture
def client(sim: ModbusDriveSimulator) -> Iterator[ModbusTcpClient]:
    c = ModbusTcpClient("127.0.0.1", port=sim.port, timeout=2.0, retries=0)
    assert c.connect()
    yield c
    c.close()


def _words(value: int) -> list[int]:
    raw = value & 0xFFFFFFFF
    return [raw >> 16, raw & 0xFFFF]


def _signed(words: list[int]) -> int:
    raw = words[0] << 16 | words[1]
    return raw - (1 << 32) if raw >= 1 << 31 else raw


def test_enable_and_velocity_through_registers_advance_only_with_the_clock(
    sim: ModbusDriveSimulator, client: ModbusTcpClient, clock: Clock
) -> None:
    assert not client.write_register(MODE, 9, device_id=1).isError()  # csv
    assert not client.write_register(CONTROL, 0x000F, device_id=1).isError()  # enable
    assert not client.write_registers(VELOCITY, _words(-100_000), device_id=1).isError()
    for _ in range(100):
        clock.t += 0.002
        rr = client.read_holding_registers(STATUS, count=6, device_id=1)
    status, alarm = rr.registers[0], rr.registers[1]
    assert status & 0x0004 and not status & 0x0008 and alarm == 0
    assert _signed(rr.registers[4:6]) == pytest.approx(-100_000, rel=0.01)
    pos = _signed(rr.registers[2:4])
    assert pos == sim.drive(1).model.position_counts < 0
    # no clock step, no motion: the wall clock does not move the model
    again = client.read_holding_registers(STATUS, count=6, device_id=1)
    assert _signed(again.registers[2:4]) == pos
    # device 2 shares the server but not the state
    other = client.read_holding_registers(STATUS, count=6, device_id=2)
    assert other.registers[0] == 0 and _signed(other.registers[2:4]) == 0


@pytest.mark.parametrize(
    ("method", "address", "arg", "code"),
    [
        ("write_register", STATUS, 1, 2),  # read-only register
        ("read_holding_registers", 0x0008, 1, 2),  # unmapped gap
        ("read_input_registers", STATUS, 1, 1),  # FC04 is not in the map's function codes
        ("write_register", CONTROL, 0x1234, 3),  # a control value the map does not define
        ("write_register", MODE, 8, 3),  # a mode the map does not define
        ("write_register", VELOCITY + 1, 5, 2),  # half of a 32-bit register
    ],
)
def test_the_simulated_drive_refuses_like_a_real_one(
    client: ModbusTcpClient, method: str, address: int, arg: int, code: int
) -> None:
    if method.startswith("read"):
        rr = getattr(client, method)(address, count=arg, device_id=1)
    else:
        rr = getattr(client, method)(address, arg, device_id=1)
    assert rr.isError() and rr.exception_code == code


def test_more_words_than_the_map_allows_is_illegal_value(tmp_path: Path, clock: Clock) -> None:
    text = GENERIC_MAP.read_text().replace("max_read_words = 16", "max_read_words = 4")
    (tmp_path / "small.toml").write_text(text)
    with ModbusDriveSimulator.single(
        map_path=tmp_path / "small.toml", tcp=("127.0.0.1", 0), clock=clock
    ) as s:
        c = ModbusTcpClient("127.0.0.1", port=s.port, timeout=2.0, retries=0)
        assert c.connect()
        assert not c.read_holding_registers(STATUS, count=4, device_id=1).isError()
        rr = c.read_holding_registers(STATUS, count=6, device_id=1)
        c.close()
    assert rr.isError() and rr.exception_code == 3


def test_unknown_device_id_gets_no_answer(client: ModbusTcpClient) -> None:
    client.comm_params.timeout_connect = 0.3  # silence is expected: do not wait long
    with pytest.raises(ModbusIOException):
        client.read_holding_registers(STATUS, count=1, device_id=5)
    client.comm_params.timeout_connect = 2.0
    assert not client.read_holding_registers(STATUS, count=1, device_id=1).isError()


def test_dropped_write_still_takes_effect(
    sim: ModbusDriveSimulator, client: ModbusTcpClient, clock: Clock
) -> None:
    client.write_register(MODE, 9, device_id=1)
    sim.inject("drop", device_id=1, function_code=6, count=1)
    client.comm_params.timeout_connect = 0.3  # the answer is dropped: do not wait long
    with pytest.raises(ModbusIOException):
        client.write_register(CONTROL, 0x000F, device_id=1)
    client.comm_params.timeout_connect = 2.0
    clock.t += 0.01
    rr = client.read_holding_registers(STATUS, count=1, device_id=1)
    assert rr.registers[0] & 0x0004  # enabled although the answer was lost


def test_exception_injection_counts_down_and_filters(
    sim: ModbusDriveSimulator, client: ModbusTcpClient
) -> None:
    sim.inject("exception", device_id=2, function_code=3, code=6, count=2)
    assert not client.read_holding_registers(STATUS, count=1, device_id=1).isError()  # other device
    codes = [client.read_holding_registers(STATUS, count=1, device_id=2) for _ in range(3)]
    assert [getattr(r, "exception_code", 0) if r.isError() else 0 for r in codes] == [6, 6, 0]
    with pytest.raises(ValueError, match="exception code"):
        sim.inject("exception", code=0x42)
    with pytest.raises(ValueError, match="unknown injection"):
        sim.inject("bus_off")


def test_fault_injection_sets_alarm_and_reset_clears_it(
    sim: ModbusDriveSimulator, client: ModbusTcpClient, clock: Clock
) -> None:
    sim.inject("fault", device_id=1, code=0x3210)
    rr = client.read_holding_registers(STATUS, count=2, device_id=1)
    assert rr.registers == [0x0008, 0x3210]
    assert (
        client.write_register(CONTROL, 0x000F, device_id=1).isError() is False
    )  # refused silently: in fault
    clock.t += 0.01
    assert client.read_holding_registers(STATUS, count=1, device_id=1).registers[0] & 0x0004 == 0
    client.write_register(CONTROL, 0x0080, device_id=1)
    assert client.read_holding_registers(STATUS, count=2, device_id=1).registers == [0, 0]


def test_position_register_wraps_like_int32(sim: ModbusDriveSimulator, client: ModbusTcpClient) -> None:
    sim.drive(1).model.set_position_counts((1 << 31) + 10)  # past INT32 max
    rr = client.read_holding_registers(POSITION, count=2, device_id=1)
    assert _signed(rr.registers) == -(1 << 31) + 10


def test_disconnect_and_restore(sim: ModbusDriveSimulator) -> None:
    sim.inject("disconnect")
    c = ModbusTcpClient("127.0.0.1", port=sim.port, timeout=2.0, retries=0)
    assert not c.connect()
    sim.inject("restore")
    assert c.connect()
    assert not c.read_holding_registers(STATUS, count=1, device_id=1).isError()
    c.close()


def test_simulator_refuses_non_loopback_and_bad_ids() -> None:
    rmap = load_register_map(GENERIC_MAP)
    with pytest.raises(ValueError, match="loopback"):
        ModbusDriveSimulator([SimulatedDrive(1, rmap, DriveModel())], tcp=("0.0.0.0", 0))
    with pytest.raises(ValueError, match="distinct device ids"):
        ModbusDriveSimulator([SimulatedDrive(1, rmap, DriveModel())] * 2, tcp=("127.0.0.1", 0))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_runs_as_its_own_process() -> None:
    port = _free_port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "hobsync.simulators.modbus", "--tcp", f"127.0.0.1:{port}", "--device-id", "4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert f"ready: tcp 127.0.0.1:{port}, devices [4]" in line, (
            proc.stderr.read() if proc.poll() else line
        )
        c = ModbusTcpClient("127.0.0.1", port=port, timeout=1.0, retries=0)
        assert c.connect()
        assert not c.write_register(MODE, 9, device_id=4).isError()
        assert not c.write_register(CONTROL, 0x000F, device_id=4).isError()
        assert not c.write_registers(VELOCITY, _words(50_000), device_id=4).isError()
        seen = 0
        deadline = time.monotonic() + 10.0  # real time in this mode: wait (bounded) for motion
        while seen <= 0 and time.monotonic() < deadline:
            time.sleep(0.01)
            seen = _signed(c.read_holding_registers(POSITION, count=2, device_id=4).registers)
        c.close()
        assert seen > 0
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
