"""The CiA 402 state machine tables (pure), EMCY texts and the drive-profile loader."""

from __future__ import annotations

from pathlib import Path

import pytest

from hobsync.controller.errors import ProfileError
from hobsync.drivers.base import Mode
from hobsync.drivers.cia402 import objects as o
from hobsync.drivers.cia402 import sm
from hobsync.drivers.cia402.emcy import EMCY_CODES, describe
from hobsync.drivers.cia402.profile import load_drive_profile
from tests.helpers.pair_cia402 import PROFILE

S = sm.State


@pytest.mark.parametrize("state", [s for s in S if s is not S.UNKNOWN])
def test_device_statusword_decodes_to_its_state(state: sm.State) -> None:
    for extra in (0, o.SW_REMOTE | o.SW_TARGET_REACHED | o.SW_MODE_BIT12):
        assert sm.decode_state(sm.STATE_STATUSWORD[state] | extra) is state


def test_reserved_statusword_is_unknown() -> None:
    assert sm.decode_state(0x0001) is S.UNKNOWN


@pytest.mark.parametrize(("key", "hit"), list(sm.DEVICE_TRANSITIONS.items()))
def test_every_device_transition_is_reachable_by_its_command(
    key: tuple[sm.State, str], hit: tuple[sm.State, int]
) -> None:
    state, command = key
    cw = {
        "shutdown": o.CW_SHUTDOWN,
        "switch_on": o.CW_SWITCH_ON,
        "enable_operation": o.CW_ENABLE_OPERATION,
        "disable_voltage": o.CW_DISABLE_VOLTAGE,
        "quick_stop": o.CW_QUICK_STOP,
        "fault_reset": o.CW_FAULT_RESET,
    }[command]
    assert sm.decode_command(cw, 0) == command
    steps = sm.device_step(state, cw, 0, quick_stop_option=6, fault_active=False)
    assert steps[0] == hit


def test_switch_on_and_enable_from_ready_makes_transitions_3_and_4() -> None:
    steps = sm.device_step(S.READY_TO_SWITCH_ON, 0x0F, 0x06, quick_stop_option=2, fault_active=False)
    assert steps == [(S.SWITCHED_ON, 3), (S.OPERATION_ENABLED, 4)]


def test_transition_16_only_for_quick_stop_options_5_to_8() -> None:
    assert sm.device_step(S.QUICK_STOP_ACTIVE, 0x0F, 0x02, quick_stop_option=2, fault_active=False) == []
    assert sm.device_step(S.QUICK_STOP_ACTIVE, 0x0F, 0x02, quick_stop_option=6, fault_active=False) == [
        (S.OPERATION_ENABLED, 16)
    ]


def test_fault_reset_needs_a_rising_edge_and_a_cleared_cause() -> None:
    assert sm.device_step(S.FAULT, 0x80, 0x80, quick_stop_option=2, fault_active=False) == []  # held
    assert sm.device_step(S.FAULT, 0x80, 0x00, quick_stop_option=2, fault_active=True) == []  # cause
    assert sm.device_step(S.FAULT, 0x80, 0x00, quick_stop_option=2, fault_active=False) == [
        (S.SWITCH_ON_DISABLED, 15)
    ]


def test_commands_without_a_transition_do_nothing() -> None:
    assert sm.device_step(S.SWITCH_ON_DISABLED, 0x0F, 0, quick_stop_option=2, fault_active=False) == []
    assert sm.device_step(S.FAULT, 0x0F, 0, quick_stop_option=2, fault_active=False) == []


@pytest.mark.parametrize(
    "start", [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.QUICK_STOP_ACTIVE, S.FAULT]
)
@pytest.mark.parametrize("wanted", [S.OPERATION_ENABLED, S.READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED])
def test_master_path_reaches_the_wanted_state_one_command_per_cycle(
    start: sm.State, wanted: sm.State
) -> None:
    """Close the loop: master table -> device table, one controlword per cycle."""
    state, cw_dev_last, cw = start, 0, 0
    for _cycle in range(10):
        if state is wanted:
            break
        cw = sm.master_controlword(state, wanted, reset_fault=True, last_cw=cw)
        for new_state, _n in sm.device_step(state, cw, cw_dev_last, quick_stop_option=6, fault_active=False):
            state = new_state
        cw_dev_last = cw
    assert state is wanted


def test_master_quick_stop_from_enabled_is_transition_11() -> None:
    cw = sm.master_controlword(S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE, reset_fault=False, last_cw=0x0F)
    assert sm.device_step(S.OPERATION_ENABLED, cw, 0x0F, quick_stop_option=6, fault_active=False) == [
        (S.QUICK_STOP_ACTIVE, 11)
    ]


def test_master_fault_reset_alternates_for_an_edge() -> None:
    a = sm.master_controlword(S.FAULT, S.READY_TO_SWITCH_ON, reset_fault=True, last_cw=0)
    b = sm.master_controlword(S.FAULT, S.READY_TO_SWITCH_ON, reset_fault=True, last_cw=a)
    assert (a, b) == (o.CW_FAULT_RESET, 0)
    assert sm.master_controlword(S.FAULT, S.READY_TO_SWITCH_ON, reset_fault=False, last_cw=0) == 0


# -- EMCY ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("code", "text", "severity"),
    [
        (0x8611, "following error", "fault"),
        (0x8130, "heartbeat", "fault"),
        (0x8120, "error passive", "warning"),
        (0x8140, "bus-off", "warning"),
        (0x8250, "RPDO timeout", "fault"),
        (0x2310, "overcurrent", "fault"),
        (0x3210, "overvoltage", "fault"),
        (0x3220, "undervoltage", "fault"),
        (0x4310, "temperature", "fault"),
        (0x5441, "STO", "fault"),
        (0x5442, "limit", "fault"),
        (0x7305, "encoder", "fault"),
    ],
)
def test_known_emcy_codes_are_readable(code: int, text: str, severity: str) -> None:
    info = describe(code)
    assert text in info.message and info.severity == severity
    assert str(info).startswith(f"0x{code:04X} ")


def test_unknown_codes_get_their_class_and_vendor_codes_are_named() -> None:
    assert describe(0x2399).message == "current error (code 0x2399)"
    assert describe(0xFF42).message == "device specific (vendor) error 0x42"
    assert describe(0x8F00).message.startswith("monitoring")
    assert all(describe(c).code == c for c in EMCY_CODES)
    with pytest.raises(ValueError):
        describe(0x10000)


# -- drive profile ---------------------------------------------------------------------------


def test_shipped_profile_loads_with_documented_payloads() -> None:
    p = load_drive_profile(PROFILE)
    assert p.modes == {Mode.CSP, Mode.CSV, Mode.PROFILE_VELOCITY, Mode.HOMING}
    assert [(x.label, x.payload_bytes) for x in (*p.rpdos, *p.tpdos)] == [
        ("RPDO1", 7),
        ("RPDO2", 8),
        ("TPDO1", 7),
        ("TPDO2", 6),
    ]
    assert (p.drive_producer_ms, p.master_consumer_ms) == (50, 150)
    assert Path(p.eds_path).is_file()


def test_bad_profile_collects_every_problem(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(
        """
protocol = "modbus"
eds = "nope.eds"
colour = "red"
[drive]
modes = ["csp", "torque"]
min_cycle_s = -1
[heartbeat]
drive_producer_ms = 200
master_consumer_ms = 100
[[rpdo]]
number = 1
transmission = 255
objects = ["target_position", "0x6040:00/17", "nonsense"]
[[rpdo]]
number = 1
objects = ["target_velocity", "velocity_offset", "target_position"]
"""
    )
    with pytest.raises(ProfileError) as info:
        load_drive_profile(f)
    problems = {(p.key, p.rule.split(" ")[0]) for p in info.value.problems}
    keys = {p.key for p in info.value.problems}
    assert all(p.file == str(f) for p in info.value.problems)
    for key in (
        "protocol",
        "eds",
        "colour",
        "drive.modes",
        "drive.min_cycle_s",
        "heartbeat.master_consumer_ms",
        "rpdo[0].transmission",
        "rpdo[0].objects[1]",
        "rpdo[0].objects[2]",
        "rpdo[1].number",
        "rpdo",
        "tpdo",
    ):
        assert key in keys, (key, problems)
    text = str(info.value)
    assert "controlword is needed in an RPDO" in text and "statusword is needed in a TPDO" in text
    assert "is mapped twice" in text


def test_unreadable_profile_is_a_profile_error(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="cannot read"):
        load_drive_profile(tmp_path / "missing.toml")
    bad = tmp_path / "x.toml"
    bad.write_text("protocol = ")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_drive_profile(bad)
