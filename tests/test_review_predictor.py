"""Review findings on the Predictor facade and the learned / fused forecasters."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Predictor, ValidationError
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster, default_model_path
from hybridtraj.learned.checkpoint import load_checkpoint
from hybridtraj.learned.fused import FusedForecaster


@pytest.fixture(scope="module")
def model():
    return load_checkpoint(default_model_path())


def test_builtin_ensemble_settings_follow_its_front_end():
    """Predictor("ensemble") reads max_gap from its members' front end, as Predictor.load(ensemble=True)
    does (the docstring's "read from the front end, so a change made there is seen")."""
    for pred in (Predictor("ensemble", max_gap=0.5), Predictor.load(ensemble=True, max_gap=0.5)):
        fe = pred.forecaster.members[0].frontend
        assert all(m.frontend is fe for m in pred.forecaster.members)
        assert pred.max_gap == 0.5 and pred.noise_std is None
        fe.max_gap = 0.3
        assert pred.max_gap == 0.3
    # and the stream's jump detection uses it: a 0.4 s step is a jump once max_gap is 0.3
    pred = Predictor("ensemble", max_gap=0.5)
    pred.forecaster.members[0].frontend.max_gap = 0.3
    for k in range(6):
        pred.update(0.1 * k, [k, 0.0, 0.0])
    pred.update(0.9, [6.0, 0.0, 0.0])
    assert pred._stream.before_jump is not None


@pytest.mark.parametrize("arg", ["mirror", "anchor"])
@pytest.mark.parametrize("value", ["no", 1.0, 0, None])
def test_fused_refuses_a_mode_that_is_not_a_bool(model, arg, value):
    with pytest.raises(ValidationError, match=rf"{arg} must be True or False; got"):
        FusedForecaster(model, **{arg: value})


def test_fused_and_learned_refuse_a_bad_name_or_front_end(model):
    for cls in (FusedForecaster, LearnedForecaster):
        for name, exc in ((5, TypeError), ("", ValidationError)):
            with pytest.raises(exc, match="name must be a non-empty string; got"):
                cls(model, name=name)
        with pytest.raises(TypeError, match="frontend must be a KalmanFrontEnd or None; got str"):
            cls(model, frontend="ca")
    # the defaults still build, and forecast
    t = np.arange(21) * 0.1
    p = np.column_stack([2.0 * t, np.zeros_like(t), np.full_like(t, 5.0)])
    f = Predictor(forecaster=FusedForecaster(model, KalmanFrontEnd(), mirror=True, anchor=True)).predict(t, p)
    assert f.method == "default" and np.isfinite(f.positions).all()
