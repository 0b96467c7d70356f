"""The profile API against the real server process on a loopback port: validation before
any write (422, nothing written), atomic writes (no temporary file left, the old file
intact on a refusal), the concurrent-edit conflict (409 on a stale ETag, nothing lost),
path traversal refused (400), built-ins read-only (403), extends chains and cycles."""

from __future__ import annotations

from pathlib import Path

import pytest

from hobsync.controller.config.loader import builtin_dir
from tests.helpers.service import start_service

GEAR = (builtin_dir("gears") / "spur-m2-z30.toml").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("profiles")
    s = start_service("--records", str(tmp), "--profiles", str(tmp / "local"))
    s.local = tmp / "local"  # type: ignore[attr-defined]
    yield s
    assert s.stop() == 0


def _put(svc, kind: str, name: str, body: dict, etag: str | None = None):
    headers = {"If-Match": etag} if etag else {}
    return svc.client.put(f"{svc.url}/api/profiles/{kind}/{name}", json=body, headers=headers)


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


def test_built_ins_are_read_and_read_only(svc) -> None:
    r = svc.get("/api/profiles/gear/spur-m2-z30")
    assert r.status_code == 200
    doc = r.json()
    assert doc["source"] == "built-in" and doc["data"]["gear"]["teeth"] == 30
    assert r.headers["etag"] == doc["etag"]
    assert _put(svc, "gear", "spur-m2-z30", {"text": GEAR}, doc["etag"]).status_code == 403
    assert svc.client.delete(f"{svc.url}/api/profiles/gear/spur-m2-z30").status_code == 403
    names = {p["name"] for p in svc.get("/api/profiles/gear").json()["profiles"]}
    assert "spur-m2-z30" in names
    assert svc.get("/api/profiles/widget/x").status_code == 404
    assert svc.get("/api/profiles/gear/nope").status_code == 404


def test_a_bad_profile_is_422_with_its_problems_and_nothing_is_written(svc) -> None:
    before = _files(svc.local)
    bad = GEAR.replace("teeth = 30", "teeth = -3")
    r = _put(svc, "gear", "mine", {"text": bad})
    assert r.status_code == 422
    problems = r.json()["problems"]
    assert any(p["key"] == "gear.teeth" for p in problems), problems
    assert all(
        p["file"].endswith("gears/mine.toml") and "hobsync-profile-check" not in p["file"] for p in problems
    )
    assert _files(svc.local) == before  # nothing written, no temporary file
    r = _put(svc, "gear", "mine", {"text": GEAR})
    assert r.status_code == 200, r.text
    assert (svc.local / "gears" / "mine.toml").read_text(encoding="utf-8") == GEAR
    assert [n for n in _files(svc.local) if n.endswith(".tmp")] == []
    got = svc.get("/api/profiles/gear/mine").json()
    assert got["source"] == "local" and got["etag"] == r.json()["etag"]


def test_a_concurrent_edit_is_refused_and_nothing_is_lost(svc) -> None:
    r = _put(svc, "gear", "shared", {"text": GEAR})
    assert r.status_code == 200
    etag0 = r.json()["etag"]
    # two editors read the same version; the first saves
    first = GEAR.replace("face_width_mm = 20.0", "face_width_mm = 21.0")
    assert first != GEAR
    r1 = _put(svc, "gear", "shared", {"text": first}, etag0)
    assert r1.status_code == 200
    # the second, with the version it read, is refused with the present ETag
    second = GEAR.replace("face_width_mm = 20.0", "face_width_mm = 22.0")
    r2 = _put(svc, "gear", "shared", {"text": second}, etag0)
    assert r2.status_code == 409 and r2.json()["etag"] == r1.json()["etag"]
    assert (svc.local / "gears" / "shared.toml").read_text(encoding="utf-8") == first  # not lost
    # without If-Match an existing profile is not replaced either
    assert _put(svc, "gear", "shared", {"text": second}).status_code == 409
    # a failed validation leaves the present file as it was
    assert (
        _put(svc, "gear", "shared", {"text": "[gear]\nteeth = 'x'\n"}, r1.json()["etag"]).status_code == 422
    )
    assert (svc.local / "gears" / "shared.toml").read_text(encoding="utf-8") == first
    # delete needs the present version too
    url = f"{svc.url}/api/profiles/gear/shared"
    assert svc.client.delete(url, headers={"If-Match": etag0}).status_code == 409
    assert svc.client.delete(url, headers={"If-Match": r1.json()["etag"]}).status_code == 200
    assert not (svc.local / "gears" / "shared.toml").exists()


@pytest.mark.parametrize("name", ["..", "../evil", "a/b", "..%2F..%2Fevil", "x.toml", ".hidden", "a" * 65])
def test_a_path_as_a_name_is_400_and_nothing_is_written(svc, name: str) -> None:
    before = _files(svc.local.parent)
    r = svc.client.put(f"{svc.url}/api/profiles/gear/{name}", json={"text": GEAR})
    if "/api/profiles/gear/" in r.url.path:  # the name reached the server as a name
        assert r.status_code == 400, (name, r.status_code, r.text)
        assert "no path" in r.json()["error"]
    else:  # the client resolved "../" itself: another route, which writes nothing
        assert r.status_code in (404, 405), (name, r.status_code, r.text)
    assert _files(svc.local.parent) == before
    assert svc.client.get(f"{svc.url}/api/profiles/gear/{name}").status_code in (400, 404, 405)


def test_extends_chains_and_cycles_and_json_data(svc) -> None:
    r = _put(svc, "gear", "base", {"text": GEAR})
    assert r.status_code == 200
    # a child written as JSON data, extending the local base by its file name
    child = {"gear": {"extends": "base.toml", "teeth": 31, "name": "child"}}
    rc = _put(svc, "gear", "child", {"data": child})
    assert rc.status_code == 200, rc.text
    assert svc.get("/api/profiles/gear/child").json()["data"]["gear"]["teeth"] == 31
    # the base may not now extend its child: a cycle, refused, the base unchanged
    cyc = GEAR.replace("[gear]\n", '[gear]\nextends = "child.toml"\n')
    r2 = _put(svc, "gear", "base", {"text": cyc}, r.json()["etag"])
    assert r2.status_code == 422 and any("cycle" in p["rule"] for p in r2.json()["problems"]), r2.text
    assert (svc.local / "gears" / "base.toml").read_text(encoding="utf-8") == GEAR
    # nor be deleted while the child uses it
    rd = svc.client.delete(f"{svc.url}/api/profiles/gear/base", headers={"If-Match": r.json()["etag"]})
    assert rd.status_code == 409 and "gears/child" in rd.json()["error"]
    # one of text or data
    assert _put(svc, "gear", "x", {}).status_code == 400
    assert _put(svc, "gear", "x", {"text": GEAR, "data": child}).status_code == 400


def test_two_simultaneous_saves_of_one_version_one_wins_one_is_told(svc) -> None:
    import threading

    import httpx

    r = _put(svc, "gear", "race", {"text": GEAR})
    etag = r.json()["etag"]
    texts = [GEAR.replace("face_width_mm = 20.0", f"face_width_mm = {w}") for w in (23.0, 24.0)]
    codes: list[int] = []
    go = threading.Barrier(2)

    def save(text: str) -> None:
        with httpx.Client(timeout=30.0) as c:
            go.wait()
            url = f"{svc.url}/api/profiles/gear/race"
            codes.append(c.put(url, json={"text": text}, headers={"If-Match": etag}).status_code)

    threads = [threading.Thread(target=save, args=(t,)) for t in texts]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(codes) == [200, 409]
    assert (svc.local / "gears" / "race.toml").read_text(encoding="utf-8") in texts


def test_a_job_saved_through_the_api_is_listed_and_loads_by_name(svc) -> None:
    job = {"job": {"extends": "example-quick", "name": "saved quick"}}
    assert _put(svc, "job", "saved-quick", {"data": job}).status_code == 200
    jobs = {j["name"]: j["source"] for j in svc.get("/api/jobs").json()["jobs"]}
    assert jobs["saved-quick"].endswith("jobs/saved-quick.toml")
    r = svc.post("/api/job", {"job": "saved-quick"})
    assert r.status_code == 200, r.text
    assert svc.wait(lambda s: s["job"] == "saved quick")["state"] in ("idle", "ready")


def test_a_folder_that_cannot_be_written_is_said_not_a_500(svc) -> None:
    (svc.local / "hobs").parent.mkdir(parents=True, exist_ok=True)
    (svc.local / "hobs").write_text("a file where the hobs folder should be\n")
    hob = (builtin_dir("hobs") / "hob-m2-1start-rh.toml").read_text(encoding="utf-8")
    r = _put(svc, "hob", "mine", {"text": hob})
    assert r.status_code == 507, r.text
    assert "cannot write" in r.json()["error"] and "hobs" in r.json()["error"]


def test_a_profiles_option_that_is_a_file_is_refused_before_anything_opens(tmp_path: Path) -> None:
    import subprocess
    import sys

    f = tmp_path / "not-a-folder"
    f.write_text("x\n")
    cmd = [
        sys.executable,
        "-m",
        "hobsync.controller",
        "serve",
        "--profiles",
        str(f),
        "--records",
        str(tmp_path),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "--profiles" in r.stderr and "Traceback" not in r.stderr
