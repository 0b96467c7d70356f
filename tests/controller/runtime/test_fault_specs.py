"""``hobsync run --fault SPEC[@WHEN]``: the grammar, and every refusal before motion."""

from __future__ import annotations

import pytest

from hobsync.controller.cli import main
from hobsync.controller.config.loader import builtin_dir
from hobsync.controller.config.profiles import load_machine
from hobsync.controller.errors import ProfileError
from hobsync.controller.runtime.faults import FaultSchedule, machine_problems, parse_faults

MACHINE = load_machine(builtin_dir("machines") / "generic-5axis-sim.toml")


def test_every_kind_parses() -> None:
    faults = parse_faults(
        [
            "drive-fault:node=1+2,code=0x8611@cut:0.3",
            "heartbeat-stop:node=3@t:1.5",
            "bus-off:node=5,ms=200",
            "nmt:command=preop,node=all",
            "nmt:command=reset,node=2",
            "emcy-garbage:node=1",
            "short-pdo:node=2,pdo=rpdo1",
            "foreign-sync",
            "stall:ms=40@t:2",
            "drop-frames:node=4,count=6",
        ]
    )
    f = faults[0]
    assert (f.kind, f.nodes, f.params["code"], f.when) == ("drive-fault", (1, 2), 0x8611, ("cut", 0.3))
    assert faults[1].when == ("t", 1.5) and faults[2].when == ("cut", 0.5)  # the default
    assert faults[3].all_nodes and faults[3].params == {"command": "preop"}
    assert faults[8].params == {"ms": 40.0}
    assert machine_problems(faults, MACHINE) == []
    schedule = FaultSchedule(faults, MACHINE)
    assert schedule.targets(faults[0]) == [("can0", faults[0].fault())]
    assert [f.kind for f in schedule.due(1.6, "approach", -1, 0.0)] == ["heartbeat-stop"]
    assert "drive-fault" in [f.kind for f in schedule.due(3.0, "cut", 0, 0.31)]


@pytest.mark.parametrize(
    ("spec", "rule"),
    [
        ("bogus", "unknown fault"),
        ("drive-fault", "drive-fault needs node="),
        ("drive-fault:node=1,code=0x10000", "bad value"),
        ("drive-fault:node=1,colour=red", "takes no 'colour'"),
        ("nmt:command=zap,node=1", "command must be one of stop, preop, reset, reset-comm"),
        ("short-pdo:node=1,pdo=rpdo9", "pdo must be one of"),
        ("stall:ms=-4", "bad value"),
        ("heartbeat-stop:node=1+2", "only drive-fault takes several nodes"),
        ("foreign-sync@cut:1.5", "WHEN 'cut:1.5' must be"),
        ("foreign-sync@later", "WHEN 'later' must be"),
        ("bus-off:node", "is not KEY=VALUE"),
    ],
)
def test_a_bad_spec_is_refused_naming_it(spec: str, rule: str) -> None:
    with pytest.raises(ProfileError) as info:
        parse_faults([spec])
    assert any(p.key == f"--fault {spec}" and rule in p.rule for p in info.value.problems), info.value


def test_a_node_that_is_no_simulated_axis_is_refused() -> None:
    problems = machine_problems(parse_faults(["drive-fault:node=9"]), MACHINE)
    assert [p.rule for p in problems] == [
        "node 9 is no axis of a simulated bus (axes: B=1, C=2, X=3, Y=4, Z=5)"
    ]


def test_run_exits_2_on_a_bad_fault_before_anything_moves(tmp_path, capsys) -> None:
    rec = tmp_path / "r"
    assert main(["run", "example-quick", "--fault", "drive-fault:node=1,code=zap", "--record", str(rec)]) == 2
    err = capsys.readouterr().err
    assert "--fault drive-fault:node=1,code=zap: bad value" in err and "Traceback" not in err
    assert not rec.with_suffix(".npz").exists() and not rec.with_suffix(".events.jsonl").exists()
