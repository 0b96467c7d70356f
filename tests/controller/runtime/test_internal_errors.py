"""An exception anywhere in a cycle while the machine runs is never an exit: it becomes
the synchronized stop, with the table coupled until X has retracted."""

from __future__ import annotations

import pytest

from hobsync.controller.runtime.engine import Cycle, CyclicEngine, SimClock


def test_an_exception_in_a_hook_mid_cut_is_a_synchronized_stop(run_job, at_cut_fraction, check_stop) -> None:
    def boom(_r) -> None:
        raise RuntimeError("boom")

    res, runner, arrays, _meta, events = run_job("spur.toml", hooks=[at_cut_fraction(0.4, boom)])
    assert res.stop_reason is not None and "RuntimeError('boom')" in res.stop_reason
    assert res.stop_reason.startswith("internal: hook")
    assert any(e["kind"] == "error" and "boom" in e["message"] for e in events)
    check_stop(res, runner, arrays, events)


def test_an_exception_in_the_sequence_is_a_synchronized_stop(run_job, at_cut_fraction, check_stop) -> None:
    """The job's sequence generator dies (an exception inside it): the stop replaces it."""

    def poison(r) -> None:
        def broken():
            raise ZeroDivisionError("in the sequence")
            yield

        r._gen = broken()

    res, runner, arrays, _meta, events = run_job("spur.toml", hooks=[at_cut_fraction(0.5, poison)])
    assert res.stop_reason is not None and "the sequence failed" in res.stop_reason
    check_stop(res, runner, arrays, events)


def test_the_engine_resumes_on_the_same_time_line() -> None:
    """After an exception the engine goes on with the next deadline and cycle number, so a
    record's time stays strictly increasing through the stop that follows."""
    seen: list[Cycle] = []

    def step(c: Cycle) -> bool:
        seen.append(c)
        if c.n == 5:
            raise RuntimeError("cycle 5")
        return c.n < 10

    eng = CyclicEngine([], 0.002, SimClock())
    with pytest.raises(RuntimeError):
        eng.run(step)
    eng.run(step)
    assert [c.n for c in seen] == list(range(1, 11))
    times = [c.t_s for c in seen]
    assert times == sorted(set(times)) and times[5] == pytest.approx(5 * 0.002)
