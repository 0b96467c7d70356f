"""The fault matrix on the embedded CiA 402 simulators (tests/helpers/fault_matrix.py):
every fault kind of ``hobsync run --fault`` and every CAN scenario found by injecting rogue
frames on a running job's bus.  Each case must keep the stop invariants, read from the
record: no release of the coupling while X is inside the blank, the sync error inside the
retract window while X is inside the blank (as recorded, and as it truly was from the
simulated drives' own positions), X back at clearance when its drive is alive, and a
complete record."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.fault_matrix import CASES, run_case
from tests.helpers.runtime import DATA


@pytest.mark.parametrize(("case", "specs", "lost_axis"), CASES, ids=[c[0] for c in CASES])
def test_fault_keeps_the_stop_invariants(
    case: str, specs: list[str], lost_axis: str | None, tmp_path: Path
) -> None:
    out = run_case(specs, tmp_path, DATA)
    injected = [e for e in out.events if e["kind"] == "fault_injected"]
    assert len(injected) == len(specs), f"{case}: injected {injected}"
    assert out.stop_reason, f"{case}: the fault did not stop the machine"
    assert not out.stop_reason.startswith("internal"), f"{case}: {out.stop_reason}"
    assert out.released_in_blank == 0, (
        f"{case}: coupling released in {out.released_in_blank} rows inside the blank"
    )
    window = out.retract_um
    for what, worst in (("recorded", out.max_error_in_blank_um), ("true", out.true_error_in_blank_um)):
        assert worst <= window, (
            f"{case}: {what} sync error {worst:.1f} µm inside the blank (window {window} µm)"
        )
    if lost_axis != "X":
        assert out.x_end_mm >= out.x_clear_mm - 0.01, (
            f"{case}: X ended at {out.x_end_mm:.3f} mm, not at clearance"
        )
    assert out.complete, f"{case}: the record is not complete"
