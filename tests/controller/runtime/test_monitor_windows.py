"""The monitors' windows on their own: soft limits and the sync-error windows."""

import pytest

from hobsync.controller.runtime.monitors import LIMIT_TOLERANCE_MM, Monitors

WINDOWS = {
    "sync_fine_um": 2.0,
    "sync_coarse_um": 10.0,
    "sync_retract_um": 30.0,
    "max_data_age_cycles": 3,
    "max_overruns": 5,
    "following_error_mm": 0.2,
}


def test_soft_limits_alarm_once_per_axis() -> None:
    m = Monitors(WINDOWS, pitch_radius_mm=30.0)
    assert m.limits("X", 100.0, 0.0, 200.0, "mm") == []
    assert m.limits("X", 200.0 + LIMIT_TOLERANCE_MM / 2, 0.0, 200.0, "mm") == []  # inside the tolerance
    (a,) = m.limits("X", 200.5, 0.0, 200.0, "mm")
    assert a.kind == "limit" and a.axis == "X" and "above the soft limit 200 mm" in a.message
    assert m.limits("X", 201.0, 0.0, 200.0, "mm") == []  # reported once
    (b,) = m.limits("Z", -1.0, 0.0, None, "mm")
    assert "below the soft limit 0 mm" in b.message
    assert m.limits("Y", 1e9, None, None, "mm") == []  # no limits configured


@pytest.mark.parametrize(
    ("e_um", "cutting", "stopping", "kinds"),
    [
        (1.0, True, False, []),
        (5.0, True, False, []),  # outside fine, inside coarse: no alarm, but not in sync
        (12.0, True, False, ["sync_coarse"]),
        (12.0, False, False, []),  # coarse only matters while cutting
        (35.0, False, False, ["sync_retract"]),
        (35.0, True, True, []),  # during a stop the stop's own supervision applies
    ],
)
def test_sync_windows(e_um: float, cutting: bool, stopping: bool, kinds: list[str]) -> None:
    m = Monitors(WINDOWS, pitch_radius_mm=30.0)
    deg = e_um / m.um_per_table_deg()
    out = m.sync_error(deg, engaged=True, cutting=cutting, stopping=stopping)
    assert [a.kind for a in out] == kinds
    assert m.max_engaged_error_um == pytest.approx(e_um)
    if stopping and e_um > 10.0:
        assert m.coarse_exceeded_in_stop == 1


def test_the_following_limit_of_the_linear_axes_is_the_profiles() -> None:
    m = Monitors({**WINDOWS, "following_error_mm": 0.5}, pitch_radius_mm=30.0)
    assert m.following("Z", 0.4, m.following_limit, "mm") == []
    (al,) = m.following("Z", -0.6, m.following_limit, "mm")
    assert al.kind == "following_error" and "beyond 0.5 mm" in al.message
