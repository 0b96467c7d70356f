"""The CAN bus-load calculator against worked figures: classic CAN frame bits with
worst-case stuffing, 47 + 8n + floor((33 + 8n)/4)."""

import re
import shutil
from pathlib import Path

import pytest

from hobsync.controller.busload import MAX_LOAD, bus_loads, frame_bits, pdo_frames_per_cycle
from hobsync.controller.cli import main
from hobsync.controller.config.profiles import builtin_dir, load_machine
from hobsync.drivers.cia402.profile import load_drive_profile


def test_frame_bits() -> None:
    assert frame_bits(8, worst_case=False) == 111 and frame_bits(8) == 135
    assert frame_bits(0, worst_case=False) == 47
    with pytest.raises(ValueError):
        frame_bits(9)


@pytest.mark.parametrize(
    ("axes", "nominal_us", "worst_us"), [(1, 269, 325), (3, 713, 865), (4, 935, 1135), (6, 1379, 1675)]
)
def test_sync_plus_one_rpdo_one_tpdo_per_axis_8_bytes(axes: int, nominal_us: int, worst_us: int) -> None:
    # the table in drive-stack.md §5 (1 Mbit/s: 1 bit = 1 us)
    assert frame_bits(0, worst_case=False) + axes * 2 * frame_bits(8, worst_case=False) == nominal_us
    assert frame_bits(0) + axes * 2 * frame_bits(8) == worst_us


def lean_machine(tmp_path: Path, cycle_ms: float) -> Path:
    """The built-in machine with a drive mapping of one 6-byte RPDO and one 6-byte TPDO."""
    drives = builtin_dir("drives")
    shutil.copy(drives / "hobsync-cia402.eds", tmp_path / "hobsync-cia402.eds")
    text = (drives / "hobsync-cia402.toml").read_text()
    head = text[: text.index("[[rpdo]]")]
    head = re.sub(r"modes = \[.*\]", 'modes = ["csp"]', head)
    (tmp_path / "lean.toml").write_text(
        head
        + '[[rpdo]]\nnumber = 1\ntransmission = 1\nobjects = ["controlword", "target_position"]\n'
        + '[[tpdo]]\nnumber = 1\ntransmission = 1\nobjects = ["statusword", "position_actual"]\n'
    )
    m = (builtin_dir("machines") / "generic-5axis-sim.toml").read_text()
    m = re.sub(r'drive = "[^"]*"', 'drive = "lean.toml"', m).replace(
        "cycle_ms = 2.0", f"cycle_ms = {cycle_ms}"
    )
    (tmp_path / "m.toml").write_text(m)
    return tmp_path / "m.toml"


def test_five_axes_fit_at_2_ms_but_not_at_1_ms(tmp_path: Path) -> None:
    path = lean_machine(tmp_path, 2.0)
    (b2,) = bus_loads(load_machine(path))
    (b1,) = bus_loads(load_machine(path), cycle_s=0.001)
    assert b2.axes == 5 and b2.fits and not b1.fits
    assert b1.load_worst > 1.0  # 121 %: more bits than the bus has
    assert b2.load_worst == pytest.approx((55 + 5 * 2 * 115 + 6 * 65 / 25) / 2000, rel=1e-12)


def test_cli_reports_and_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload", str(lean_machine(tmp_path, 2.0))]) == 0
    assert "yes" in capsys.readouterr().out
    assert main(["busload", str(lean_machine(tmp_path, 1.0))]) == 1
    assert "NO" in capsys.readouterr().out


def test_the_shipped_machine_fits_at_2_ms_but_not_at_1_ms(capsys: pytest.CaptureFixture[str]) -> None:
    """generic-5axis-sim on the lean CSP mapping (hobsync-cia402-csp): per axis an 8-byte RPDO
    and a 6-byte TPDO every cycle, a 7-byte on_change RPDO (controlword, mode, 0x6085)
    refreshed every 50th cycle, a 7-byte TPDO every 10th SYNC, heartbeats every 100 ms."""
    machine = load_machine(builtin_dir("machines") / "generic-5axis-sim.toml")
    assert {a.drive for a in machine.axes.values()} == {
        str(builtin_dir("drives") / "hobsync-cia402-csp.toml")
    }
    (b2,) = bus_loads(machine)
    (b1,) = bus_loads(machine, cycle_s=0.001)
    hb_2ms = frame_bits(1) / 50  # a 1-byte heartbeat every 100 ms = every 50th 2 ms cycle
    per_axis = frame_bits(8) + frame_bits(7) / 50 + frame_bits(6) + frame_bits(7) / 10 + hb_2ms
    assert b2.bits_per_cycle_worst == pytest.approx(frame_bits(0) + 5 * per_axis + hb_2ms, rel=1e-12)
    assert b2.axes == 5 and b2.fits and b2.load_worst <= MAX_LOAD
    assert not b1.fits and b1.load_worst > 1.0  # 1 ms: more bits than the bus carries
    assert main(["busload", "generic-5axis-sim"]) == 0
    assert "yes" in capsys.readouterr().out
    assert main(["busload", "generic-5axis-sim", "--cycle-ms", "1"]) == 1


def test_the_full_mapping_does_not_fit_five_axes_at_2_ms(tmp_path: Path) -> None:
    """hobsync-cia402 (CSV/PV too: 4 PDOs per axis every cycle) stays shipped, for fewer axes."""
    m = (builtin_dir("machines") / "generic-5axis-sim.toml").read_text()
    path = tmp_path / "full.toml"
    path.write_text(re.sub(r'drive = "[^"]*"', 'drive = "hobsync-cia402"', m))
    (b,) = bus_loads(load_machine(path))
    assert b.axes == 5 and not b.fits and b.load_worst > 1.2


def test_pdo_rates_of_the_model() -> None:
    lean = load_drive_profile(builtin_dir("drives") / "hobsync-cia402-csp.toml")
    rates = {p.label: pdo_frames_per_cycle(p) for p in (*lean.rpdos, *lean.tpdos)}
    assert rates == {"RPDO1": 1.0, "RPDO2": 1 / 50, "TPDO1": 1.0, "TPDO2": 1 / 10}
