"""The run plot (docs/shop.md "Plots"): panels read back from the matplotlib Figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.record.summary import cut_spans, plot, plot_figure, sync_windows_um
from tests.helpers.runtime import run


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory):
    _res, _runner, arrays, meta, _events = run("spur-two-cuts-phase.toml", tmp_path_factory.mktemp("plot"))
    return arrays, meta


def test_panels_units_shading_and_windows(record) -> None:
    arrays, meta = record
    fig = plot_figure(arrays, title="two cuts", meta=meta)
    axes = fig.get_axes()
    labels = [ax.get_ylabel() for ax in axes]
    assert labels == [
        "position, deg",
        "position, mm",
        "speed, rpm",
        "feed, mm/min",
        "sync error at pitch circle, µm",
    ]
    traces = [{ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith("_")} for ax in axes]
    assert "C" in traces[0] and not traces[0] & {"B", "X", "Y", "Z"}  # rotary only, B's angle left out
    assert {"X", "Z"} <= traces[1] and {"B", "C"} == traces[2] and {"X", "Z"} <= traces[3]
    assert axes[2].get_yscale() == "symlog" and axes[3].get_yscale() == "symlog"
    # the cuts, from the record's phase column, shaded on every panel at the same times
    cutting = arrays["phase"] == PHASE_CODES["cut"]
    runs = int(np.count_nonzero(np.diff(cutting.astype(int)) == 1)) + int(cutting[0])
    assert runs == 2  # two cuts
    spans = cut_spans(arrays)
    t = arrays["t_s"]
    assert spans[0][0] == t[cutting][0] and spans[-1][1] == t[cutting][-1]
    for ax in axes:
        assert len(ax.patches) == 2
        xs = sorted((float(p.get_x()), float(p.get_x() + p.get_width())) for p in ax.patches)  # data x
        assert np.allclose(xs, spans, atol=1e-9)
    # the machine's windows, from the record's meta, at +- their values
    win = sync_windows_um(meta)
    assert win == {
        "fine": meta["machine"]["monitor"]["sync_fine_um"],
        "coarse": meta["machine"]["monitor"]["sync_coarse_um"],
    }
    err = axes[-1]
    levels = sorted(ln.get_ydata()[0] for ln in err.get_lines() if "window" in ln.get_label())
    assert levels == pytest.approx(sorted([win["fine"], -win["fine"], win["coarse"], -win["coarse"]]))
    names = {ln.get_label() for ln in err.get_lines()}
    assert f"fine window ±{win['fine']:g} µm" in names and f"coarse window ±{win['coarse']:g} µm" in names


def test_without_meta_no_windows_and_plot_writes(record, tmp_path: Path) -> None:
    arrays, _meta = record
    fig = plot_figure(arrays, title="x")
    assert not [ln for ln in fig.get_axes()[-1].get_lines() if "window" in ln.get_label()]
    png = tmp_path / "p.png"
    plot(arrays, str(png), title="x")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_plot_cli(tmp_path: Path) -> None:
    """``hobsync run --plot`` writes the PNG (the same figure, saved)."""
    from hobsync.controller.cli import main
    from tests.helpers.runtime import DATA

    png = tmp_path / "run.png"
    args = ["run", str(DATA / "spur.toml"), "--plot", str(png), "--yes", "--record", str(tmp_path / "r")]
    assert main([*args, "--no-inspect"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
