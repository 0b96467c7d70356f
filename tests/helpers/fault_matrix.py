"""The fault matrix: each fault injected mid-cut into the embedded simulators (through
``--fault`` specs, ``RunOptions.faults``), and the invariants every one must keep, read
from the run's record alone:

* the coupling is never released while X is inside the blank (``act_X < x_touch``);
* the sync error stays inside the retract window while X is inside the blank, both as the
  record has it (the master's view: estimated positions where a drive's data was lost) and
  as it truly was (from the simulated drives' own positions, read every cycle by a hook:
  what the gear would have got);
* X ends at clearance when its drive is alive;
* the record is complete: it ends within 0.1 s of the run's end with the ``end`` event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hobsync.controller.runtime.faults import parse_faults
from tests.helpers.runtime import run

JOB = "helical-rh-single.toml"
TWO_PI = 2 * math.pi
#: (case id, --fault specs, the axis whose drive is lost for good, or None)
CASES: list[tuple[str, list[str], str | None]] = [
    ("malformed-rpdo1-B", ["short-pdo:node=1,pdo=rpdo1@cut:0.4"], None),
    ("malformed-rpdo2-C", ["short-pdo:node=2,pdo=rpdo2@cut:0.4"], None),
    ("malformed-tpdo1-Z", ["short-pdo:node=5,pdo=tpdo1@cut:0.4"], None),
    ("nmt-stop-Z", ["nmt:command=stop,node=5@cut:0.4"], None),
    ("nmt-stop-C", ["nmt:command=stop,node=2@cut:0.4"], None),
    ("nmt-preop-all", ["nmt:command=preop,node=all@cut:0.4"], "X"),
    ("nmt-reset-B", ["nmt:command=reset,node=1@cut:0.4"], None),
    ("nmt-reset-comm-C", ["nmt:command=reset-comm,node=2@cut:0.4"], None),
    ("nmt-reset-X", ["nmt:command=reset,node=3@cut:0.4"], "X"),
    ("emcy-garbage-B", ["emcy-garbage:node=1@cut:0.4"], None),
    ("emcy-garbage-C", ["emcy-garbage:node=2@cut:0.4"], None),
    ("emcy-unknown-code-C", ["drive-fault:node=2,code=0xF0F0@cut:0.4"], None),
    ("drive-fault-B", ["drive-fault:node=1@cut:0.4"], None),
    ("drive-fault-C", ["drive-fault:node=2,code=0x8611@cut:0.4"], None),
    ("double-fault-B+C", ["drive-fault:node=1+2@cut:0.4"], None),
    ("drive-fault-X", ["drive-fault:node=3@cut:0.4"], "X"),
    ("foreign-sync", ["foreign-sync:count=3@cut:0.4"], None),
    ("heartbeat-stop-Z", ["heartbeat-stop:node=5@cut:0.4"], None),
    ("bus-off-Z", ["bus-off:node=5,ms=300@cut:0.4"], None),
    ("drop-frames-C", ["drop-frames:node=2,count=8@cut:0.4"], None),
    ("stall-40ms", ["stall:ms=40@cut:0.4"], None),
]


@dataclass
class Outcome:
    case: str
    stop_reason: str | None
    max_error_in_blank_um: float  #: largest |sync error| while X was inside the blank (the record)
    true_error_in_blank_um: float  #: the same from the simulated drives' own positions
    released_in_blank: int  #: rows with X inside the blank and the coupling released
    x_end_mm: float
    x_clear_mm: float
    retract_um: float
    complete: bool
    arrays: dict[str, np.ndarray]
    events: list[dict[str, Any]]


class TrueError:
    """A hook: the sync error of the simulated drives' own positions (the truth, whatever
    the master sees), every cycle once the fault was injected, while X is inside the blank."""

    def __init__(self) -> None:
        self.offsets: dict[str, float] | None = None
        self.max_in_blank_um = 0.0
        self.series: list[tuple[float, float]] = []  #: (t, true error µm) inside the blank

    def __call__(self, r: Any, _cycle: Any) -> None:
        ctx = r.ctx
        if ctx is None or r.faults.pending or ctx.coupling.state.value == 0:
            return
        if ctx.axes["X"].act >= r.plan.x_touch:
            return
        nodes = r.rt.sim_nodes
        letters = [x for x in ("B", "C", "Y", "Z") if x in ctx.axes]
        # every drive model at one instant: a node stepping on its own clock may be a period
        # ahead of the nodes stepped by SYNC
        t_ref = min(nodes[x].model.time_ns for x in letters)
        model = {}
        for x in letters:
            m = nodes[x].model
            dt_s = (m.time_ns - t_ref) * 1e-9
            counts_per_rad = m.params.counts_per_rev / TWO_PI
            model[x] = m.position_exact_counts - m.velocity_exact_rad_s * dt_s * counts_per_rad
        if self.offsets is None:  # the first cycle after the injection: the data is fresh
            self.offsets = {x: ctx.axes[x].act_counts - model[x] for x in letters}
        true = {x: model[x] + self.offsets[x] for x in letters}
        err = ctx.coupling.error_counts(true["C"], true["B"], true.get("Y", 0.0), true["Z"])
        um = abs(err / ctx.axes["C"].per_unit) * ctx.monitors.um_per_table_deg()
        self.series.append((ctx.t, um))
        self.max_in_blank_um = max(self.max_in_blank_um, um)


def run_case(specs: list[str], tmp_path: Path, data: Path) -> Outcome:
    truth = TrueError()
    run_case.last_truth = truth  # type: ignore[attr-defined]
    res, runner, arrays, meta, events = run(
        data / JOB, tmp_path, options={"faults": parse_faults(specs)}, name="fault", hooks=[truth]
    )
    x = arrays["act_X"]
    known = np.isfinite(x)
    inside = known & (x < meta["x_touch_mm"])
    coupled = arrays["coupling"] != 0
    err = np.abs(arrays["sync_error_um"])
    t = arrays["t_s"]
    complete = bool(events and events[-1]["kind"] == "end" and t.size and t[-1] >= res.time_s - 0.1 - 0.01)
    return Outcome(
        ",".join(specs),
        res.stop_reason,
        float(err[inside].max()) if inside.any() else 0.0,
        truth.max_in_blank_um,
        int((inside & ~coupled).sum()),
        float(x[known][-1]),
        float(meta["x_clear_mm"]),
        float(runner.ctx.monitors.retract_um),
        complete,
        arrays,
        events,
    )
