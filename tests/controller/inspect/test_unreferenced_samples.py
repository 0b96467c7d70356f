"""Samples recorded before referencing hold NaN positions; the inspection leaves them out."""

import numpy as np
import pytest

from hobsync.controller.inspect import inspect_arrays
from tests.helpers.inspect_scenarios import FAST, helical, ideal


def test_leading_unknown_positions_do_not_change_the_result() -> None:
    arrays, meta = ideal(helical())
    base = inspect_arrays(dict(arrays), meta, FAST)
    n = 50
    padded = {}
    for k, v in arrays.items():
        if k == "t_s":
            dt = float(v[1] - v[0])
            padded[k] = np.concatenate([v[0] - dt * np.arange(n, 0, -1), v])
        elif k.startswith(("act_", "cmd_")):
            padded[k] = np.concatenate([np.full(n, np.nan), v])
        else:
            padded[k] = np.concatenate([np.zeros(n), v]) if np.ndim(v) == 1 else v
    other = inspect_arrays(padded, meta, FAST)
    spans = np.asarray(base.measurement.span_mm)
    assert np.asarray(other.measurement.span_mm) == pytest.approx(spans, abs=1e-9)
    assert other.measurement.summary() == base.measurement.summary()
    assert other.overall_class == base.overall_class
