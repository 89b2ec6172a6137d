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


def test_anchored_blend_keeps_the_primary_mean_and_the_mixture_moment_about_it():
    t, p, fut = _hist()
    a, b = Fixed(1.0, 1.0, "a"), Fixed(-1.0, 3.0, "b")
    bl = BlendedForecaster(a, b, name="anch", anchor=True)
    f = bl.predict(t, p, fut)
    np.testing.assert_array_equal(f.positions, a.predict(t, p, fut).positions)
    np.testing.assert_array_equal(f.velocities, a.predict(t, p, fut).velocities)
    w = 3.0 / 4.0
    d = np.full(3, -2.0)  # p2 - p1
    expect = w * np.eye(3) + (1 - w) * (3 * np.eye(3) + np.outer(d, d))
    np.testing.assert_allclose(f.position_cov, np.broadcast_to(expect, f.position_cov.shape))
    # the second moment about p1 = the mixture's covariance + (p_mix - p1)(p_mix - p1)^T
    mixed = BlendedForecaster(a, b).predict(t, p, fut)
    e = (mixed.positions - f.positions)[..., :, None]
    np.testing.assert_allclose(f.position_cov, mixed.position_cov + e * np.swapaxes(e, -1, -2), atol=1e-12)
    assert f.method == "anch" and "anchor=True" in repr(bl)
    with pytest.raises(ValidationError, match="anchor must be True or False; got 1"):
        BlendedForecaster(a, b, anchor=1)  # type: ignore[arg-type]


def test_equal_forecasts_keep_position_and_blend_covariance():
    t, p, fut = _hist()
    f = BlendedForecaster(Fixed(0.5, 2.0, "a"), Fixed(0.5, 2.0, "b")).predict(t, p, fut)
    np.testing.assert_allclose(f.positions, np.broadcast_to(p[:, -1:] + 0.5, f.positions.shape))
    np.testing.assert_allclose(f.position_cov, np.broadcast_to(2.0 * np.eye(3), f.position_cov.shape))


def test_two_certain_forecasts_count_equally():
    """Zero-trace covariances on both sides (custom forecasters) give weight 1/2, not all to the fallback;
    the mixture then covers both."""
    t, p, fut = _hist()
    f = BlendedForecaster(Fixed(1.0, 0.0, "a"), Fixed(-1.0, 0.0, "b")).predict(t, p, fut)
    np.testing.assert_allclose(f.positions, np.broadcast_to(p[:, -1:], f.positions.shape), atol=1e-12)
    np.testing.assert_allclose(f.position_cov, np.broadcast_to(np.ones((3, 3)), f.position_cov.shape))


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


# ---------------------------------------------------------------- averaging over reflections
class Skewed:
    """A forecaster with a handedness: it drifts towards +y, whatever the history (no reflection symmetry)."""

    min_samples = 2
    name = "skewed"

    def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
        B, H = future_times.shape
        pos = np.broadcast_to(positions[:, -1:], (B, H, 3)) + np.array([0.0, 1.0, 0.0]) * np.arange(1, H + 1)[:, None]
        cov = np.broadcast_to(0.5 * np.eye(3), (B, H, 3, 3)).copy()
        return Forecast(future_times, pos, np.zeros((B, H, 3)), cov, self.name)


def test_mirror_average_of_a_handed_forecaster():
    from hybridtraj.blend import MirrorAveragedForecaster

    t, p, fut = _hist()
    p = p + np.array([0.0, 5.0, 0.0])  # off the mirror plane y = 0
    f = MirrorAveragedForecaster(Skewed()).predict(t, p, fut)
    # the +y drift and its mirror image (-y) cancel; the covariance is the two-member mixture's
    np.testing.assert_allclose(f.positions, np.broadcast_to(p[:, -1:], f.positions.shape), atol=1e-12)
    k = np.arange(1, 11)
    expect = np.broadcast_to(0.5 * np.eye(3), f.position_cov.shape).copy()
    expect[..., 1, 1] += k**2  # mean of (p_i - p)^2 over the two members, each k away
    np.testing.assert_allclose(f.position_cov, expect, atol=1e-12)
    assert f.method == "mirrored"


def test_mirror_average_commutes_with_the_reflection_and_leaves_linear_forecasters_alone():
    from hybridtraj import Predictor
    from hybridtraj.blend import MirrorAveragedForecaster

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.08, 0.12, (6, 21)), axis=1)
    p = np.cumsum(rng.normal(0, 0.3, (6, 21, 3)), axis=1)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    net = Predictor.load().forecaster
    m = MirrorAveragedForecaster(net)
    s = np.array([1.0, -1.0, 1.0])
    a, b = m.predict(t, p, fut), m.predict(t, p * s, fut)
    np.testing.assert_allclose(b.positions, a.positions * s, rtol=0, atol=1e-12)  # exactly equivariant
    np.testing.assert_allclose(b.position_cov, a.position_cov * np.outer(s, s), rtol=0, atol=1e-12)
    plain = net.predict(t, p, fut)
    assert np.abs(plain.positions - a.positions).max() > 1e-4  # the network alone is not equivariant
    for fc in (KinematicForecaster("cv"), KinematicForecaster("ca"), PolynomialForecaster(2)):
        x, y = fc.predict(t, p, fut), MirrorAveragedForecaster(fc, ("y", "z", "yz")).predict(t, p, fut)
        np.testing.assert_allclose(y.positions, x.positions, rtol=0, atol=1e-9)
        np.testing.assert_allclose(y.position_cov, x.position_cov, rtol=1e-9, atol=1e-12)


def test_mirror_average_errors_and_the_predictor_option():
    from hybridtraj import Predictor
    from hybridtraj.blend import MirrorAveragedForecaster

    with pytest.raises(ValidationError, match="mirrors must be distinct names"):
        MirrorAveragedForecaster(KinematicForecaster("cv"), ("x",))
    with pytest.raises(ValidationError, match="mirrors"):
        MirrorAveragedForecaster(KinematicForecaster("cv"), ("y", "y"))
    with pytest.raises(ValidationError, match="mirrors"):
        MirrorAveragedForecaster(KinematicForecaster("cv"), ())
    with pytest.raises(TypeError, match="forecaster must follow the Forecaster protocol"):
        MirrorAveragedForecaster(object())
    with pytest.raises(ValidationError, match="mirror must be True or False; got"):
        Predictor.load(mirror="yes")
    pred = Predictor.load(mirror=True, fallback=None)  # the network alone: not fused, so wrapped
    assert isinstance(pred.forecaster, MirrorAveragedForecaster) and pred.forecaster.name == "default+mirror"
    t = 0.1 * np.arange(30)
    p = np.column_stack([np.sin(t), np.cos(t), 0.1 * t])
    for ti, pi in zip(t, p, strict=True):
        pred.update(float(ti), pi)
    streamed, batch = pred.forecast(), pred.predict(t, p)
    np.testing.assert_array_equal(streamed.positions, batch.positions)
    assert streamed.method == "default+mirror" and np.isfinite(streamed.position_cov).all()
    assert Predictor.load().forecaster.name == "default"  # off unless asked for


# ---------------------------------------------------------------- ensembles
def test_ensemble_is_the_equal_weight_mixture():
    from hybridtraj.blend import EnsembleForecaster

    t, p, fut = _hist()
    f = EnsembleForecaster([Fixed(1.0, 1.0, "a"), Fixed(-1.0, 3.0, "b"), Fixed(3.0, 2.0, "c")]).predict(t, p, fut)
    np.testing.assert_allclose(f.positions, np.broadcast_to(p[:, -1:] + 1.0, f.positions.shape))  # (1 - 1 + 3) / 3
    # mean covariance 2 I, plus the spread of the offsets (0, -2, 2) about the mean in every pair of axes
    spread = (0.0 + 4.0 + 4.0) / 3
    expect = 2.0 * np.eye(3) + spread * np.ones((3, 3))
    np.testing.assert_allclose(f.position_cov, np.broadcast_to(expect, f.position_cov.shape))
    assert f.method == "ensemble"


def test_ensemble_errors():
    from hybridtraj.blend import EnsembleForecaster

    t, p, fut = _hist()
    with pytest.raises(ValidationError, match="at least two forecasters; got 1"):
        EnsembleForecaster([Fixed(0, 1, "a")])
    with pytest.raises(ValidationError, match="a list or tuple of at least two forecasters; got generator"):
        EnsembleForecaster(Fixed(0, 1, n) for n in "ab")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"forecasters\[1\] must follow the Forecaster protocol; got object"):
        EnsembleForecaster([Fixed(0, 1, "a"), object()])  # type: ignore[list-item]
    with pytest.raises(ValidationError, match="every member of an ensemble must return a position covariance"):
        EnsembleForecaster([Fixed(0, 1, "a"), Fixed(0, None, "b")]).predict(t, p, fut)
    assert EnsembleForecaster([Fixed(0, 1, "a"), KinematicForecaster("cv")]).min_samples == 5
