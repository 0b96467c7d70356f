"""``POST /api/measurement`` (docs/shop.md "Quality loop"): the route calls the controller's
``measured``; its answers for a good value, a refused state and a bad body.  The cycle runs
on the simulated clock in the test's thread; the route is called through Starlette's client."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from hobsync.controller.config.profiles import load_job
from hobsync.controller.control.controller import MachineController
from hobsync.controller.runtime.engine import SimClock
from hobsync.controller.service.app import make_app

DATA = Path(__file__).parent / "data"
AIM = 21.5 + (-0.04 - 0.08) / 2


def test_route(tmp_path: Path) -> None:
    job = load_job(DATA / "loop3-target.toml")
    ctl = MachineController(job.machine, SimClock(), record_dir=tmp_path)
    ctl.open()
    try:
        client = TestClient(make_app(ctl, profiles_dir=tmp_path / "p"))
        # no job loaded: refused (409), nothing queued
        r = client.post("/api/measurement", json={"span_mm": AIM})
        assert r.status_code == 409, r.text
        assert ctl.load(job) == []
        ctl.run(until=lambda: ctl.runner is not None and ctl.runner.job is job)
        assert client.post("/api/measurement", json={}).status_code == 400
        assert client.post("/api/measurement", json={"span_mm": "21.4"}).status_code in (400, 422)
        both = {"span_mm": AIM, "over_balls_mm": 65.0}
        assert client.post("/api/measurement", json=both).status_code == 400
        ctl.start(unattended=False, record_path=tmp_path / "rec")

        def at_prompt(kind: str) -> bool:
            p = ctl.runner.ctx.prompt if ctl.runner.ctx is not None else None
            return p is not None and p.kind == kind and ctl.state.value == "awaiting"

        for kind in ("tool_change", "swivel"):
            ctl.run(until=lambda k=kind: at_prompt(k) or ctl.machine_time_s > 200)
            # not at the load prompt: refused with the reason
            r = client.post("/api/measurement", json={"span_mm": AIM})
            assert r.status_code == 409 and "load_part" in r.json()["error"]
            ctl.confirm(ctl.runner.ctx.prompt.id)
        ctl.run(until=lambda: at_prompt("load_part") or ctl.machine_time_s > 300)
        assert at_prompt("load_part")
        # dX -0.73 mm: beyond the limit 0.25 m_n = 0.5 mm
        r = client.post("/api/measurement", json={"span_mm": AIM + 0.5})
        assert r.status_code == 400 and "limit" in r.json()["error"]
        r = client.post("/api/measurement", json={"span_mm": AIM + 0.01})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["dx_mm"] == pytest.approx(-0.01 / (2 * math.sin(math.radians(20.0))), abs=1e-12)
        ctl.run(until=lambda: any(e["kind"] == "measured" for e in ctl.events_since(0)) or ctl.cycles > 10**6)
        assert ctl.runner.infeed_correction_mm == pytest.approx(body["dx_mm"])
        ctl.stop()
        ctl.run(until=lambda: ctl.state.value in ("ready", "idle"))
    finally:
        ctl.close()
