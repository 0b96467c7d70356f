"""The routes the web HMI adds, against ``hobsync serve`` as its own process: its files
(a fixed set, without the token, with a Content-Security-Policy), the machine's command
table, a job's setup sheet with its cutting data, and the record charts' errors."""

from __future__ import annotations

import math

import pytest

from hobsync.controller.config.profiles import load_machine, resolve_path
from hobsync.controller.control.state import LEGAL
from tests.helpers.service import start_service


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("web")
    s = start_service("--records", str(tmp), "--profiles", str(tmp / "local"))
    yield s
    assert s.stop() == 0


def test_the_page_and_its_files_only(svc) -> None:
    page = svc.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    csp = page.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "default-src 'self'" in csp and "unsafe-inline" not in csp
    assert '<script type="module" src="/ui/main.js">' in page.text
    js = svc.get("/ui/main.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    assert svc.get("/ui/hmi.css").headers["content-type"].startswith("text/css")
    for bad in ("/ui/web_routes.py", "/ui/..%2Fapp.py", "/ui/%2e%2e/app.py", "/ui/nothing.js"):
        r = svc.get(bad)
        assert r.status_code == 404, (bad, r.status_code)
        assert "import" not in r.text


def test_the_page_needs_no_token_but_the_api_does(tmp_path) -> None:
    token = "web-routes-token-0123456789"
    (tmp_path / "t").write_text(token)
    s = start_service("--records", str(tmp_path), "--token-file", str(tmp_path / "t"), token=token)
    try:
        bare = {"Authorization": ""}
        assert s.client.get(s.url + "/", headers=bare).status_code == 200
        assert s.client.get(s.url + "/ui/core.js", headers=bare).status_code == 200
        api = ("/api/machine", "/api/status", "/api/jobs/example-quick/sheet", "/api/records/x/motion.png")
        for path in api:
            assert s.client.get(s.url + path, headers=bare).status_code == 401, path
        assert s.get("/api/machine").status_code == 200
    finally:
        assert s.stop() == 0


def test_the_machine_and_its_command_table(svc) -> None:
    m = svc.get("/api/machine").json()
    machine = load_machine(resolve_path("generic-5axis-sim", "machines"))
    assert m["name"] == machine.name and m["cycle_s"] == machine.cycle_s
    assert m["overrides"] == machine.overrides
    assert {k: v["unit"] for k, v in m["axes"].items()} == {
        k: ("deg" if a.rotary else "mm") for k, a in machine.axes.items()
    }
    assert m["legal"] == {cmd: sorted(s.value for s in states) for cmd, states in LEGAL.items()}
    assert "idle" in m["legal"]["start"] and "running" not in m["legal"]["start"]


def test_the_setup_sheet_and_cutting_data_of_a_job(svc) -> None:
    s = svc.get("/api/jobs/example-quick/sheet").json()
    assert s["setup"]["ratio"]["exact"] == "-1/30" and s["warnings"] == []
    assert s["profiles"]["gear"] == {"kind": "gear", "name": "helical-rh-m2-z30-b20-f6", "source": "built-in"}
    assert s["profiles"]["hob"]["name"] == "hob-m2-1start-rh"
    (cut,) = s["cutting"]["cuts"]
    # by hand: z30 with a 1-start hob at 900 rpm turns the table at 900/30 rpm; 2 mm per
    # table turn is 60 mm/min; the pass is the face plus the approach at both ends
    assert cut["table_rpm"] == pytest.approx(900 / 30)
    assert cut["feed_mm_per_min"] == pytest.approx(2.0 * 30)
    assert cut["cutting_speed_m_per_min"] == pytest.approx(math.pi * 55.0 * 900 / 1000)
    approach = cut["approach_mm"]
    assert cut["z_start_mm"] == pytest.approx(6.0 + approach) and cut["z_end_mm"] == pytest.approx(-approach)
    assert cut["time_s"] == pytest.approx((6.0 + 2 * approach) / (2.0 * 30) * 60)
    assert s["cutting"]["time_total_s"] == pytest.approx(cut["time_s"]) == s["cutting"]["time_per_part_s"]
    # a job that does not validate: every problem, as for a load
    bad = svc.get("/api/jobs/no-such-job/sheet")
    assert bad.status_code == 422 and bad.json()["problems"][0]["rule"].startswith("undefined reference")


def test_record_charts_say_what_is_missing(svc) -> None:
    assert svc.get("/api/records/nothing/inspection.png").status_code == 404
    assert svc.get("/api/records/..%2Fx/motion.png").status_code == 404
    r = svc.get("/api/records/nothing/flank.png")
    assert r.status_code == 404 and "inspection, motion" in r.json()["error"]
