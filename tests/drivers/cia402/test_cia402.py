"""The CiA 402 driver against the CiA 402 simulator, in one process on python-can ``virtual``.

Motion is asserted per SYNC: the simulator steps its DriveModel one cycle per SYNC, so the
results do not depend on wall-clock speed.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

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
from hobsync.drivers.cia402 import Cia402Plugin
from hobsync.drivers.cia402.bus import Cia402Bus
from hobsync.drivers.cia402.busspec import parse_bus_spec
from hobsync.drivers.cia402.objects import INT32_MAX, INT32_MIN
from hobsync.drivers.cia402.setup import interpolation_period
from hobsync.drivers.cia402.sm import State
from hobsync.simulators.drive_model import wrap_int32
from tests.helpers.pair_cia402 import CYCLE_S, PROFILE, ROS2_EDS, rig, unique_channel

# -- pure helpers -------------------------------------------------------------------------


def test_bus_spec_parsing_keeps_colons_in_the_channel() -> None:
    assert parse_bus_spec("virtual:axes") == ("virtual", "axes")
    assert parse_bus_spec("udp_multicast:ff15:7079::1") == ("udp_multicast", "ff15:7079::1")
    with pytest.raises(DriveConfigError, match="INTERFACE:CHANNEL"):
        parse_bus_spec("can0")


@pytest.mark.parametrize(
    ("cycle_s", "expected"), [(0.002, (2, -3)), (0.001, (1, -3)), (0.00125, (125, -5)), (0.0005, (5, -4))]
)
def test_interpolation_period_encoding(cycle_s: float, expected: tuple[int, int]) -> None:
    assert interpolation_period(cycle_s) == expected
    value, index = expected
    assert value * 10.0**index == pytest.approx(cycle_s)


def test_interpolation_period_refuses_unrepresentable_cycles() -> None:
    with pytest.raises(ValueError, match="not value"):
        interpolation_period(0.0012345678)


def test_entry_point_loads_the_driver() -> None:
    assert registry.load("cia402") is Cia402Plugin


def test_bad_bus_options_are_refused() -> None:
    with pytest.raises(DriveConfigError, match="unknown options"):
        Cia402Bus("virtual:x", {"baud": 1})
    with pytest.raises(DriveConfigError, match="master_node_id"):
        Cia402Bus("virtual:x", {"master_node_id": 0})


def test_open_of_an_unknown_interface_is_a_bus_error() -> None:
    bus = Cia402Bus("nosuchinterface:x", {})
    with pytest.raises(BusError, match="cannot open"):
        bus.open()


# -- configuration (no bus traffic before the checks) -----------------------------------------


def test_cycle_shorter_than_the_drive_minimum_is_refused() -> None:
    bus = Cia402Bus(unique_channel("cyc"), {})
    with pytest.raises(DriveConfigError, match=r"shorter than the drive's minimum.*drive\.min_cycle_s"):
        Cia402Plugin.create_drive(DriveSpec("C", 5, PROFILE, 0.0005), bus)


def test_unknown_drive_option_is_refused() -> None:
    bus = Cia402Bus(unique_channel("opt"), {})
    with pytest.raises(DriveConfigError, match="unknown drive option 'heartbeat'"):
        Cia402Plugin.create_drive(DriveSpec("C", 5, PROFILE, CYCLE_S, {"heartbeat": 1}), bus)


def test_duplicate_node_id_on_one_bus_is_refused() -> None:
    bus = Cia402Bus(unique_channel("dup"), {})
    Cia402Plugin.create_drive(DriveSpec("C", 5, PROFILE, CYCLE_S), bus)
    with pytest.raises(DriveConfigError, match="node id 5 is already used by axis C"):
        Cia402Plugin.create_drive(DriveSpec("B", 5, PROFILE, CYCLE_S), bus)


def test_bad_profile_is_a_profile_error_before_any_traffic(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('protocol = "cia402"\neds = "missing.eds"\n[options]\nquick_stop_option = 9\n')
    bus = Cia402Bus(unique_channel("badprof"), {})  # never opened: no traffic possible
    with pytest.raises(ProfileError) as info:
        Cia402Plugin.create_drive(DriveSpec("C", 5, str(bad), CYCLE_S), bus)
    keys = {p.key for p in info.value.problems}
    assert {"eds", "options.quick_stop_option", "rpdo", "tpdo"} <= keys


def test_external_ros2_eds_is_refused_naming_the_missing_objects(tmp_path: Path) -> None:
    text = Path(PROFILE).read_text().replace('eds = "hobsync-cia402.eds"', f'eds = "{ROS2_EDS}"')
    prof = tmp_path / "ros2.toml"
    prof.write_text(text)
    bus = Cia402Bus(unique_channel("ros2"), {})
    with pytest.raises(DriveConfigError) as info:
        Cia402Plugin.create_drive(DriveSpec("C", 5, str(prof), CYCLE_S), bus)
    msg = str(info.value)
    # objects that EDS really lacks, and the ones that are there but not PDO-mappable
    for missing in ("0x1006", "0x6007", "0x603F", "0x60B1 (velocity_offset) is not PDO-mappable"):
        assert missing in msg
    for present in ("0x6040 (", "0x6041 (", "0x6064 ("):
        assert present not in msg


def test_configure_writes_and_reads_back_the_setup() -> None:
    with rig("cfg") as r:
        od = r.sim.local
        assert r.drive.state is Lifecycle.INACTIVE
        assert od.sdo[0x1006].raw == 2000
        assert (od.sdo[0x60C2][1].raw, od.sdo[0x60C2][2].raw) == (2, -3)
        assert od.sdo[0x605A].raw == 6 and od.sdo[0x605E].raw == 2 and od.sdo[0x6007].raw == 1
        assert od.sdo[0x6065].raw == 524288
        assert od.sdo[0x1017].raw == 50
        assert od.sdo[0x1016][1].raw == (127 << 16) | 3000
        assert r.sim.local.nmt.state == "OPERATIONAL"
        assert r.sim.period_s == pytest.approx(0.002)
        caps = r.drive.capabilities
        assert caps.velocity_feedforward and Mode.CSP in caps.modes and caps.min_cycle_s == 0.001


def test_pdo_mapping_mismatch_refuses_to_start(tmp_path: Path) -> None:
    """An EDS whose TPDO2 mapping is read-only keeps its default mapping: read-back differs."""
    eds = Path(PROFILE).with_suffix(".eds").read_text()
    out = []
    section = ""
    for line in eds.splitlines():
        if line.startswith("["):
            section = line
        if section.startswith("[1A01sub") and line.startswith("AccessType="):
            line = "AccessType=ro"
        out.append(line)
    ro_eds = tmp_path / "ro.eds"
    ro_eds.write_text("\n".join(out))
    prof = tmp_path / "p.toml"
    prof.write_text(
        Path(PROFILE)
        .read_text()
        .replace('eds = "hobsync-cia402.eds"', f'eds = "{ro_eds}"')
        .replace('objects = ["velocity_actual", "error_code"]', 'objects = ["velocity_actual"]')
    )
    with pytest.raises(DriveConfigError) as info, rig("ro", profile=str(prof), eds=str(ro_eds)):
        pass
    msg = str(info.value)
    assert "TPDO2 maps [0x606C:00/32, 0x603F:00/16] but the profile asks for [0x606C:00/32]" in msg


def test_node_that_never_booted_is_reported() -> None:
    bus = Cia402Bus(unique_channel("noboot"), {})
    bus.open()
    try:
        drive = Cia402Plugin.create_drive(DriveSpec("C", 9, PROFILE, CYCLE_S), bus)
        with pytest.raises(DriveTimeout, match=r"node 9 does not answer SDO.*never booted"):
            drive.configure()
        assert drive.state is Lifecycle.UNCONFIGURED
    finally:
        bus.close()


def test_node_that_never_sends_a_heartbeat_is_caught_separately() -> None:
    with rig("nohb", configure=False, options={"boot_timeout_s": 0.3}) as r:
        r.sim.inject("stop_heartbeat")
        # the driver writes 0x1017, which would start it: keep the node mute by patching it out
        r.sim.local.nmt.start_heartbeat = lambda ms: None  # type: ignore[method-assign]
        with pytest.raises(DriveTimeout, match="never sent a heartbeat"):
            r.drive.configure()


def test_slow_sdo_answers_past_the_timeout_fail_configuration() -> None:
    with rig("slow", configure=False) as r:
        r.sim.inject("slow_sdo", delay_s=0.6)
        with pytest.raises(DriveTimeout, match="does not answer SDO"):
            r.drive.configure()


def test_slow_sdo_answers_within_the_timeout_are_fine() -> None:
    with rig("slowok", configure=False) as r:
        r.sim.inject("slow_sdo", delay_s=0.002)
        r.drive.configure()
        assert r.drive.state is Lifecycle.INACTIVE


# -- modes -----------------------------------------------------------------------------------


def test_csp_tracks_a_ramp_with_velocity_feedforward() -> None:
    speed = 200_000  # counts/s
    per_cycle = round(speed * CYCLE_S)
    with rig("csp") as r:
        cycles = r.enable(Mode.CSP)
        assert cycles < 10  # SOD -> RTSO -> SO -> OE, one transition per SYNC
        assert r.sim.transitions[-3:] == [2, 3, 4]
        start = r.drive.read().position_counts
        k = {"n": 0}

        def ramp(a: object) -> Setpoint:
            k["n"] += 1
            return Setpoint(position_counts=start + per_cycle * k["n"], velocity_counts_per_s=speed)

        r.run(300, ramp)
        a = r.drive.read()
        # actual position follows the commanded ramp within a small lag (TPDO reports the
        # previous SYNC's state, RPDO applies at the next SYNC)
        commanded = start + per_cycle * k["n"]
        assert abs(commanded - a.position_counts) < 4 * per_cycle
        assert abs(a.velocity_counts_per_s - speed) < 0.05 * speed
        assert abs(r.sim.model.following_error_counts) < 2 * per_cycle
        assert a.age_cycles == 0 and a.state == "OPERATION ENABLED"


def test_csv_velocity_actual_follows_target() -> None:
    with rig("csv") as r:
        r.enable(Mode.CSV)
        r.run(200, lambda a: Setpoint(velocity_counts_per_s=300_000))
        assert r.drive.read().velocity_counts_per_s == pytest.approx(300_000, rel=0.03)
        r.run(200, lambda a: Setpoint(velocity_counts_per_s=-100_000))
        assert r.drive.read().velocity_counts_per_s == pytest.approx(-100_000, rel=0.03)


def test_profile_velocity_ramps_to_target() -> None:
    with rig("pv") as r:
        r.enable(Mode.PROFILE_VELOCITY)
        r.run(5, lambda a: Setpoint(velocity_counts_per_s=3_000_000))
        early = r.drive.read().velocity_counts_per_s
        r.run(300, lambda a: Setpoint(velocity_counts_per_s=3_000_000))
        assert 0 < early < 2_000_000  # ramping with the profile acceleration, not a step
        assert r.drive.read().velocity_counts_per_s == pytest.approx(3_000_000, rel=0.03)


def test_homing_attains_and_sets_position() -> None:
    with rig("home") as r:
        r.enable(Mode.HOMING)
        r.until(lambda: r.drive.homing_attained, 3000)
        assert r.sim.model.homing_attained
        # home switch at 2**18 with offset 0: the axis now stands near 0
        assert abs(r.drive.read().position_counts) < 1 << 16


def test_mode_switch_between_csv_and_csp_without_sdo() -> None:
    with rig("switch") as r:
        r.enable(Mode.CSV)
        r.run(50, lambda a: Setpoint(velocity_counts_per_s=50_000))
        r.drive.deactivate()
        r.until(lambda: r.drive.cia402_state is State.READY_TO_SWITCH_ON, 20)
        r.drive.activate(Mode.CSP)
        r.until(
            lambda: r.drive.is_enabled, 50, setpoint=lambda a: Setpoint(position_counts=a.position_counts)
        )
        assert r.sim.mode_code == 8


def test_int32_wrap_is_reported_raw() -> None:
    with rig("wrap") as r:
        r.sim.model.set_position_counts((1 << 31) - 20_000)
        r.enable(Mode.CSV)
        r.run(60, lambda a: Setpoint(velocity_counts_per_s=1_000_000))
        a = r.drive.read()
        assert r.sim.model.position_unwrapped_counts > INT32_MAX  # really past the INT32 range
        assert INT32_MIN <= a.position_counts < 0  # reported raw: wrapped to negative
        # one SYNC behind the model at most: the wrapped difference is one cycle of motion
        assert abs(wrap_int32(r.sim.model.position_counts - a.position_counts)) <= 1_000_000 * CYCLE_S * 1.1


# -- state machine, quick stop, faults -------------------------------------------------------


def test_quick_stop_stops_and_stays_in_quick_stop_active() -> None:
    with rig("qs") as r:
        r.enable(Mode.CSV)
        r.run(150, lambda a: Setpoint(velocity_counts_per_s=300_000))
        r.drive.write(Setpoint(quick_stop=True), owner=r.owner)
        r.until(lambda: r.drive.cia402_state is State.QUICK_STOP_ACTIVE, 5)
        assert not r.drive.is_enabled
        r.until(lambda: abs(r.drive.read().velocity_counts_per_s) < 2000, 200)
        r.run(5)
        assert r.drive.cia402_state is State.QUICK_STOP_ACTIVE  # 0x605A = 6: stays
        assert r.drive.state is Lifecycle.ACTIVE  # a requested quick stop is not a fault
        r.drive.deactivate()
        r.until(lambda: r.drive.cia402_state is State.READY_TO_SWITCH_ON, 10)


def test_injected_fault_faults_the_axis_with_the_emcy_text_and_resets() -> None:
    with rig("fault") as r:
        r.enable(Mode.CSV)
        r.run(20, lambda a: Setpoint(velocity_counts_per_s=100_000))
        r.sim.inject("fault", code=0x2310)
        with pytest.raises(DriveFault, match="0x2310 overcurrent"):
            r.run(10, lambda a: Setpoint(velocity_counts_per_s=100_000))
        assert r.drive.state is Lifecycle.FAULT
        kinds = [e.kind for e in r.events]
        assert EventKind.EMCY in kinds and EventKind.FAULT in kinds
        r.until(lambda: r.drive.cia402_state is State.FAULT, 200)
        assert r.drive.read().error_code == 0x2310
        with pytest.raises(DriveError, match="setpoint refused in state fault"):
            r.drive.write(Setpoint(velocity_counts_per_s=1), owner=r.owner)
        r.drive.reset_fault()
        r.until(lambda: r.drive.cia402_state is State.READY_TO_SWITCH_ON, 20)
        assert 15 in r.sim.transitions
        r.drive.activate(Mode.CSV)
        r.until(lambda: r.drive.is_enabled, 20)


def test_persistent_fault_makes_the_reset_fail() -> None:
    with rig("pfault") as r:
        r.enable(Mode.CSV)
        r.sim.inject("fault", code=0x5441, persistent=True)
        with pytest.raises(DriveFault, match="STO"):
            r.run(20)
        r.until(lambda: r.drive.cia402_state is State.FAULT, 200)
        r.drive.reset_fault()
        with pytest.raises(DriveFault, match="fault reset refused"):
            r.run(30)


def test_following_error_fault_from_the_model() -> None:
    with rig("fe") as r:
        r.enable(Mode.CSP)
        r.sim.model.set_load_blocked(True)
        start = r.drive.read().position_counts
        k = {"n": 0}

        def ramp(a: object) -> Setpoint:
            k["n"] += 1
            return Setpoint(position_counts=start + 20_000 * k["n"])

        with pytest.raises(DriveFault, match="0x8611 following error"):
            r.run(200, ramp)


def test_drive_leaving_operation_enabled_on_its_own_is_a_fault() -> None:
    with rig("leave") as r:
        r.enable(Mode.CSV)
        with r.simulator.lock:  # the drive drops out on its own (e.g. a local disable input)
            r.sim._set_state(State.SWITCH_ON_DISABLED, 9)
        with pytest.raises(DriveFault, match="left OPERATION ENABLED without a command"):
            r.run(3)


def test_enable_timeout_when_the_drive_does_not_follow() -> None:
    with rig(
        "entmo", options={**{"drive_consumer_ms": 3000, "master_consumer_ms": 3000}, "enable_timeout_s": 0.02}
    ) as r:
        r.sim.inject("drop_rpdo", count=-1)  # the drive never sees a controlword
        r.drive.claim(r.owner)
        r.drive.activate(Mode.CSP)
        with pytest.raises(DriveTimeout, match="not OPERATION ENABLED"):
            r.run(20)


# -- fault injection: one test per injection, asserting the driver's reaction -----------------


def test_dropped_tpdos_age_the_data_then_stale_timeout() -> None:
    with rig("droptpdo") as r:
        r.enable(Mode.CSV)
        r.sim.inject("drop_tpdo", count=2)  # one SYNC's worth: TPDO1 and TPDO2
        a = r.step(timeout_s=0.02)
        assert a.age_cycles == 1
        a = r.step()
        assert a.age_cycles == 0
        r.sim.inject("drop_tpdo", count=-1)
        ages = []
        with pytest.raises(DriveTimeout, match="no TPDO from node 5 for 4 cycles"):
            for _ in range(10):
                ages.append(r.step(timeout_s=0.01).age_cycles)
        assert ages == [1, 2, 3]
        assert any(e.kind is EventKind.STALE_DATA for e in r.events)


def test_delayed_tpdos_show_as_aged_data() -> None:
    with rig("delay") as r:
        r.enable(Mode.CSV)
        r.sim.inject("delay_tpdo", delay_s=0.3)
        a = r.step(timeout_s=0.02)
        assert a.age_cycles == 1


def test_dropped_rpdos_make_the_drive_fault_with_rpdo_timeout() -> None:
    with rig("droprpdo") as r:
        r.enable(Mode.CSV)
        r.sim.inject("drop_rpdo", count=-1)
        with pytest.raises(DriveFault, match="0x8250 RPDO timeout"):
            r.run(40)


def test_stopped_drive_heartbeat_is_heartbeat_lost() -> None:
    with rig("hblost", options={"master_consumer_ms": 150, "drive_consumer_ms": 3000}) as r:
        r.enable(Mode.CSV)
        r.sim.inject("stop_heartbeat")
        deadline = time.monotonic() + 5.0
        with pytest.raises(DriveTimeout, match="heartbeat of node 5 lost"):
            while time.monotonic() < deadline:  # bounded wait for the consumer timeout
                r.step()
        assert any(e.kind is EventKind.HEARTBEAT_LOST for e in r.events)


def test_silent_master_makes_the_drive_apply_abort_connection() -> None:
    with rig("master", options={"master_consumer_ms": 3000, "drive_consumer_ms": 100}) as r:
        r.enable(Mode.CSV)
        r.run(10, lambda a: Setpoint(velocity_counts_per_s=100_000))
        deadline = time.monotonic() + 5.0
        while not r.sim.master_lost and time.monotonic() < deadline:
            time.sleep(0.01)  # the master is silent: no cycles, no heartbeat
        assert r.sim.master_lost
        assert r.sim.emcy_sent[-1] == 0x8130
        with pytest.raises(DriveFault, match="0x8130 heartbeat"):
            r.run(5)


def test_bus_off_of_the_drive_is_stale_data_then_emcy_on_recovery() -> None:
    with rig("busoff") as r:
        r.enable(Mode.CSV)
        r.sim.inject("bus_off", duration_s=0.3)
        with pytest.raises(DriveTimeout, match="no TPDO"):
            for _ in range(20):
                r.step(timeout_s=0.01)
        deadline = time.monotonic() + 5.0  # bounded wait for the recovery (wall clock)
        while not any(e.kind is EventKind.EMCY and e.code == 0x8140 for e in r.events):
            assert time.monotonic() < deadline, "no EMCY 0x8140 after the bus-off recovery"
            r.step(timeout_s=0.01)
        r.until(lambda: r.drive.read().age_cycles == 0, 20)  # TPDOs flow again


def test_disconnected_drive_is_detected() -> None:
    with rig("disc") as r:
        r.enable(Mode.CSV)
        r.sim.inject("disconnect")
        with pytest.raises(DriveTimeout):
            for _ in range(20):
                r.step(timeout_s=0.01)
        assert r.drive.state is Lifecycle.FAULT


def test_bus_off_error_frame_is_a_bus_error() -> None:
    with rig("errframe") as r:
        r.enable(Mode.CSV)
        r.sim.inject("error_frame", kind="error_passive")
        r.until(lambda: any(e.kind is EventKind.BUS for e in r.events), 20)
        assert r.drive.state is Lifecycle.ACTIVE  # error passive is a warning
        r.sim.inject("error_frame", kind="bus_off")
        with pytest.raises(BusError, match="bus-off"):
            r.run(20)
        assert r.drive.state is Lifecycle.FAULT


def test_exception_in_a_receive_callback_is_raised_from_read() -> None:
    with rig("cb") as r:
        r.enable(Mode.CSV)

        def broken(m: object) -> None:
            raise ZeroDivisionError("listener bug")

        r.drive.node.tpdo.map[1].add_callback(broken)  # canopen would log and continue
        with pytest.raises(DriveError, match="ZeroDivisionError"):
            r.run(5)


def test_failing_event_listener_is_raised_from_read() -> None:
    with rig("lst") as r:
        r.drive.add_listener(lambda e: 1 / 0)
        r.drive.claim(r.owner)
        r.drive.activate(Mode.CSV)
        with pytest.raises(DriveError, match="event listener"):
            r.run(3)


def test_send_on_a_closed_bus_is_a_bus_error() -> None:
    with rig("closed") as r:
        r.enable(Mode.CSV)
        r.bus.network.bus.shutdown()
        with pytest.raises(BusError, match=r"send on|receive error"):  # whichever thread notices first
            r.run(20)
        assert r.drive.state is Lifecycle.FAULT
        with pytest.raises(BusError, match="NMT PRE-OPERATIONAL"):
            r.drive.shutdown()  # not swallowed either
        assert r.drive.state is Lifecycle.FINALIZED
        with pytest.raises(BusError, match="closing CAN bus"):
            r.bus.close()  # the receive thread's error is re-raised on close
