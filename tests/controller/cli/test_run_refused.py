"""``hobsync run`` when the open machine refuses the job (a drive faulted in the cycles
before the load, as a loaded CI host once showed): a clear message with the machine's own
report and exit 1, no traceback, nothing started."""

from __future__ import annotations

from hobsync.controller.cli import main
from hobsync.controller.control.controller import MachineController
from hobsync.controller.control.state import CommandRefused, State


def test_a_refused_load_is_said(capsys, monkeypatch, tmp_path) -> None:
    def refuse(self, *_a, **_k):
        self._log("fault", "axis C: heartbeat lost (test)", axis="C")
        raise CommandRefused("load", State.FAULT, "legal only in idle, ready")

    monkeypatch.setattr(MachineController, "load", refuse)
    rc = main(["run", "example-quick", "--yes", "--record", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert "load refused in state fault" in err and "the machine reported: axis C: heartbeat lost" in err
    assert not (tmp_path / "r.npz").exists()
