"""The web HMI in a real browser: Debian's Chromium driven by Playwright, against
``hobsync serve`` as its own process on a loopback port.

What the operator and the integrator do on it: start the quick job from the jobs page and
confirm its prompts in the modal, watch the progress and the sync error change, feed hold
and resume, stop with the keyboard; edit a gear in the schema-generated form with a bad
value (the server's problem next to the field, nothing saved), fix it and save; open a
record's inspection report.  Profile text is shown as text, never as markup.  A service
with a token asks for it and then works.

Each page is photographed at 1024x600 into :data:`SHOTS` (``HOBSYNC_SCREENSHOTS`` or
``build/hmi-screenshots``).  Chromium always runs under timeouts: its launch, every wait,
and a watchdog that closes the browser if a test hangs.
"""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path

import pytest

from tests.helpers.service import ROOT, start_service

playwright_sync = pytest.importorskip("playwright.sync_api")

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI needs Debian's chromium for the HMI tests (.ci/run installs it)")
    pytest.skip("no system chromium (apt-get install chromium)", allow_module_level=True)

SHOTS = Path(os.environ.get("HOBSYNC_SCREENSHOTS", ROOT / "build" / "hmi-screenshots"))
PANEL = {"width": 1024, "height": 600}
TIMEOUT_LAUNCH_MS = 60_000
TIMEOUT_STEP_MS = 30_000  #: any one wait in a page
TIMEOUT_JOB_MS = 180_000  #: the quick job from cycle start to its end (paced to the wall clock)
TIMEOUT_BROWSER_S = 600.0  #: the watchdog: a browser still open after this is closed


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("hmi")
    (tmp / "records").mkdir()
    s = start_service("--records", str(tmp / "records"), "--profiles", str(tmp / "local"))
    s.local = tmp / "local"  # type: ignore[attr-defined]
    yield s
    assert s.stop() == 0


@pytest.fixture(scope="module")
def browser():
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"],
            timeout=TIMEOUT_LAUNCH_MS,
        )
        watchdog = threading.Timer(TIMEOUT_BROWSER_S, b.close)
        watchdog.daemon = True
        watchdog.start()
        try:
            yield b
        finally:
            watchdog.cancel()
            b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport=PANEL)
    pg = context.new_page()
    pg.set_default_timeout(TIMEOUT_STEP_MS)
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    yield pg
    context.close()
    assert not errors, f"JavaScript errors in the page: {errors}"


def _shot(pg, name: str) -> Path:
    SHOTS.mkdir(parents=True, exist_ok=True)
    out = SHOTS / f"{name}.png"
    pg.screenshot(path=str(out))
    assert out.stat().st_size > 10_000, "an empty screenshot"
    return out


def _state(pg) -> str:
    return pg.text_content("#m-state") or ""


def _wait_state(pg, *states: str, timeout_ms: int = TIMEOUT_STEP_MS) -> None:
    pg.wait_for_function(
        "states => states.includes(document.querySelector('#m-state').textContent)",
        arg=list(states),
        timeout=timeout_ms,
    )


def _confirm_prompts_until_running(pg) -> list[str]:
    """Confirm each prompt in the modal as it comes, until the job runs its cut."""
    kinds: list[str] = []
    pg.wait_for_function(
        "() => document.querySelector('#prompt-dialog').open || "
        "document.querySelector('#m-state').textContent === 'running'",
        timeout=TIMEOUT_STEP_MS * 2,
    )
    while True:
        pg.wait_for_function(
            "() => document.querySelector('#prompt-dialog').open || "
            "(document.querySelector('#m-state').textContent === 'running' && "
            "document.querySelector('#m-cut').textContent !== '—')",
            timeout=TIMEOUT_STEP_MS * 2,
        )
        if not pg.evaluate("document.querySelector('#prompt-dialog').open"):
            return kinds
        kind = pg.get_attribute("#prompt-dialog", "data-kind") or ""
        assert pg.text_content("#prompt-text"), "a prompt without its text"
        kinds.append(kind)
        assert _state(pg) == "awaiting"
        assert pg.is_disabled("#b-start") and pg.is_disabled("#b-hold")
        if len(kinds) == 1:
            _shot(pg, "prompt")
        pg.click("#prompt-confirm")
        pg.wait_for_function(
            "kind => !document.querySelector('#prompt-dialog').open || "
            "document.querySelector('#prompt-dialog').dataset.kind !== kind",
            arg=kind,
        )


def test_machine_page_runs_the_quick_job_with_hold_resume_and_prompts(svc, page) -> None:
    pg = page
    pg.goto(f"{svc.url}/#/jobs/example-quick")
    pg.wait_for_selector("#j-geometry")
    pg.click("#j-start")
    pg.wait_for_url("**/#/machine")
    kinds = _confirm_prompts_until_running(pg)
    assert kinds == ["tool_change", "swivel"], kinds
    assert svc.status()["prompt"] is None
    # the cut runs: progress and sync error move, the buttons follow the state
    pg.wait_for_function("() => parseInt(document.querySelector('#m-pass-pct').textContent) >= 1")
    first = (pg.text_content("#m-pass-pct"), pg.text_content("#m-sync"), pg.text_content("#m-time_left"))
    assert pg.text_content("#m-coupled") == "coupled"
    assert pg.is_enabled("#b-hold") and pg.is_enabled("#b-stop")
    assert pg.is_disabled("#b-start") and pg.is_disabled("#b-resume")
    pg.wait_for_function(
        "p => parseInt(document.querySelector('#m-pass-pct').textContent) >= p + 3",
        arg=int(first[0].rstrip(" %")),
    )
    later = (pg.text_content("#m-pass-pct"), pg.text_content("#m-sync"), pg.text_content("#m-time_left"))
    assert later[0] != first[0] and later[2] != first[2]
    # the live sync error is a number of the cut (the coupling is engaged: it varies)
    syncs = {pg.text_content("#m-sync") for _ in range(10) if pg.wait_for_timeout(100) is None}
    assert len(syncs | {first[1], later[1]}) > 1, syncs
    assert all(abs(float(s)) < 5.0 for s in syncs)
    _shot(pg, "machine")
    # feed hold: the state changes, resume is offered; resume goes on
    pg.click("#b-hold")
    _wait_state(pg, "hold")
    assert pg.is_enabled("#b-resume") and pg.is_disabled("#b-hold")
    held_at = pg.text_content("#m-pass-pct")
    pg.wait_for_timeout(1000)
    assert pg.text_content("#m-pass-pct") == held_at, "the pass went on in feed hold"
    assert svc.status()["state"] == "hold"
    pg.click("#b-resume")
    _wait_state(pg, "running")
    # the job ends: the machine is ready again and the part is recorded
    _wait_state(pg, "ready", timeout_ms=TIMEOUT_JOB_MS)
    result = svc.status()["last_result"]
    assert result["completed"] is True, result


def test_escape_stops_the_machine(svc, page) -> None:
    pg = page
    pg.goto(f"{svc.url}/#/machine")
    pg.wait_for_function("() => document.querySelector('#link').textContent === 'online'")
    assert svc.post("/api/job", {"job": "example-quick"}).status_code == 200
    pg.wait_for_function("() => !document.querySelector('#b-start').disabled")
    pg.click("#b-start")
    _confirm_prompts_until_running(pg)
    pg.keyboard.press("Escape")
    _wait_state(pg, "stopping", "ready")
    _wait_state(pg, "ready", timeout_ms=TIMEOUT_JOB_MS)
    result = svc.status()["last_result"]
    assert result["completed"] is False and "operator" in (result["stop_reason"] or ""), result


def test_gear_form_shows_the_server_error_then_saves(svc, page) -> None:
    pg = page
    local_gear = svc.local / "gears" / "quick-gear.toml"
    pg.goto(f"{svc.url}/#/jobs/example-quick")
    pg.click("#tab-gear")
    pg.wait_for_selector("#p-save")
    # the gear extends another: its own keys filled in, the inherited ones shown as such
    assert pg.input_value("[name='gear.face_width_mm']") == "6"
    assert pg.input_value("[name='gear.teeth']") == ""
    assert pg.get_attribute("[name='gear.teeth']", "placeholder") == "inherited: 30"
    pg.fill("#p-name", "quick-gear")
    pg.fill("[name='gear.normal_module_mm']", "-2")
    pg.click("#p-save")
    error = pg.locator("[data-key='gear.normal_module_mm'] .field-error")
    error.wait_for()
    pg.wait_for_function(
        "() => document.querySelector(\"[data-key='gear.normal_module_mm'] .field-error\").textContent !== ''"
    )
    assert "must be in [0.05, 100]" in error.text_content()
    assert "not saved" in pg.text_content("#p-status")
    assert svc.get("/api/profiles/gear/quick-gear").status_code == 404
    assert not local_gear.exists()
    pg.locator("[data-key='gear.normal_module_mm']").scroll_into_view_if_needed()
    _shot(pg, "jobs-form-error")
    # a value that is not a number at all is caught before anything is sent
    pg.fill("[name='gear.teeth']", "thirty")
    pg.click("#p-save")
    pg.wait_for_function(
        "() => document.querySelector(\"[data-key='gear.teeth'] .field-error\")"
        ".textContent.includes('integer')"
    )
    assert not local_gear.exists()
    # fixed: saved to the local profile folder, and a second save replaces it (its ETag)
    pg.fill("[name='gear.teeth']", "31")
    pg.fill("[name='gear.normal_module_mm']", "2.5")
    pg.click("#p-save")
    pg.wait_for_function("() => document.querySelector('#p-status').textContent.startsWith('saved')")
    assert error.text_content() == ""
    doc = svc.get("/api/profiles/gear/quick-gear").json()
    assert doc["source"] == "local" and doc["data"]["gear"]["normal_module_mm"] == 2.5
    assert doc["data"]["gear"]["teeth"] == 31 and local_gear.is_file()
    pg.fill("[name='gear.face_width_mm']", "7")
    pg.click("#p-save")
    pg.wait_for_function(
        "() => document.querySelector('#p-status').textContent.includes('saved: gear quick-gear')"
    )
    assert svc.get("/api/profiles/gear/quick-gear").json()["data"]["gear"]["face_width_mm"] == 7
    # someone else saves in between: the next save is refused, nothing is lost
    other = svc.get("/api/profiles/gear/quick-gear")
    svc.client.put(
        f"{svc.url}/api/profiles/gear/quick-gear",
        json={"data": {**other.json()["data"], "gear": {**other.json()["data"]["gear"], "name": "theirs"}}},
        headers={"If-Match": other.headers["etag"]},
    ).raise_for_status()
    pg.fill("[name='gear.face_width_mm']", "8")
    pg.click("#p-save")
    pg.wait_for_function("() => document.querySelector('#p-status').textContent.includes('reload')")
    assert svc.get("/api/profiles/gear/quick-gear").json()["data"]["gear"]["name"] == "theirs"


def test_jobs_page_shows_the_setup_sheet(svc, page) -> None:
    pg = page
    pg.goto(f"{svc.url}/#/jobs")
    pg.click("text=example-quick")
    pg.wait_for_selector("#j-cutting")
    sheet = svc.get("/api/jobs/example-quick/sheet").json()
    geometry = pg.text_content("#j-geometry")
    assert sheet["setup"]["ratio"]["exact"] in geometry and "-1/30" in geometry
    cutting = pg.text_content("#j-cutting")
    assert "30.000" in cutting and "60.0" in cutting, cutting  # table rpm, Z feed mm/min
    assert "40 s" in pg.text_content("#j-times")  # 39.6 s of axial pass
    assert pg.locator("#j-warnings li").count() == 0
    _shot(pg, "jobs")
    # a 2-start hob on 30 teeth: the shop is told there is no hunting tooth
    pg.goto(f"{svc.url}/#/jobs/example-diagonal-crowned")
    pg.wait_for_selector("#j-warnings li")
    assert "no hunting tooth" in pg.text_content("#j-warnings")


def _completed_records(svc) -> list[str]:
    records = svc.get("/api/records").json()["records"]
    return [r["name"] for r in records if (r.get("result") or {}).get("completed") and not r["dry_run"]]


def test_records_page_opens_the_inspection_report(svc, page) -> None:
    completed = _completed_records(svc)
    if not completed:  # this test alone: cut one gear through the API first
        assert svc.post("/api/job", {"job": "example-quick"}).status_code == 200
        svc.wait(lambda s: s["job"] is not None and s["state"] in ("idle", "ready"))
        assert svc.post("/api/cycle/start", {"unattended": True}).status_code == 200
        svc.wait(
            lambda s: s["last_result"] is not None and s["state"] == "ready", timeout_s=TIMEOUT_JOB_MS / 1e3
        )
        completed = _completed_records(svc)
    pg = page
    pg.goto(f"{svc.url}/#/records")
    pg.click(f"#r-list a:text-is('{completed[0]}')")
    pg.wait_for_function(
        "() => document.querySelector('#r-class') && "
        "document.querySelector('#r-class').textContent.startsWith('ISO 1328-1:2013 class')",
        timeout=TIMEOUT_JOB_MS,
    )
    pg.wait_for_function(
        "() => { const i = document.querySelector('#r-inspection'); "
        "return i && i.complete && i.naturalWidth > 800; }",
        timeout=TIMEOUT_JOB_MS,
    )
    detail = svc.get(f"/api/records/{completed[0]}").json()
    overall = detail["inspection"]["iso1328_2013"]["overall_class"]
    assert pg.text_content("#r-class") == f"ISO 1328-1:2013 class {overall}"
    classes = pg.text_content("#r-classes")
    assert "f_pt" in classes and "F_r" in classes
    f_pt_row = pg.locator("#r-classes tr", has_text="f_pt").first.locator("td")
    worst = detail["inspection"]["summary"]["worst"]["f_pt"]
    assert f_pt_row.nth(0).text_content() == f"{worst:.2f}"  # measured
    tol = detail["inspection"]["iso1328_2013"]["tolerances_of_overall_class_um"]["f_pT"]
    assert f_pt_row.nth(2).text_content() == f"{tol:.1f}"  # the tolerance of the overall class
    pg.wait_for_function(
        "() => { const i = document.querySelector('#r-motion'); return i && i.naturalWidth > 0; }"
    )
    _shot(pg, "record")
    pg.goto(f"{svc.url}/#/records")
    pg.wait_for_selector("#r-list a")
    _shot(pg, "records")


def test_profile_text_is_shown_as_text(svc, page) -> None:
    markup = '<img src=x onerror="window.__pwned=1"><script>window.__pwned=2</script>'
    job = {
        "job": {
            "name": markup,
            "gear": "helical-rh-m2-z30-b20-f6",
            "hob": "hob-m2-1start-rh",
            "machine": "generic-5axis-sim",
        },
        "cuts": [{"name": markup, "depth_mm": 4.5, "feed_mm_per_rev": 2.0, "hob_speed_rpm": 900.0}],
    }
    assert svc.put("/api/profiles/job/markup", {"data": job}).status_code == 200
    pg = page
    pg.goto(f"{svc.url}/#/jobs/markup")
    pg.wait_for_selector("#j-cutting")
    assert markup in pg.text_content("#j-title")
    assert markup in pg.text_content("#j-cutting")
    pg.click("#tab-job")
    pg.wait_for_selector("[name='job.name']")
    assert pg.input_value("[name='job.name']") == markup
    assert pg.evaluate("window.__pwned") is None
    assert pg.locator("#page img").count() == 0


def test_a_service_with_a_token_asks_for_it(tmp_path, browser) -> None:
    token = "hmi-test-token-0123456789"
    (tmp_path / "token").write_text(token + "\n")
    s = start_service("--records", str(tmp_path), "--token-file", str(tmp_path / "token"), token=token)
    try:
        assert s.client.get(s.url + "/api/status", headers={"Authorization": ""}).status_code == 401
        context = browser.new_context(viewport=PANEL)
        pg = context.new_page()
        pg.set_default_timeout(TIMEOUT_STEP_MS)
        pg.goto(f"{s.url}/#/machine")
        pg.wait_for_selector("#token-dialog[open]")
        pg.fill("#token-input", "wrong-token-wrong-token")
        pg.click("#token-form button")
        pg.wait_for_function(  # asked again
            "() => document.querySelector('#token-error').textContent.includes('refused') && "
            "document.querySelector('#token-dialog').open"
        )
        pg.fill("#token-input", token)
        pg.click("#token-form button")
        pg.wait_for_function("() => document.querySelector('#link').textContent === 'online'")
        pg.wait_for_function("() => document.querySelector('#m-state').textContent === 'idle'")
        context.close()
    finally:
        assert s.stop() == 0
