"""Built-in profiles are shown by name (what a command takes), their paths only when asked:
at 80 columns a path inside site-packages is cut to nothing."""

from __future__ import annotations

from hobsync.controller.cli import main
from hobsync.controller.config.loader import builtin_dir


def test_profiles_lists_names_and_paths_on_request(capsys) -> None:
    assert main(["profiles"]) == 0
    out = capsys.readouterr().out
    assert "example-quick" in out and "hob-m2-1start-rh" in out and ".toml" not in out
    assert main(["profiles", "--verbose"]) == 0
    out = capsys.readouterr().out.replace("\n", "").replace("│", "").replace(" ", "")
    assert str(builtin_dir("jobs") / "example-quick.toml").replace(" ", "") in out


def test_titles_name_the_job(capsys) -> None:
    assert main(["setup", "example-quick"]) == 0
    title = capsys.readouterr().out.splitlines()[0]
    assert "Setup sheet: example-quick: Quick helical m2 z30" in title and "/" not in title
