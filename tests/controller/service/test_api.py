"""The control API against the real service: ``hobsync serve`` as its own process on a
loopback port, talked to with httpx (a stock client).  The machine is the runtime tests'
simulated 5-axis machine, on the simulated clock paced to the wall clock (the service's
default): a short spur job takes about 8 s.

Every endpoint; illegal commands (409 with the reason), malformed bodies (400), the
token (401, and nothing happens), SSE delivery at >= 10 Hz, and the part loop of N = 3
with its prompts confirmed through the API.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from hobsync.controller.record.format import PHASE_CODES
from hobsync.controller.record.recorder import load
from tests.helpers.runtime import DATA
from tests.helpers.service import ROOT, start_service

MACHINE = DATA / "test-5axis-sim.toml"
SHIFT_MM = 2.0
PARTS = 3


def _jobs(tmp: Path) -> Path:
    """A local jobs folder: the part loop, a job that does not validate, one for another machine."""
    d = tmp / "jobs"
    d.mkdir()
    (d / "loop3.toml").write_text(
        f'[job]\nextends = "{DATA / "spur.toml"}"\nname = "loop of three"\n'
        f"parts = {PARTS}\nshift_between_parts_mm = {SHIFT_MM}\n",
        encoding="utf-8",
    )
    (d / "bad.toml").write_text(
        f'[job]\nextends = "{DATA / "spur.toml"}"\nname = "bad"\nparts = 0\nclearance_mm = -1.0\n',
        encoding="utf-8",
    )
    (d / "other.toml").write_text('[job]\nextends = "example-quick"\n', encoding="utf-8")
    return d


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("svc")
    records = tmp / "records"
    records.mkdir()
    s = start_service("--machine", str(MACHINE), "--records", str(records), "--jobs", str(_jobs(tmp)))
    s.records = records  # type: ignore[attr-defined]
    yield s
    assert s.stop() == 0, "".join(s.output)


def test_status_snapshot_has_the_documented_keys(svc) -> None:
    st = svc.status()
    for key in (
        "state", "job", "part", "parts", "cut", "pass_fraction", "coupled", "sync_error_um",
        "sync_error_rms_um", "axes", "overrides", "alarms", "prompt", "time_left_s", "last_result",
    ):  # fmt: skip
        assert key in st, key
    assert st["state"] == "idle" and st["job"] is None
    assert set(st["axes"]) == {"B", "C", "X", "Y", "Z"}
    for axis in st["axes"].values():
        assert set(axis) >= {"position", "velocity", "enabled", "fault"}
    assert st["overrides"] == {"feed": 1.0, "hob": 1.0}


def test_jobs_lists_built_in_and_local(svc) -> None:
    r = svc.get("/api/jobs")
    assert r.status_code == 200
    names = {(j["name"], j["source"] == "built-in") for j in r.json()["jobs"]}
    assert ("example-quick", True) in names and ("loop3", False) in names


def test_the_profile_schemas_are_served(svc) -> None:
    """GET /api/schema/{kind}: the same JSON Schema as ``hobsync schema KIND``; it accepts a
    shipped gear profile with the stock validator."""
    import jsonschema

    from hobsync.controller.config.collector import read_toml
    from hobsync.controller.config.profiles import builtin_dir
    from hobsync.controller.config.schema import schema

    r = svc.get("/api/schema/gear")
    assert r.status_code == 200 and r.json() == schema("gear")
    jsonschema.Draft202012Validator(r.json()).validate(read_toml(builtin_dir("gears") / "spur-m2-z30.toml"))
    r = svc.get("/api/schema/nope")
    assert r.status_code == 404 and "kinds: gear, hob, machine, job" in r.json()["error"]


def test_illegal_commands_are_409_with_the_reason(svc) -> None:
    for path in ("/api/cycle/hold", "/api/cycle/resume", "/api/reset", "/api/home", "/api/cycle/start"):
        r = svc.post(path)
        assert r.status_code == 409, (path, r.text)
        assert r.json()["error"] and r.json()["state"] == "idle"
    r = svc.post("/api/confirm", {"id": "p1"})
    assert r.status_code == 409 and "confirm refused in state idle" in r.json()["error"]
    r = svc.post("/api/jog", {"axis": "Z", "distance_mm": 1.0})
    assert r.status_code == 409 and "load a job first" in r.json()["error"]
    assert svc.status()["state"] == "idle"  # nothing happened


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("post", "/api/job", b"{not json"),
        ("post", "/api/job", {}),
        ("post", "/api/job", {"job": 3}),
        ("post", "/api/job", {"job": "loop3", "extra": 1}),
        ("post", "/api/confirm", {"id": None}),
        ("put", "/api/overrides", {"feed": "fast"}),
        ("put", "/api/overrides", {}),
        ("post", "/api/jog", {"axis": "W", "distance_mm": 1.0}),
        ("post", "/api/jog", {"axis": "Z", "distance_deg": 1.0}),
        ("post", "/api/jog", {"axis": "Z", "distance_mm": "1"}),
        ("post", "/api/jog", {"axis": "Z", "distance_mm": 1.0, "velocity_mm_per_s": 1.0}),
        ("post", "/api/jog", {"axis": "A", "velocity_mm_per_s": 1.0}),
        ("post", "/api/jog", {"axis": "X"}),
        ("post", "/api/cycle/start", {"unattended": "yes"}),
    ],
)
def test_malformed_bodies_are_400(svc, method: str, path: str, body) -> None:
    kw = (
        {"content": body, "headers": {"content-type": "application/json"}}
        if isinstance(body, bytes)
        else {"json": body}
    )
    r = getattr(svc.client, method)(svc.url + path, **kw)
    assert r.status_code == 400, (path, body, r.status_code, r.text)
    assert r.json()["error"]


def test_a_job_that_does_not_validate_is_422_with_its_problems(svc) -> None:
    r = svc.post("/api/job", {"job": "bad"})
    assert r.status_code == 422
    problems = r.json()["problems"]
    keys = {p["key"] for p in problems}
    assert {"job.parts", "job.clearance_mm"} <= keys
    assert all(p["file"].endswith("bad.toml") and p["rule"] for p in problems)
    r = svc.post("/api/job", {"job": "other"})
    assert r.status_code == 422 and r.json()["problems"][0]["key"] == "job.machine"
    r = svc.post("/api/job", {"job": "no-such-job"})
    assert r.status_code == 422 and "no-such-job" in json.dumps(r.json())
    assert svc.status()["job"] is None


def test_records_404_for_unknown_names(svc) -> None:
    assert svc.get("/api/records").json() == {"records": []}
    for name in ("nothing", "..%2F..%2Fetc%2Fpasswd", ".hidden"):
        assert svc.get(f"/api/records/{name}").status_code == 404


def test_sse_delivers_status_at_10_hz_or_more(svc) -> None:
    """The stream's status events, counted over 3 s of wall time (the service sends 20 Hz)."""
    n, first = 0, None
    with httpx.Client(timeout=10.0) as c, c.stream("GET", svc.url + "/api/events") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        event = None
        for line in r.iter_lines():
            if line.startswith("event:"):
                event = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and event == "status":
                json.loads(line[5:])  # each is a whole snapshot
                n += 1
                first = first or time.monotonic()
                if time.monotonic() - first >= 3.0:
                    break
    rate_hz = (n - 1) / (time.monotonic() - first)
    assert rate_hz >= 10.0, rate_hz


def test_part_loop_of_three_through_the_api(svc) -> None:
    """Load, cycle start, every prompt confirmed through the API; at each load prompt the
    hob stands, X is out and the table uncoupled; the counter, the shift per part, one
    record per part with its cycle time."""
    assert svc.post("/api/job", {"job": "loop3"}).status_code == 200
    svc.wait(lambda s: s["job"] == "loop of three" and s["state"] in ("idle", "ready"))
    r = svc.post("/api/cycle/start")
    assert r.status_code == 200, r.text
    base = r.json()["record"]
    prompts: list[dict] = []
    parts_seen: set[int] = set()
    t_end = time.monotonic() + 180.0
    while time.monotonic() < t_end:
        st = svc.status()
        if st["state"] == "running":
            parts_seen.add(st["part"])
        if st["state"] == "awaiting":
            p = st["prompt"]
            if not prompts or prompts[-1]["id"] != p["id"]:
                prompts.append({**p, "status": st})
                if p["kind"] == "load_part":
                    assert r.status_code == 200
                    assert st["coupled"] is False
                    assert abs(st["axes"]["B"]["velocity"]) < 1.0, "the hob turns at the load prompt"
                    assert st["axes"]["X"]["position"] >= 63.9, "X is not out"
                    # nothing moves until confirm: a second look a moment later
                    time.sleep(0.3)
                    again = svc.status()
                    assert again["state"] == "awaiting" and again["prompt"]["id"] == p["id"]
                    assert again["axes"]["Z"]["position"] == pytest.approx(
                        st["axes"]["Z"]["position"], abs=1e-3
                    )
                assert svc.post("/api/confirm", {"id": "nope"}).status_code == 409
                assert svc.post("/api/confirm", {"id": p["id"]}).status_code == 200
        if st["last_result"] is not None and st["state"] in ("ready", "idle"):
            break
        time.sleep(0.05)
    else:
        raise AssertionError(f"the loop did not end: {st}")
    kinds = [p["kind"] for p in prompts]
    assert kinds == ["tool_change", "swivel", "load_part", "load_part"], kinds
    assert [p["values"].get("part") for p in prompts[2:]] == [2, 3]
    assert parts_seen == {1, 2, 3}
    result = st["last_result"]
    assert result["completed"] is True and len(result["part_times_s"]) == PARTS
    assert all(3.0 < t < 30.0 for t in result["part_times_s"])
    # one record per part, listed and detailed by the API
    listed = {r["name"] for r in svc.get("/api/records").json()["records"]}
    names = [f"{base}-part{k}" for k in (1, 2, 3)]
    assert set(names) <= listed
    for k, name in enumerate(names):
        d = svc.get(f"/api/records/{name}")
        assert d.status_code == 200, d.text
        detail = d.json()
        assert detail["result"]["completed"] is True and detail["result"]["part"] == k + 1
        assert detail["result"]["cycle_time_s"] == pytest.approx(result["part_times_s"][k])
        assert detail["summary"]["cutting"]["max_um"] < 2.0
        arrays, _, _ = load(svc.records / f"{name}.npz")
        cut = arrays["phase"] == PHASE_CODES["cut"]
        # the hob shift per part: Y during the cut
        assert np.unique(np.round(arrays["act_Y"][cut], 2)).tolist() == [
            pytest.approx(k * SHIFT_MM, abs=0.01)
        ]
        assert set(np.unique(arrays["part"])) == {k + 1}


def test_overrides_and_jog_through_the_api(svc) -> None:
    """After the loop the machine is ready: a jog moves X, the override is taken."""
    svc.wait(lambda s: s["state"] == "ready")
    x0 = svc.status()["axes"]["X"]["position"]
    r = svc.post("/api/jog", {"axis": "X", "distance_mm": 1.5})
    assert r.status_code == 200, r.text
    st = svc.wait(
        lambda s: (
            abs(s["axes"]["X"]["position"] - (x0 + 1.5)) < 2e-3 and abs(s["axes"]["X"]["velocity"]) < 1e-3
        )
    )
    assert st["state"] == "ready"
    r = svc.post("/api/jog", {"axis": "X", "distance_mm": -30.0})
    assert r.status_code == 409 and "enter the blank" in r.json()["error"]
    # a velocity jog runs while repeated (the HMI's held key), stops on velocity 0
    x1 = st["axes"]["X"]["position"]
    key = {"axis": "X", "velocity_mm_per_s": 4.0}

    def held(s: dict) -> bool:  # the key repeats while the HMI waits for the axis to run
        r = svc.post("/api/jog", key)
        assert r.status_code == 200 or "being enabled" in r.json()["error"], r.text
        return abs(s["axes"]["X"]["velocity"] - 4.0) < 0.05

    svc.wait(held)
    assert svc.post("/api/jog", {"axis": "X", "velocity_mm_per_s": 0}).status_code == 200
    st = svc.wait(lambda s: abs(s["axes"]["X"]["velocity"]) < 1e-3 and s["axes"]["X"]["position"] > x1 + 0.1)
    assert st["state"] == "ready"
    r = svc.put("/api/overrides", {"feed": 0.8})
    assert r.status_code == 200
    svc.wait(lambda s: s["overrides"]["feed"] == 0.8)
    r = svc.put("/api/overrides", {"hob": 2.0})
    assert r.status_code == 400 and "[0.5, 1.2]" in r.json()["error"]
    assert svc.post("/api/home").status_code == 200
    svc.wait(lambda s: s["state"] == "ready", timeout_s=30.0)


def test_token_required_off_loopback_and_enforced(tmp_path: Path) -> None:
    """Without a token file a non-loopback address is refused before anything opens (exit 2);
    with a token every request without it is 401 and changes nothing."""
    serve = [sys.executable, "-m", "hobsync.controller", "serve", "--machine", str(MACHINE)]
    out = subprocess.run(
        [*serve, "--listen", "0.0.0.0:0"], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "needs a token file" in out.stderr and "Traceback" not in out.stderr
    token = "s3cret-token-for-the-test"
    (tmp_path / "token").write_text(token + "\n", encoding="utf-8")
    (tmp_path / "short").write_text("abc\n", encoding="utf-8")
    bad = subprocess.run(
        [*serve, "--token-file", str(tmp_path / "short")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "at least 16" in bad.stderr
    s = start_service(
        "--machine",
        str(MACHINE),
        "--records",
        str(tmp_path),
        "--token-file",
        str(tmp_path / "token"),
        token=token,
    )
    try:
        plain = httpx.Client(timeout=10.0)
        for method, path, body in (
            ("get", "/api/status", None),
            ("post", "/api/job", {"job": str(DATA / "spur.toml")}),
            ("post", "/api/estop", None),
        ):
            r = getattr(plain, method)(s.url + path, **({"json": body} if body else {}))
            assert r.status_code == 401
            r = plain.request(method.upper(), s.url + path, headers={"Authorization": "Bearer wrong"})
            assert r.status_code == 401
        plain.close()
        st = s.status()  # with the token
        assert st["job"] is None and st["state"] == "idle"
    finally:
        assert s.stop() == 0
