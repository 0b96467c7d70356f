"""Modbus driver against the Modbus drive simulator over TCP on loopback.

Every fault injection has a test of the driver's reaction.  The simulator runs on a
simulated clock (pair_modbus.SimClock) stepped once per cycle: results are per cycle,
never timed."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymodbus.client import ModbusTcpClient

from hobsync.controller.errors import (
    BusError,
    DriveConfigError,
    DriveError,
    DriveFault,
    DriveTimeout,
    ProfileError,
)
from hobsync.drivers import registry
from hobsync.drivers.base import DriveSpec, EventKind, Lifecycle, Mode, Setpoint
from hobsync.drivers.modbus import ModbusPlugin
from hobsync.drivers.modbus.bus import ModbusBus
from hobsync.drivers.modbus.busspec import parse_bus_spec
from tests.helpers.pair_modbus import DELTA, GENERIC, Cycler, ModbusPair, modbus_pair

FC03, FC06, FC16 = 3, 6, 16
V = 200_000  #: counts/s: a fifth of a revolution per second on the 2**20 encoder


def _variant(tmp_path: Path, src: Path, name: str, replacements: list[tuple[str, str]]) -> Path:
    text = src.read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    out = tmp_path / name
    out.write_text(text)
    return out


def _requests(pair, fc: int, address: int | None = None) -> int:  # type: ignore[no-untyped-def]
    return sum(1 for f, a, _ in pair.sim.drive(1).requests if f == fc and (address is None or a == address))


@pytest.fixture
def pair():  # type: ignore[no-untyped-def]
    with modbus_pair("tcp") as p:
        yield p


def _raw(pair, address: int, count: int) -> list[int]:  # type: ignore[no-untyped-def]
    """Registers as an independent client reads them (not our driver)."""
    client = ModbusTcpClient("127.0.0.1", port=pair.sim.port, timeout=1.0)
    assert client.connect()
    try:
        pair.bus.wait_idle(5.0)
        rr = client.read_holding_registers(address, count=count, device_id=1)
        assert not rr.isError(), rr
        return list(rr.registers)
    finally:
        client.close()


# -- round trip and streaming ---------------------------------------------------------
def test_streaming_velocity_reads_back_the_models_position_every_cycle(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    pair.sim.model.set_position_counts(-5_000)
    c.configure()
    first = pair.drive.read()
    assert first.position_counts == -5_000
    assert pair.drive.state is Lifecycle.INACTIVE and not pair.drive.is_enabled
    c.enable(Mode.CSV)
    assert pair.sim.model.power_stage_on
    snapshots: list[int] = []
    seen: list[int] = []
    for _ in range(100):
        seen.append(c.cycle(Setpoint(velocity_counts_per_s=V), advance=False).position_counts)
        pair.bus.wait_idle(5.0)
        snapshots.append(pair.sim.model.position_counts)  # what this cycle's read saw
        pair.advance(pair.cycle_s)
    # each cycle delivers exactly the position the previous cycle's request read
    assert seen[1:] == snapshots[:-1]
    a = c.cycle(Setpoint(velocity_counts_per_s=V))
    assert a.velocity_counts_per_s == pytest.approx(V, rel=0.01)
    assert a.age_cycles == 0 and a.state == "OPERATION ENABLED" and a.error_code == 0
    travelled = snapshots[-1] - snapshots[49]
    assert travelled == pytest.approx(V * 50 * pair.cycle_s, rel=0.02)
    # the setpoint went out in register units through FC16, before the feedback read
    reqs = pair.sim.drive(1).requests[-2:]
    assert [(r[0], r[1]) for r in reqs] == [(FC16, 0x0002), (FC03, 0x0010)]
    assert _raw(pair, 0x0002, 2) == [V >> 16, V & 0xFFFF]
    assert c.kinds(EventKind.FAULT) == [] and c.kinds(EventKind.RETRY) == []


def test_capabilities_over_tcp(pair) -> None:  # type: ignore[no-untyped-def]
    caps = pair.drive.capabilities
    assert caps.modes == frozenset({Mode.CSV, Mode.PROFILE_VELOCITY})
    assert caps.min_cycle_s == pytest.approx(0.002)  # the map's drive-side limit; TCP adds none
    assert caps.position_bits == 32 and not caps.velocity_feedforward
    pair.drive.configure()
    with pytest.raises(DriveError, match="CSP not supported"):
        pair.drive.activate(Mode.CSP)
    assert pair.drive.state is Lifecycle.INACTIVE


@pytest.mark.parametrize("order", ["high_first", "low_first"])
def test_32_bit_word_order_on_the_wire(tmp_path: Path, order: str) -> None:
    path = _variant(
        tmp_path,
        GENERIC,
        f"generic-{order}.toml",
        [('word_order = "high_first"\nscale = 1.0', f'word_order = "{order}"\nscale = 1.0')]
        + [
            (
                f'address = 0x00{a}\ntype = "i32"\nword_order = "high_first"',
                f'address = 0x00{a}\ntype = "i32"\nword_order = "{order}"',
            )
            for a in ("12", "14")
        ],
    )
    v = 0x0001_2345  # distinct high and low words
    with modbus_pair("tcp", map_path=path) as p:
        c = Cycler(p)
        p.sim.model.set_position_counts(-0x0003_0004)
        c.configure()
        assert p.drive.read().position_counts == -0x0003_0004
        c.enable(Mode.CSV)
        for _ in range(60):
            a = c.cycle(Setpoint(velocity_counts_per_s=v))
        hi, lo = v >> 16, v & 0xFFFF
        assert _raw(p, 0x0002, 2) == ([hi, lo] if order == "high_first" else [lo, hi])
        assert a.velocity_counts_per_s == pytest.approx(v, rel=0.01)
        pos = _raw(p, 0x0012, 2)
        raw = (pos[0] << 16 | pos[1]) if order == "high_first" else (pos[1] << 16 | pos[0])
        assert raw - (1 << 32 if raw >= 1 << 31 else 0) == p.sim.model.position_counts


def test_two_drives_share_one_tcp_connection() -> None:
    with modbus_pair("tcp", device_ids=(1, 2)) as p:
        c = Cycler(p)
        d1, d2 = p.drives[1], p.drives[2]
        c.configure(d1, d2)
        c.enable(Mode.CSV, d1, d2)
        for _ in range(80):
            out = c.cycle_all(
                {d1: Setpoint(velocity_counts_per_s=V), d2: Setpoint(velocity_counts_per_s=-2 * V)}
            )
        m1, m2 = p.sim.drive(1).model, p.sim.drive(2).model
        assert m1.velocity_counts_per_s == pytest.approx(V, rel=0.01)
        assert m2.velocity_counts_per_s == pytest.approx(-2 * V, rel=0.01)
        a1, a2 = out[d1], out[d2]
        assert not isinstance(a1, DriveError) and not isinstance(a2, DriveError)
        assert a1.velocity_counts_per_s == pytest.approx(V, rel=0.01)
        assert a2.velocity_counts_per_s == pytest.approx(-2 * V, rel=0.01)
        assert a1.position_counts > 0 > a2.position_counts


def test_quick_stop_uses_the_drives_quick_stop(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.enable(Mode.PROFILE_VELOCITY)
    for _ in range(60):
        c.cycle(Setpoint(velocity_counts_per_s=V))
    assert pair.sim.model.velocity_counts_per_s == pytest.approx(V, rel=0.01)
    for _ in range(60):
        c.cycle(Setpoint(velocity_counts_per_s=V, quick_stop=True))
    assert pair.sim.model.mode == "quick_stop"
    assert pair.sim.model.at_standstill
    assert _raw(pair, 0x0000, 1) == [0x0002]


# -- timeouts and retries ----------------------------------------------------------------
def test_read_timeout_is_drive_timeout_after_bounded_retries(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.cycle()
    before = _requests(pair, FC03)
    pair.sim.inject("drop", function_code=FC03)
    exc = c.until_error()
    attempts = 1 + pair.drive.map.access.retries
    assert isinstance(exc, DriveTimeout)
    assert f"no answer after {attempts} attempt(s)" in str(exc)
    assert _requests(pair, FC03) - before == attempts
    assert len(c.kinds(EventKind.RETRY)) == attempts - 1
    assert pair.drive.state is Lifecycle.FAULT
    faults = c.kinds(EventKind.FAULT)
    assert len(faults) == 1 and faults[0].error is exc
    # the fault was raised once; afterwards the last actuals stay readable
    assert c.cycle().age_cycles > 0


def test_non_idempotent_write_is_never_retried(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    pair.sim.inject("drop", function_code=FC06, address=0x0000)  # answers to control writes
    pair.drive.activate(Mode.CSV)
    exc = c.until_error(Setpoint())
    assert isinstance(exc, DriveTimeout)
    assert "write control (enable)" in str(exc) and "not retried" in str(exc)
    assert _requests(pair, FC06, 0x0000) == 1
    assert c.kinds(EventKind.RETRY) == []
    # the request itself reached the drive: a blind retry would have written it twice
    assert pair.sim.model.enabled


def test_idempotent_write_is_retried_and_reports_it(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.enable(Mode.CSV)
    c.cycle(Setpoint(velocity_counts_per_s=0))
    before = _requests(pair, FC16, 0x0002)
    pair.sim.inject("drop", function_code=FC16, count=1)
    c.cycle(Setpoint(velocity_counts_per_s=V))
    a = c.cycle(Setpoint(velocity_counts_per_s=V))
    assert a.age_cycles == 0
    assert pair.drive.state is Lifecycle.ACTIVE
    retries = c.kinds(EventKind.RETRY)
    assert len(retries) == 1 and "write velocity_target" in retries[0].message
    assert _requests(pair, FC16, 0x0002) - before == 3  # 2 attempts, then the next cycle's write
    assert _raw(pair, 0x0002, 2) == [V >> 16, V & 0xFFFF]


@pytest.mark.parametrize(
    ("fc", "echo", "words"),
    [(FC16, "address", "address 0x0003, written 0x0002"), (FC16, "count", "count 3, written 2")],
)
def test_a_write_echo_naming_another_register_is_garbled_retried_then_bus_error(
    pair,
    fc: int,
    echo: str,
    words: str,  # type: ignore[no-untyped-def]
) -> None:
    c = Cycler(pair)
    c.configure()
    c.enable(Mode.CSV)
    c.cycle(Setpoint(velocity_counts_per_s=0))
    pair.sim.inject("wrong_echo", function_code=fc, echo=echo)  # every answer to the setpoint write
    exc = c.until_error(Setpoint(velocity_counts_per_s=V))
    assert isinstance(exc, BusError)
    assert "write velocity_target: garbled answer (the write echo names " + words in str(exc)
    assert "after 3 attempt(s)" in str(exc)  # idempotent: retried as for any garbled answer
    protocol = c.kinds(EventKind.PROTOCOL)
    assert len(protocol) == 3 and all(words in e.message and isinstance(e.error, BusError) for e in protocol)
    assert len(c.kinds(EventKind.RETRY)) == 2
    assert pair.drive.state is Lifecycle.FAULT


def test_a_wrong_fc06_value_echo_of_a_control_write_is_not_retried(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    pair.sim.inject("wrong_echo", function_code=FC06, address=0x0000, echo="value", count=1)
    pair.drive.activate(Mode.CSV)
    exc = c.until_error(Setpoint())
    assert (
        isinstance(exc, BusError) and "the write echo names value" in str(exc) and "not retried" in str(exc)
    )
    assert _requests(pair, FC06, 0x0000) == 1  # a fault-reset / enable edge is never repeated blindly
    assert [e.kind for e in c.kinds(EventKind.PROTOCOL)] == [EventKind.PROTOCOL]


def test_a_correct_echo_passes_and_the_injection_counts_down(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.enable(Mode.CSV)
    pair.sim.inject("wrong_echo", function_code=FC16, count=1)
    c.cycle(Setpoint(velocity_counts_per_s=V))
    a = c.cycle(Setpoint(velocity_counts_per_s=V))  # the retry got a true echo
    assert a.age_cycles == 0 and pair.drive.state is Lifecycle.ACTIVE
    assert len(c.kinds(EventKind.PROTOCOL)) == 1 and len(c.kinds(EventKind.RETRY)) == 1
    with pytest.raises(ValueError, match="echo must be one of address, value, count"):
        pair.sim.inject("wrong_echo", echo="checksum")


@contextmanager
def _slow_drive(tmp_path: Path, timeout_s: float, delay_s: float) -> Iterator[tuple[ModbusPair, Cycler]]:
    """A configured drive whose next feedback answer comes ``delay_s`` late (within the
    map's response timeout, ``timeout_s``)."""
    old = "response_timeout_s = 0.2 "
    path = _variant(tmp_path, GENERIC, "slow.toml", [(old, f"response_timeout_s = {timeout_s} ")])
    with modbus_pair("tcp", map_path=path) as p:
        c = Cycler(p)
        c.configure()
        c.cycle()
        c.cycle()
        p.sim.inject("delay", function_code=FC03, count=1, delay_s=delay_s)
        yield p, c
        assert p.bus.wait_idle(5.0)


def test_slow_answer_within_the_timeout_shows_as_age_then_catches_up(tmp_path: Path) -> None:
    with _slow_drive(tmp_path, timeout_s=2.0, delay_s=0.5) as (p, c):
        c.cycle(advance=False)  # hands the delayed request over
        late = c.cycle(timeout_s=0.0, advance=False)  # begin_cycle does not wait for it
        assert late.age_cycles == 1
        assert p.bus.overruns == 1  # that cycle's requests were skipped, not queued behind
        assert c.cycle().age_cycles == 0
        assert p.drive.state is Lifecycle.INACTIVE and c.kinds(EventKind.FAULT) == []


def test_slow_answer_beyond_the_timeout_is_a_timeout(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    pair.sim.inject("delay", function_code=FC03, delay_s=1.5)  # > 3 attempts of 0.2 s
    exc = c.until_error()
    assert isinstance(exc, DriveTimeout) and "no answer after 3 attempt(s)" in str(exc)
    assert len(c.kinds(EventKind.RETRY)) == 2
    # late answers still in the socket do not confuse the next requests
    pair.sim.inject("clear")
    pair.drive.reset_fault()
    for _ in range(5):
        a = c.cycle()
    assert a.age_cycles == 0 and pair.drive.state is Lifecycle.INACTIVE


def test_stale_feedback_becomes_stale_event_and_drive_timeout(tmp_path: Path) -> None:
    with _slow_drive(tmp_path, timeout_s=5.0, delay_s=1.0) as (p, c):
        limit = p.drive.map.access.stale_limit_cycles
        errors = [c.cycle_all(timeout_s=0.0, advance=False)[p.drive] for _ in range(limit + 3)]
        stale = c.kinds(EventKind.STALE_DATA)
        assert len(stale) == 1
        assert f"no feedback for {limit + 1} cycles" in stale[0].message
        assert any(isinstance(e, DriveTimeout) and "no feedback" in str(e) for e in errors)
        assert p.drive.state is Lifecycle.FAULT


def test_unknown_device_id_is_silence_not_exception_4() -> None:
    with modbus_pair("tcp", extra_drive_ids=(9,)) as p:
        with pytest.raises(DriveTimeout, match="device 9"):
            p.drives[9].configure()
        p.drive.configure()  # device 1 on the same connection is unaffected
        assert p.drive.state is Lifecycle.INACTIVE


# -- exception responses and alarms ------------------------------------------------------
@pytest.mark.parametrize(
    ("code", "cls", "words"),
    [
        (2, DriveConfigError, "illegal data address"),
        (4, DriveFault, "server device failure"),
        (6, DriveError, "server device busy"),
        (0x0A, BusError, "gateway path unavailable"),
        (0x0B, DriveTimeout, "gateway target device failed to respond"),
    ],
)
def test_exception_response_is_decoded_and_not_retried(pair, code: int, cls: type, words: str) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.cycle()
    before = _requests(pair, FC03)
    pair.sim.inject("exception", function_code=FC03, code=code, count=1)
    exc = c.until_error()
    assert type(exc) is cls
    assert words in str(exc) and exc.code == code and f"code 0x{code:04X}" in str(exc)
    assert "read status..velocity_actual at 0x0010" in str(exc)
    assert _requests(pair, FC03) - before == 1
    assert pair.drive.state is Lifecycle.FAULT


def test_drive_alarm_is_drive_fault_with_fault_and_emcy_events(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.enable(Mode.CSV)
    for _ in range(20):
        c.cycle(Setpoint(velocity_counts_per_s=V))
    pair.sim.inject("fault", code=0x2310)
    exc = c.until_error(Setpoint(velocity_counts_per_s=V))
    assert isinstance(exc, DriveFault)
    assert exc.code == 0x2310 and "continuous over-current" in str(exc)  # text from the map's [alarms]
    assert pair.drive.state is Lifecycle.FAULT
    assert [e.code for e in c.kinds(EventKind.EMCY)] == [0x2310]
    faults = c.kinds(EventKind.FAULT)
    assert len(faults) == 1 and faults[0].error is exc
    a = c.cycle()
    assert a.error_code == 0x2310 and a.state == "FAULT"
    pair.drive.reset_fault()
    assert pair.drive.state is Lifecycle.INACTIVE
    assert pair.sim.model.fault_code == 0
    a = c.cycle()
    assert a.error_code == 0 and a.state != "FAULT"
    assert [e.code for e in c.kinds(EventKind.EMCY)] == [0x2310, 0]  # alarm cleared
    c.enable(Mode.CSV)
    assert pair.sim.model.power_stage_on


def test_alarm_present_at_configure_is_a_fault(pair) -> None:  # type: ignore[no-untyped-def]
    pair.sim.inject("fault", code=0x4310)
    c = Cycler(pair)
    pair.drive.configure()
    assert pair.drive.state is Lifecycle.FAULT
    with pytest.raises(DriveFault, match="drive over-temperature"):
        pair.drive.read()
    assert len(c.kinds(EventKind.FAULT)) == 1


# -- disconnect -------------------------------------------------------------------------
def test_disconnect_is_bus_error_and_the_link_recovers(pair) -> None:  # type: ignore[no-untyped-def]
    c = Cycler(pair)
    c.configure()
    c.enable(Mode.CSV)
    c.cycle(Setpoint(velocity_counts_per_s=V))
    pair.sim.inject("disconnect")
    exc = c.until_error(Setpoint(velocity_counts_per_s=V))
    assert isinstance(exc, BusError) and "connection lost" in str(exc)
    assert pair.drive.state is Lifecycle.FAULT
    assert len(c.kinds(EventKind.BUS)) == 1
    with pytest.raises(BusError):
        pair.drive.reset_fault()  # still down: the reset itself fails, the drive stays in FAULT
    assert pair.drive.state is Lifecycle.FAULT
    pair.sim.inject("restore")
    pair.drive.reset_fault()
    assert pair.drive.state is Lifecycle.INACTIVE
    c.cycle()
    assert c.cycle().age_cycles == 0


# -- validation before any traffic -------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("tcp:127.0.0.1", "tcp:HOST:PORT"),
        ("tcp:127.0.0.1:0", "PORT in 1..65535"),
        ("rtu:", "rtu:DEVICE"),
        ("can0", "knows tcp:HOST:PORT and rtu:DEVICE"),
    ],
)
def test_bad_bus_spec(spec: str, words: str) -> None:
    with pytest.raises(DriveConfigError, match=words):
        ModbusBus(spec)


def test_bus_spec_forms() -> None:
    assert parse_bus_spec("rtu:/dev/pts/5:115200").baudrate == 115200
    assert parse_bus_spec("rtu:/dev/pts/5").baudrate == 19200
    assert parse_bus_spec("rtu:/dev/pts/5", {"baudrate": 57600}).baudrate == 57600
    assert parse_bus_spec("tcp:localhost:502").port == 502
    with pytest.raises(DriveConfigError, match="unknown option"):
        ModbusBus("tcp:127.0.0.1:502", {"speed": 1})
    with pytest.raises(DriveConfigError, match="parity"):
        ModbusBus("rtu:/dev/null", {"parity": "X"})


def test_open_failure_is_bus_error() -> None:
    bus = ModbusBus("tcp:127.0.0.1:1", {"connect_timeout_s": 0.5})
    with pytest.raises(BusError, match="cannot connect"):
        bus.open()


def test_create_drive_checks_before_any_traffic(tmp_path: Path) -> None:
    bus = ModbusBus("tcp:127.0.0.1:1")  # never opened: nothing may be sent
    bad = tmp_path / "bad.toml"
    bad.write_text('[drive]\nname = "x"\n')
    with pytest.raises(ProfileError, match=r"bad\.toml: access: missing required table"):
        ModbusPlugin.create_drive(DriveSpec("B", 1, str(bad), 0.004), bus)
    for address in (0, 248):
        with pytest.raises(DriveConfigError, match=r"1\.\.247"):
            ModbusPlugin.create_drive(DriveSpec("B", address, str(GENERIC), 0.004), bus)
    with pytest.raises(DriveConfigError, match="no drive options"):
        ModbusPlugin.create_drive(DriveSpec("B", 1, str(GENERIC), 0.004, {"x": 1}), bus)
    ModbusPlugin.create_drive(DriveSpec("B", 1, str(GENERIC), 0.004), bus)
    with pytest.raises(DriveConfigError, match="already used by axis B"):
        ModbusPlugin.create_drive(DriveSpec("C", 1, str(GENERIC), 0.004), bus)
    with pytest.raises(DriveError, match="not open"):
        bus.drives["B"].configure()


def test_configure_refuses_a_cycle_shorter_than_the_drive_allows() -> None:
    with modbus_pair("tcp", cycle_s=0.001) as p:
        with pytest.raises(DriveConfigError, match="shorter than this bus allows"):
            p.drive.configure()
        assert p.drive.state is Lifecycle.UNCONFIGURED


def test_setpoint_that_does_not_fit_the_register_is_refused(tmp_path: Path) -> None:
    path = _variant(
        tmp_path,
        GENERIC,
        "i16.toml",
        [('address = 0x0002\ntype = "i32"\nword_order = "high_first"', 'address = 0x0002\ntype = "i16"')],
    )
    with modbus_pair("tcp", map_path=path) as p:
        c = Cycler(p)
        c.configure()
        c.enable(Mode.CSV)
        with pytest.raises(DriveError, match="does not fit i16"):
            p.drive.write(Setpoint(velocity_counts_per_s=40_000), owner=c.owner)


def test_registry_finds_the_modbus_driver() -> None:
    assert registry.load("modbus") is ModbusPlugin


def test_failing_listener_is_raised_from_read(pair) -> None:  # type: ignore[no-untyped-def]
    def bad_listener(event: object) -> None:
        raise RuntimeError("listener bug")

    pair.drive.add_listener(bad_listener)
    pair.drive.configure()  # emits a STATE event
    with pytest.raises(DriveError, match="listener bug"):
        pair.drive.read()


# -- the Delta map on the simulator ------------------------------------------------------
def test_delta_map_configures_and_streams_speed_in_its_units() -> None:
    with modbus_pair("tcp", map_path=DELTA, cycle_s=0.05) as p:
        c = Cycler(p)
        c.configure()
        # [init] went out and was read back; an independent client sees it too
        assert _raw(p, 0x023C, 1) == [5]  # P2-30
        assert _raw(p, 0x030C, 1) == [0x0007]  # P3-06
        assert Mode.CSV not in p.drive.capabilities.modes
        c.enable(Mode.PROFILE_VELOCITY)
        assert _raw(p, 0x0102, 1) == [4]  # P1-01 = Sz
        assert _raw(p, 0x040E, 1) == [0x0005]  # SON + SPD0
        for _ in range(20):
            a = c.cycle(Setpoint(velocity_counts_per_s=500_000))
        assert _raw(p, 0x0112, 2) == [3000, 0]  # 300.0 r/min, low word first
        assert p.sim.model.velocity_counts_per_s == pytest.approx(500_000, rel=0.01)
        assert a.velocity_counts_per_s == pytest.approx(500_000, rel=0.01)
        assert a.state == "OPERATION ENABLED"
