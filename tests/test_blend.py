"""The uncertainty-weighted blend of two forecasters."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Forecast, ValidationError
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.blend import BlendedForecaster


class Fixed:
    """A forecaster returning given positions and an isotropic variance."""

    min_samples = 2

    def __init__(self, offset: float, var: float | None, name: str) -> None:
        self.offset, self.var, self.name = offset, var, name

    def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
        B, H = future_times.shape
        pos = np.broadcast_to(positions[:, -1:] + self.offset, (B, H, 3)).copy()
        cov = None if self.var is None else np.broadcast_to(self.var * np.eye(3), (B, H, 3, 3)).copy()
        return Forecast(future_times, pos, np.zeros((B, H, 3)), cov, self.name)


def _hist(B: int = 3):
    t = np.tile(np.arange(21) * 0.1, (B, 1))
    p = np.random.default_rng(0).normal(size=(B, 21, 3))
    return t, p, t[:, -1:] + 0.1 * np.arange(1, 11)


def test_inverse_variance_weights_and_mixture_covariance():
    t, p, fut = _hist()
    a, b = Fixed(1.0, 1.0, "a"), Fixed(-1.0, 3.0, "b")
    f = BlendedForecaster(a, b).predict(t, p, fut)
    w = 3.0 / 4.0  # tr C2 / (tr C1 + tr C2)
    np.testing.assert_allclose(f.positions, p[:, -1:] + (w * 1.0 + (1 - w) * -1.0) * np.ones((1, 10, 3)))
    d = np.full(3, 2.0)
    expect = w * np.eye(3) + (1 - w) * 3 * np.eye(3) + w * (1 - w) * np.outer(d, d)
    np.testing.assert_allclose(f.position_cov, np.broadcast_to(expect, f.position_cov.shape))
    assert f.method == "blend"


def test_equal_forecasts_keep_position_and_blend_covariance():
    t, p, fut = _hist()
    f = BlendedForecaster(Fixed(0.5, 2.0, "a"), Fixed(0.5, 2.0, "b")).predict(t, p, fut)
    np.testing.assert_allclose(f.positions, np.broadcast_to(p[:, -1:] + 0.5, f.positions.shape))
    np.testing.assert_allclose(f.position_cov, np.broadcast_to(2.0 * np.eye(3), f.position_cov.shape))


def test_blend_of_real_forecasters_is_a_valid_forecast():
    t, p, fut = _hist()
    bl = BlendedForecaster(KinematicForecaster("cv"), PolynomialForecaster(2), name="cv+poly")
    f = bl.predict(t, p, fut)
    assert f.positions.shape == (3, 10, 3) and np.all(np.isfinite(f.positions))
    assert np.all(np.linalg.eigvalsh(f.position_cov) > 0)
    assert bl.min_samples == 5


def test_errors():
    t, p, fut = _hist()
    with pytest.raises(TypeError, match="primary must follow the Forecaster protocol; got object"):
        BlendedForecaster(object(), Fixed(0, 1, "b"))  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="must return a position covariance"):
        BlendedForecaster(Fixed(0, None, "a"), Fixed(0, 1.0, "b")).predict(t, p, fut)
