"""Every shipped profile loads; every known-bad profile fails with its expected messages."""

import re
from pathlib import Path

import pytest

from hobsync.controller.config.profiles import builtin_dir, builtin_profiles, check_file, load_job
from hobsync.controller.errors import ProfileError

HERE = Path(__file__).parent
BAD = sorted((HERE / "bad").glob("*.toml"))
SHIPPED = sorted(
    p for kind in ("gears", "hobs", "machines", "jobs", "drives") for p in builtin_dir(kind).glob("*.toml")
)


def test_the_builtin_set_is_complete() -> None:
    names = builtin_profiles()
    assert len(names["gears"]) >= 3 and len(names["hobs"]) >= 2 and names["machines"] and names["jobs"]
    assert "generic-5axis-sim" in names["machines"]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_profile_loads(path: Path) -> None:
    assert check_file(path)


def test_shipped_set_covers_hands_and_starts() -> None:
    from hobsync.controller.config.profiles import load_gear, load_hob

    gears = [load_gear(p) for p in builtin_dir("gears").glob("*.toml")]
    hobs = [load_hob(p) for p in builtin_dir("hobs").glob("*.toml")]
    assert any(g.is_spur for g in gears)
    assert {g.hand.value for g in gears if not g.is_spur} == {"right", "left"}
    assert {h.starts for h in hobs} >= {1, 2}


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.name)
def test_known_bad_profile_fails_with_its_messages(path: Path) -> None:
    expected = [m.group(1) for m in re.finditer(r"^# expect: (.*)$", path.read_text(), re.M)]
    assert expected, f"{path.name} has no '# expect:' lines"
    with pytest.raises(ProfileError) as info:
        check_file(path)
    text = str(info.value)
    for pattern in expected:
        assert re.search(pattern, text), f"{pattern!r} not in:\n{text}"
    # every problem names the file and a table.key
    for p in info.value.problems:
        assert p.file and p.key and p.rule


def test_extends_merges_and_overrides() -> None:
    job = load_job(builtin_dir("jobs") / "example-helical-lh.toml")
    assert job.gear.hand.value == "left" and job.method.value == "conventional"
    assert [c.name for c in job.cuts] == ["roughing", "finishing"]  # inherited


def test_relative_path_reference(tmp_path: Path) -> None:
    (tmp_path / "g.toml").write_text((builtin_dir("gears") / "spur-m2-z30.toml").read_text())
    (tmp_path / "j.toml").write_text(
        '[job]\ngear = "g.toml"\nhob = "hob-m2-1start-rh"\nmachine = "generic-5axis-sim"\n'
        "[[cuts]]\ndepth_mm = 4.5\nfeed_mm_per_rev = 1.0\nhob_speed_rpm = 300.0\n"
    )
    job = load_job(tmp_path / "j.toml")
    assert job.gear.is_spur and job.clearance_mm == pytest.approx(4.5)


def test_a_relative_path_in_an_extended_base_is_the_bases_own(tmp_path: Path) -> None:
    """A job in another folder extends a base whose gear is "g.toml" next to the base: the
    gear is the base's, not a file of that name next to the child (which would be wrong)."""
    base = tmp_path / "shop"
    base.mkdir()
    (base / "g.toml").write_text((builtin_dir("gears") / "spur-m2-z30.toml").read_text())
    (base / "base.toml").write_text(
        '[job]\ngear = "g.toml"\nhob = "hob-m2-1start-rh"\nmachine = "generic-5axis-sim"\n'
        "[[cuts]]\ndepth_mm = 4.5\nfeed_mm_per_rev = 1.0\nhob_speed_rpm = 300.0\n"
    )
    child = tmp_path / "mine"
    child.mkdir()
    helical = (builtin_dir("gears") / "helical-rh-m2-z30-b20.toml").read_text()
    (child / "g.toml").write_text(helical)  # a decoy of the same name next to the child
    (child / "job.toml").write_text('[job]\nextends = "../shop/base.toml"\nname = "mine"\n')
    job = load_job(child / "job.toml")
    assert job.gear.is_spur  # the decoy next to the child is helical


def test_all_problems_reported_together() -> None:
    with pytest.raises(ProfileError) as info:
        check_file(HERE / "bad" / "machine-bad-axes.toml")
    assert len(info.value.problems) >= 7


@pytest.mark.parametrize(
    ("folder", "tables"),
    [
        ("gears", ["GEAR_KEYS"]),
        ("hobs", ["HOB_KEYS"]),
        ("machines", ["MACHINE_KEYS", "BUS_KEYS", "AXIS_KEYS", "MONITOR_KEYS"]),
        ("jobs", ["JOB_KEYS", "CUT_KEYS", "CROWNING_KEYS", "TAPER_KEYS", "DIAGONAL_KEYS"]),
    ],
)
def test_format_readme_documents_every_key(folder: str, tables: list[str]) -> None:
    from hobsync.controller.config import keys as profiles

    text = (builtin_dir(folder) / "README.md").read_text()
    for t in tables:
        for key in getattr(profiles, t):
            assert f"`{key}`" in text, f"profiles/{folder}/README.md does not document {key}"
