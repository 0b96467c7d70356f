"""The tooth-gap probe on a drive's digital input (CiA 402 0x60FD), end to end over the
CANopen stack (the embedded simulators on the in-process virtual bus, lockstep): the
table drive's simulator has a pre-cut gear in front of a probe on input bit 16
(:class:`hobsync.simulators.probe_gear.PrecutGear`), the drive profile
``hobsync-cia402-probe`` maps 0x60FD in TPDO3, and the controller measures the gap phase
from :attr:`Actuals.digital_inputs` and re-cuts the gear onto it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.config.profiles import load_job, load_machine
from hobsync.controller.errors import ProfileError
from hobsync.controller.runtime.coupling import CouplingState
from hobsync.controller.runtime.machine import MachineRuntime
from hobsync.controller.runtime.runner import JobRunner, RunOptions
from hobsync.controller.runtime.sensors import DriveInputToothGapSensor
from hobsync.simulators.probe_gear import PrecutGear
from tests.controller.runtime.test_recut import law_at_zero_deg, phase_distance_deg, rows_of, tol_deg
from tests.helpers.runtime import DATA, run

PROFILES = Path(__file__).resolve().parents[3] / "profiles" / "drives"
PROBE_PROFILE = PROFILES / "hobsync-cia402-probe.toml"
TEETH = 30
PITCH_DEG = 360.0 / TEETH
COUNTS_PER_TABLE_REV = 1048576 * 90  #: 2^20 counts per motor rev, worm 90:1
COUNTS_PER_DEG = COUNTS_PER_TABLE_REV // 360  #: 262 144
PITCH_COUNTS = COUNTS_PER_TABLE_REV // TEETH  #: 3 145 728, exact
HOME_SWITCH_COUNTS = 1 << 18  #: the simulator's reference mark (power-on frame, DriveModelParams)
PHASE_DEG = 7.777  #: the phase the pre-cut gear was cut with
OFFSET_DEG = 123.4  #: table angle from the probe to the hob's cutting point


def probe_job(drive: Path = PROBE_PROFILE):
    """spur.toml with the table drive on ``drive``."""
    job = load_job(DATA / "spur.toml")
    m = job.machine
    axes = {**m.axes, "C": dataclasses.replace(m.axes["C"], drive=str(drive))}
    return dataclasses.replace(job, machine=dataclasses.replace(m, axes=axes))


def probe_machine_file(folder: Path, drive: str = "hobsync-cia402-probe", probe: str = "") -> Path:
    """test-5axis-sim with the table on ``drive`` and a ``[probe]`` table."""
    path = folder / "probe-machine.toml"
    path.write_text(
        f'[machine]\nextends = "{DATA / "test-5axis-sim.toml"}"\nname = "probe-machine"\n\n'
        f'[axes.C]\ndrive = "{drive}"\n\n'
        f'[probe]\naxis = "C"\ninput_bit = 16\noffset_deg = {OFFSET_DEG}\nspeed_deg_per_s = 24.0\n{probe}'
    )
    return path


def gear_for_phase() -> PrecutGear:
    """The pre-cut gear whose gaps the hob cut at PHASE_DEG: a gap centre in front of the
    probe at machine angle C_gap = PHASE_DEG - OFFSET_DEG (mod pitch).  In the rotor's
    power-on frame: homing on the reference mark (at HOME_SWITCH_COUNTS + k revolutions)
    sets the drive's frame so the mark reads 0, and a table revolution is 30 whole pitches,
    so machine counts = power-on counts - HOME_SWITCH_COUNTS (mod pitch)."""
    c_gap_deg = (PHASE_DEG - OFFSET_DEG) % PITCH_DEG
    return PrecutGear(PITCH_COUNTS, round(c_gap_deg * COUNTS_PER_DEG) + HOME_SWITCH_COUNTS, 0.5, 16)


@pytest.fixture(scope="module")
def recut(tmp_path_factory: pytest.TempPathFactory):
    """The re-cut on a machine whose profile declares the probe ([probe], the table drive on
    hobsync-cia402-probe)."""
    folder = tmp_path_factory.mktemp("probe")
    machine = load_machine(probe_machine_file(folder))
    job = dataclasses.replace(load_job(DATA / "spur.toml"), machine=machine)
    sensor = DriveInputToothGapSensor.for_machine(job.machine)
    assert (sensor.axis, sensor.input_bit, sensor.offset_deg, sensor.speed_deg_per_s, sensor.gaps) == (
        "C",
        16,
        OFFSET_DEG,
        24.0,
        2,
    )
    gear = gear_for_phase()
    seen: list[int] = []

    def install(runner: JobRunner, _cycle: object) -> None:
        node = runner.rt.sim_nodes["C"]
        if node.precut_gear is None:
            node.precut_gear = gear
        a = runner.ctx.axes["C"] if runner.ctx is not None else None
        if a is not None and a.actuals is not None and runner.ctx.phase == "measure_phase":
            seen.append(a.actuals.digital_inputs)

    out = run(job, folder, hooks=[install], options={"tooth_gap_sensor": sensor})
    return (*out, sensor, gear, seen)


def test_the_probe_profile_maps_the_digital_inputs(recut) -> None:
    res = recut[0]
    sensor = recut[5]
    assert sensor.maps_inputs and sensor.profile.endswith("hobsync-cia402-probe.toml")
    assert res.completed, res.stop_reason
    # the input came over TPDO3 every measuring cycle: only bit 16, set and clear
    seen = recut[7]
    assert len(seen) > 100 and set(seen) == {0, 1 << 16}
    assert sensor.samples > 100


def test_measured_phase_is_the_precut_gears_phase(recut) -> None:
    res, runner, _arrays, _meta, events, sensor, gear, _seen = recut
    node = runner.rt.sim_nodes["C"]
    c = runner.ctx.axes["C"]
    # second derivation of the gear's phase, from the simulator's state after the run: the
    # frame shift of the homing (power-on -> drive frame) and the machine zero (drive ->
    # machine frame); homing put the reference mark at 0, i.e. shifted by -(mark + k rev)
    shift = node.model.frame_shift_counts
    assert (shift + HOME_SWITCH_COUNTS) % COUNTS_PER_TABLE_REV == 0
    gap_machine_counts = gear.gap_centre_counts + shift + c.zero_counts
    expected = (gap_machine_counts / c.per_unit + OFFSET_DEG) % PITCH_DEG
    assert phase_distance_deg(expected, PHASE_DEG, PITCH_DEG) <= 1.0 / COUNTS_PER_DEG  # one count
    # the documented bound: each edge within half a cycle's travel at the measuring speed
    edge_tol = sensor.speed_deg_per_s * runner.period_s / 2  # 24 deg/s x 2 ms / 2 = 0.024 deg
    assert edge_tol == pytest.approx(0.024)
    assert phase_distance_deg(res.phase_measured_deg, expected, PITCH_DEG) <= edge_tol
    ev = next(e for e in events if e["kind"] == "phase_measured")
    assert len(ev["gap_centres_deg"]) == 2
    # gap width: half the pitch (gap_fraction 0.5) within two edge errors
    assert all(abs(w - 0.5 * PITCH_DEG) <= 2 * edge_tol for w in ev["gap_widths_deg"])
    # the gap centres are where the gear has them (machine frame, mod pitch)
    for centre in ev["gap_centres_deg"]:
        assert phase_distance_deg(centre + OFFSET_DEG, expected, PITCH_DEG) <= edge_tol


def test_the_recut_runs_on_the_probed_phase(recut) -> None:
    res, runner, arrays, meta, events, sensor, _gear, _seen = recut
    assert phase_distance_deg(res.phase_deg, res.phase_measured_deg, PITCH_DEG) < 1e-5
    meas = rows_of(arrays, "measure_phase")
    assert np.abs(arrays["vel_B"][meas]).max() < 1.0  # hob stopped
    assert arrays["act_X"][meas].min() >= runner.plan.x_clear - 0.01  # X clear
    order = [e["kind"] for e in events if e["kind"] in ("phase_measured", "engage", "engaged")]
    assert order == ["phase_measured", "engage", "engaged"]
    # the engaged cut (actual positions of the record) stands on the gear's phase
    cut = rows_of(arrays, "cut", 0) & (arrays["coupling"] == CouplingState.ENGAGED.value)
    assert cut.sum() > 20
    got = law_at_zero_deg(runner, arrays, cut)
    edge_tol = sensor.speed_deg_per_s * runner.period_s / 2
    assert phase_distance_deg(got, PHASE_DEG, PITCH_DEG).max() <= edge_tol + tol_deg(runner)
    assert meta["result"]["phase_measured_deg"] == pytest.approx(res.phase_measured_deg)
    assert meta["tooth_gap_sensor"] == "DriveInputToothGapSensor"


def test_a_profile_without_the_input_refuses_before_any_motion() -> None:
    job = probe_job(PROFILES / "hobsync-cia402-csp.toml")
    sensor = DriveInputToothGapSensor.for_machine(job.machine, axis="C", input_bit=16)
    assert not sensor.maps_inputs
    rt = MachineRuntime(job.machine)
    with pytest.raises(ProfileError) as exc:
        JobRunner(job, rt, RunOptions(tooth_gap_sensor=sensor))
    text = str(exc.value)
    assert "0x60FD bit 16 of axis C" in text and "hobsync-cia402-csp.toml maps no digital_inputs" in text
    assert "tpdo.objects" in text
    assert not rt.buses and not rt.simulators  # nothing was opened, nothing moved
    # a manufacturer bit only, and an axis the machine has
    bad = DriveInputToothGapSensor.for_machine(probe_job().machine, input_bit=3)
    assert any("input_bit must be a manufacturer input 16..31" in p for p in bad.check(TEETH, 240.0))
    gone = DriveInputToothGapSensor.for_machine(job.machine, axis="A")
    assert any("maps no digital_inputs" in p and "(no axis A)" in p for p in gone.check(TEETH, 240.0))


def test_machine_probe_table_is_checked(tmp_path: Path) -> None:
    """[probe] on a table drive whose profile does not map 0x60FD, a bit that is not a
    manufacturer input, an axis the machine lacks: each a problem naming the file and the
    key, from the loader (nothing opened)."""
    bad_drive = probe_machine_file(tmp_path, drive="hobsync-cia402-csp")
    with pytest.raises(ProfileError) as exc:
        load_machine(bad_drive)
    text = str(exc.value)
    assert "probe-machine.toml" in text and "probe.axis" in text
    assert "hobsync-cia402-csp.toml) maps no digital_inputs (0x60FD)" in text
    bad_bit = probe_machine_file(tmp_path, probe="gaps = 0\n").read_text()
    bad_bit = bad_bit.replace("input_bit = 16", "input_bit = 3")
    (tmp_path / "probe-machine.toml").write_text(bad_bit)
    with pytest.raises(ProfileError) as exc:
        load_machine(tmp_path / "probe-machine.toml")
    assert "probe.input_bit" in str(exc.value) and "probe.gaps" in str(exc.value)
    no_axis = probe_machine_file(tmp_path).read_text().replace('axis = "C"', 'axis = "A"')
    (tmp_path / "probe-machine.toml").write_text(no_axis)
    with pytest.raises(ProfileError, match=r"probe\.axis.*no axis A"):
        load_machine(tmp_path / "probe-machine.toml")
    # without a [probe] table the machine has none
    assert load_machine(DATA / "test-5axis-sim.toml").probe is None


@pytest.mark.parametrize(
    ("probe", "ok"),
    [
        ({"axis": "C", "input_bit": 16, "offset_deg": 1.5, "speed_deg_per_s": 24.0, "gaps": 3}, True),
        ({"input_bit": 15}, False),
        ({"input_bit": 32}, False),
        ({"speed_deg_per_s": 0.0}, False),
        ({"axis": "Q"}, False),
        ({"gaps": 0}, False),
        ({"probe_bit": 16}, False),  # unknown key
    ],
)
def test_schema_and_loader_agree_on_the_probe_table(tmp_path: Path, probe: dict, ok: bool) -> None:
    """`hobsync schema machine` and the loader give the same verdict on [probe] (with the
    table drive on the probe profile, so the cross-file rule holds)."""
    import tomllib

    import jsonschema

    from hobsync.controller.config.schema import schema

    body = "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in probe.items())
    path = tmp_path / "m.toml"
    path.write_text(
        f'[machine]\nextends = "{DATA / "test-5axis-sim.toml"}"\nname = "m"\n\n'
        f'[axes.C]\ndrive = "hobsync-cia402-probe"\n\n[probe]\n{body}'
    )
    doc = tomllib.loads(path.read_text())
    schema_ok = not list(jsonschema.Draft202012Validator(schema("machine")).iter_errors(doc))
    try:
        load_machine(path)
        loader_ok = True
    except ProfileError as exc:
        loader_ok = False
        assert all(p.key.startswith("probe") for p in exc.problems), exc.problems
    assert schema_ok == loader_ok == ok
