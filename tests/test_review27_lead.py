"""Session 27, from the reviews' notes: date-and-time arrays given to the batch API get the hint the stream's
``update`` gives; a forecast covariance that is not finite is not called a sample."""

from __future__ import annotations

import datetime

import numpy as np
import pytest

from hybridtraj import Predictor, ValidationError
from hybridtraj import metrics as M

HINT = "a date and time: give seconds"


@pytest.mark.parametrize(
    "times",
    [
        np.array(["2026-01-01T00:00:00", "2026-01-01T00:00:01", "2026-01-01T00:00:02"], dtype="datetime64[ns]"),
        [datetime.datetime(2026, 1, 1, 0, 0, s) for s in range(3)],
    ],
    ids=["datetime64", "datetime"],
)
def test_dates_and_times_given_to_predict_are_told_how_to_give_seconds(times):
    with pytest.raises(TypeError, match="times must hold real numbers") as info:
        Predictor("cv").predict(times, np.zeros((3, 3)))
    assert HINT in str(info.value)


def test_numbers_get_no_date_hint():
    with pytest.raises(TypeError) as info:
        Predictor("cv").predict(["a", "b", "c"], np.zeros((3, 3)))
    assert HINT not in str(info.value)


def test_a_covariance_that_is_not_finite_is_named_as_a_covariance():
    pred = np.zeros((2, 10, 3))
    cov = np.broadcast_to(np.eye(3), (2, 10, 3, 3)).copy()
    cov[1, 4, 0, 0] = np.nan
    with pytest.raises(ValidationError, match="cov must be finite") as info:
        M.coverage(pred, pred, cov)
    assert "a forecast's covariance must be finite" in str(info.value) and "sample" not in str(info.value)


def test_a_wild_sample_in_the_first_second_of_a_stream_costs_little_from_21_samples():
    """README, "Known limitations" (benchmarks/stream_start_outlier.py): from 21 samples on the noise
    estimate's median holds by itself and the sample is gated (shorter streams: the estimate leaves the
    sample out, tests/test_stream_glitches.py)."""
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 1.05, 0.05)
    p = np.column_stack([5 * np.cos(t), 5 * np.sin(t), 2 + 0 * t]) + rng.normal(scale=0.02, size=(len(t), 3))
    wild, clean = Predictor("cv"), Predictor("cv")
    for i in range(21):
        wild.update(t[i], p[i] + ([100.0, 0.0, 0.0] if i == 10 else 0.0))
        if i != 10:
            clean.update(t[i], p[i])
    assert np.abs(wild.forecast().positions - clean.forecast().positions).max() < 0.1
