"""The per-tick column store behind log.npz: rows in order, fixed columns cut to the rows, growth."""

from __future__ import annotations

import numpy as np
import pytest

from ccs_mj.core.runlog import Recorder


def test_rows_fixed_columns_and_growth():
    times = np.arange(100) * 0.01
    rec = Recorder({"t": (), "x": (2,), "c": ()}, capacity=16, fixed={"t": times})
    assert rec.fields == ("x", "c")
    for i in range(40):  # past the capacity: the store doubles, twice
        rec.append(np.array([i, -i]), float(i) / 2)
    out = rec.arrays()
    assert list(out) == ["t", "x", "c"] and len(rec) == 40
    np.testing.assert_array_equal(out["t"], times[:40])
    np.testing.assert_array_equal(out["x"], np.column_stack([np.arange(40), -np.arange(40)]))
    np.testing.assert_array_equal(out["c"], np.arange(40) / 2)
    out["t"][0] = 99.0  # a copy, not a view of the fixed column
    assert times[0] == 0.0


def test_a_row_with_a_missing_value_is_refused():
    rec = Recorder({"x": (2,), "c": ()})
    with pytest.raises(ValueError):
        rec.append(np.zeros(2))


def test_no_row_past_the_fixed_columns():
    rec = Recorder({"t": (), "c": ()}, capacity=64, fixed={"t": np.arange(20.0)})
    for i in range(20):
        rec.append(float(i))
    with pytest.raises(ValueError, match="fixed columns"):
        rec.append(20.0)
    np.testing.assert_array_equal(rec.arrays()["t"], np.arange(20.0))
