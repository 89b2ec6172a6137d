"""The learned forecaster (hybridtraj.learned.forecaster) and ``Predictor.load`` around a checkpoint,
with tiny untrained models."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import hybridtraj._paths
from hybridtraj import Forecast, ModelNotAvailableError, Predictor, ValidationError
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import (
    LearnedForecaster,
    LearnedModel,
    ModelConfig,
    Normalizer,
    default_model_path,
    load_checkpoint,
    save_checkpoint,
)
from hybridtraj.learned.features import window_features

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _histories(B: int = 4, N: int = 30, seed: int = 0):
    """B curved noisy histories of N irregular samples over about 2.5 s."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 0.12, size=(B, N)), axis=1)
    v = rng.normal(scale=3.0, size=(B, 1, 3))
    a = rng.normal(scale=1.5, size=(B, 1, 3))
    p = rng.normal(scale=30.0, size=(B, 1, 3)) + v * t[..., None] + 0.5 * a * t[..., None] ** 2
    return t, p + rng.normal(scale=0.02, size=p.shape)


def _model(seed: int = 0, random_head: bool = True, **kw) -> LearnedModel:
    """A tiny untrained model (hidden 8, one layer); a random head so it is not the constant-velocity baseline."""
    torch.manual_seed(seed)
    cfg = ModelConfig(**{"hidden_size": 8, "num_layers": 1, **kw})
    net = cfg.build()
    if random_head:
        torch.nn.init.normal_(net.fc.weight, std=0.3)
        torch.nn.init.normal_(net.fc.bias, std=0.3)
    t, p = _histories(12, seed=seed + 50)
    x = window_features(KalmanFrontEnd(), t - t[:, -1:], p - p[:, -1:], cfg.features).x
    return LearnedModel(cfg, Normalizer.fit(x, cfg.normalisation), 1.0, net.eval())


@pytest.fixture(scope="module")
def ckpt_path(tmp_path_factory):
    return save_checkpoint(_model(seed=3), tmp_path_factory.mktemp("ckpt") / "tiny.npz")


# ---------------------------------------------------------------- LearnedForecaster
@pytest.mark.parametrize("uncertainty", [True, False])
def test_contract(assert_sym_psd, uncertainty):
    fc = LearnedForecaster(_model(uncertainty=uncertainty))
    assert fc.min_samples == 5 and fc.name == "gru"
    assert repr(fc) == "LearnedForecaster(gru8x1, features='vel+acc', residual=True)"
    t, p = _histories()
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = fc.predict(t, p, fut)
    assert isinstance(f, Forecast) and f.method == "gru"
    assert f.positions.shape == f.velocities.shape == (4, 10, 3) and f.position_cov.shape == (4, 10, 3, 3)
    np.testing.assert_array_equal(f.times, fut)
    assert np.all(np.isfinite(f.positions)) and np.all(np.isfinite(f.velocities))
    assert_sym_psd(f.position_cov)
    assert np.all(np.diagonal(f.position_cov, axis1=-2, axis2=-1) > 0)
    # horizontal variance shared by x and y, no cross terms
    np.testing.assert_array_equal(f.position_cov[..., 0, 0], f.position_cov[..., 1, 1])
    np.testing.assert_array_equal(f.position_cov[..., 0, 1], 0.0)
    # the forecast starts near the history's end
    assert np.all(np.linalg.norm(f.positions[:, 0] - p[:, -1], axis=-1) < 2.0)


def test_an_offset_model_runs_on_torch_and_its_forecast_starts_off_the_filtered_position():
    model = _model(seed=8, features="raw", offset=True)
    with pytest.raises(ValueError, match="without a start-offset head; this one is a GRU with a start-offset head"):
        LearnedForecaster(model, engine="numpy")
    fc = LearnedForecaster(model)  # auto: torch
    assert fc._numpy is None
    t, p = _histories(3, seed=9)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    a = fc.predict(t, p, fut)
    torch.nn.init.normal_(model.net.offset_head.bias, std=0.5)
    b = fc.predict(t, p, fut)
    shift = model.output_scale * 0.1 * model.net.offset_head.bias.detach().numpy()
    np.testing.assert_allclose(b.positions - a.positions, np.broadcast_to(shift, (3, 10, 3)), rtol=0, atol=1e-5)


def test_not_a_model():
    with pytest.raises(TypeError, match="model must be a LearnedModel; got dict"):
        LearnedForecaster({})


def test_grid_forecast_is_the_network_output():
    model = _model(seed=1)
    t, p = _histories(seed=2)
    fe = KalmanFrontEnd()
    f = LearnedForecaster(model, fe).predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    feat = window_features(fe, t - t[:, -1:], p - p[:, -1:], "vel+acc")
    x = torch.as_tensor(feat.x, dtype=torch.float32)
    with torch.no_grad():
        out, lv = model.net(model.normalizer.apply(x))
    v = feat.velocity[:, None] + out.numpy().astype(float)  # residual on constant velocity, scale 1
    prev = np.concatenate([feat.velocity[:, None], v[:, :-1]], axis=1)
    d = np.cumsum(0.05 * (prev + v), axis=1)
    np.testing.assert_allclose(f.positions, p[:, -1:] + feat.origin[:, None] + d, rtol=0, atol=1e-4)
    np.testing.assert_allclose(f.velocities, v, rtol=0, atol=1e-4)
    np.testing.assert_allclose(f.position_cov[..., 0, 0], np.exp(lv.numpy()[..., 0]), rtol=1e-5)
    np.testing.assert_allclose(f.position_cov[..., 2, 2], np.exp(lv.numpy()[..., 1]), rtol=1e-5)


def test_residual_model_with_zero_head_is_constant_velocity():
    model = _model(random_head=False)
    t, p = _histories(seed=3)
    fe = KalmanFrontEnd()
    tau = np.array([0.1, 0.35, 1.0, 1.7])
    f = LearnedForecaster(model, fe).predict(t, p, t[:, -1:] + tau)
    feat = window_features(fe, t - t[:, -1:], p - p[:, -1:], "vel+acc")
    expect = (p[:, -1] + feat.origin)[:, None] + tau[None, :, None] * feat.velocity[:, None]
    np.testing.assert_allclose(f.positions, expect, rtol=0, atol=1e-5)


def test_off_grid_and_beyond_the_horizon(assert_sym_psd):
    fc = LearnedForecaster(_model(seed=4))
    t, p = _histories(seed=5)
    grid = fc.predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    tau = np.array([0.03, 0.15, 0.37, 0.9, 1.0, 1.25, 2.0, 3.0])
    f = fc.predict(t, p, t[:, -1:] + tau)
    assert f.positions.shape == (4, 8, 3) and np.all(np.isfinite(f.positions))
    assert_sym_psd(f.position_cov)
    # linear interpolation between grid points
    np.testing.assert_allclose(f.positions[:, 1], 0.5 * (grid.positions[:, 0] + grid.positions[:, 1]), atol=1e-9)
    np.testing.assert_allclose(f.positions[:, 4], grid.positions[:, 9], atol=1e-9)
    np.testing.assert_allclose(
        f.position_cov[:, 1], 0.5 * (grid.position_cov[:, 0] + grid.position_cov[:, 1]), rtol=1e-9, atol=1e-15
    )
    # past 1 s: the last forecast velocity, variance growing as tau^3
    v_end = grid.velocities[:, 9]
    for j, tj in ((5, 1.25), (6, 2.0), (7, 3.0)):
        np.testing.assert_allclose(f.positions[:, j], grid.positions[:, 9] + (tj - 1.0) * v_end, atol=1e-9)
        np.testing.assert_allclose(f.velocities[:, j], v_end, atol=1e-12)
        np.testing.assert_allclose(f.position_cov[:, j], grid.position_cov[:, 9] * tj**3, rtol=1e-9)
    # per-row forecast times
    rows = t[:, -1:] + np.array([[0.1, 0.2], [0.5, 1.5], [0.05, 0.1], [1.0, 2.0]])
    fr = fc.predict(t, p, rows)
    np.testing.assert_allclose(fr.positions[1, 0], grid.positions[1, 4], atol=1e-9)
    np.testing.assert_allclose(fr.positions[3, 0], grid.positions[3, 9], atol=1e-9)


@pytest.mark.parametrize("features", ["vel", "pos", "vel+acc", "vel+acc+levels"])
def test_translation_invariance(features):
    fc = LearnedForecaster(_model(seed=6, features=features))
    t, p = _histories(seed=7)
    tau = np.array([0.1, 0.45, 1.0, 1.6])
    a = fc.predict(t, p, t[:, -1:] + tau)
    shift = np.array([1e5, -1e5, 1e5])
    T0 = 1.7e9
    b = fc.predict(t + T0, p + shift, (t + T0)[:, -1:] + tau)
    np.testing.assert_allclose(b.positions - shift, a.positions, rtol=0, atol=1e-3)
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=0, atol=1e-3)
    np.testing.assert_allclose(b.position_cov, a.position_cov, rtol=1e-3, atol=1e-9)


def test_rows_are_independent():
    fc = LearnedForecaster(_model(seed=8))
    t, p = _histories(seed=9)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    all_rows = fc.predict(t, p, fut)
    one = fc.predict(t[2:3], p[2:3], fut[2:3])
    np.testing.assert_allclose(one.positions[0], all_rows.positions[2], rtol=0, atol=1e-6)


# ---------------------------------------------------------------- Predictor.load
def test_predictor_load_predicts_like_the_forecaster(ckpt_path):
    pred = Predictor.load(ckpt_path, fallback=None)
    assert pred.method == "learned" and isinstance(pred.forecaster, LearnedForecaster)
    t, p = _histories(B=1, N=20, seed=10)  # within the 2 s history
    assert t[0, -1] - t[0, 0] < 2.0
    f = pred.predict(t[0], p[0])
    assert f.positions.shape == (10, 3) and f.position_cov.shape == (10, 3, 3)
    np.testing.assert_allclose(f.times, t[0, -1] + 0.1 * np.arange(1, 11), rtol=0, atol=1e-12)
    ref = LearnedForecaster(load_checkpoint(ckpt_path)).predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    np.testing.assert_allclose(f.positions, ref.positions[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.position_cov, ref.position_cov[0], rtol=1e-9, atol=0)


def test_predictor_stream_equals_predict(ckpt_path):
    pred = Predictor.load(ckpt_path, fallback=None, dt=0.2, steps=6)
    t, p = _histories(B=1, N=45, seed=11)  # longer than the 2 s history: the stream drops old samples
    assert t[0, -1] - t[0, 0] > 2.5
    for ti, pi in zip(t[0], p[0], strict=True):
        pred.update(ti, pi)
    assert pred.stream_length < 45
    s = pred.forecast()
    f = pred.predict(t[0], p[0])
    np.testing.assert_array_equal(s.times, f.times)
    np.testing.assert_allclose(s.positions, f.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.position_cov, f.position_cov, rtol=1e-12, atol=0)
    # and the batch path on the same history
    b = pred.predict_batch(t, p)
    np.testing.assert_allclose(b.positions[0], f.positions, rtol=0, atol=1e-9)


def test_predictor_load_missing(tmp_path):
    with pytest.raises(ModelNotAvailableError, match="path must name an existing checkpoint file; got .*none.npz"):
        Predictor.load(tmp_path / "none.npz")


def test_predictor_load_default(monkeypatch, tmp_path, ckpt_path):
    assert str(default_model_path()).endswith("learned/models/default.npz")
    monkeypatch.setattr(hybridtraj._paths, "default_model_path", lambda: tmp_path / "absent.npz")
    with pytest.raises(ModelNotAvailableError, match="ships no default model"):
        Predictor.load()
    with pytest.raises(ModelNotAvailableError, match="ships no default model"):
        Predictor("default")
    monkeypatch.setattr(hybridtraj._paths, "default_model_path", lambda: ckpt_path)
    pred = Predictor.load()
    assert pred.method == "default"
    assert Predictor("default").method == "default"
    with pytest.raises(ValidationError, match="noise_std cannot be given to the learned 'default' method"):
        Predictor("default", noise_std=0.1)
    t, p = _histories(B=1, N=20, seed=12)
    np.testing.assert_allclose(
        pred.predict(t[0], p[0]).positions, Predictor.load(ckpt_path).predict(t[0], p[0]).positions, rtol=0, atol=0
    )


def test_shipped_model_loads_and_forecasts_with_covariance():
    """The model shipped inside the package: loads offline, finite forecasts, SPD covariance, calibrated."""
    from hybridtraj._paths import default_model_path
    from hybridtraj.learned import load_checkpoint

    assert default_model_path().is_file()
    model = load_checkpoint(str(default_model_path()))
    assert model.info["data"]["source"] == "hybridtraj.synth.simulate_flights"  # simulated flights only
    assert np.isfinite(model.variance_scale) and model.variance_scale > 0
    rng = np.random.default_rng(3)
    t = np.arange(21) * 0.1
    p = np.column_stack([4.0 * t, 2.0 * np.sin(t), 10.0 + 0.5 * t]) + rng.normal(0, 0.05, (21, 3))
    for fallback in ("cv", None):
        f = Predictor.load(fallback=fallback).predict(t, p)
        assert f.positions.shape == (10, 3) and np.all(np.isfinite(f.positions))
        assert np.all(np.linalg.eigvalsh(f.position_cov) > 0)
        # a smooth, almost straight flight: the forecast 1 s ahead lands within a metre of the truth
        assert np.linalg.norm(f.positions[-1] - np.array([12.0, 2 * np.sin(3.0), 11.5])) < 1.0


@pytest.mark.parametrize("ensemble", [False, True], ids=["default", "ensemble"])
def test_the_shipped_models_keep_pace_on_fast_straight_flight(ensemble):
    """A straight line at a steady 15 m/s (20 Hz, 2 cm noise, four headings): the shipped models' forecast
    1 s ahead stays within 0.15 m of the truth along the track. The default before 2026-12-15, trained
    without the `cruise` kind, fell 2.4 m behind, its ensemble 1.8 m (benchmarks/straight_flight.py)."""
    from hybridtraj._paths import default_model_path

    if not default_model_path().is_file():
        pytest.skip("the shipped model is not installed")
    pred = Predictor.load(ensemble=ensemble)
    t = np.arange(0.0, 2.05, 0.05)
    for k, yaw in enumerate(np.linspace(0.0, 2.0 * np.pi, 4, endpoint=False)):
        u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        p = 15.0 * t[:, None] * u + [3.0, -2.0, 10.0] + np.random.default_rng(k).normal(0.0, 0.02, (t.size, 3))
        f = pred.predict(t, p)
        along = float((f.positions[-1] - (15.0 * f.times[-1] * u + [3.0, -2.0, 10.0])) @ u)
        assert abs(along) < 0.15, (yaw, along)


def _circles(B: int, sigma: float, seed: int = 11):
    """B circles (radius 5-30 m, 2-8 m/s) at 10 Hz: noisy 2 s histories and their true next second."""
    rng = np.random.default_rng(seed)
    t = np.tile(0.1 * np.arange(31), (B, 1))
    r, ph = rng.uniform(5, 30, B)[:, None], rng.uniform(0, 2 * np.pi, B)[:, None]
    w = rng.uniform(2, 8, B)[:, None] / r
    truth = np.stack([r * np.cos(w * t + ph), r * np.sin(w * t + ph), 10 + 0 * t], axis=-1)
    return t[:, :21], truth[:, :21] + rng.normal(0, sigma, (B, 21, 3)), truth[:, 21:]


@pytest.mark.parametrize("method", ["default", "ensemble"])
def test_the_ellipsoid_holds_beyond_the_training_noise(method, monkeypatch):
    """At 2 m of noise (GNSS grade; the networks trained on 0.3 m at most) the shipped default's 95% ellipsoid
    0.1 s ahead held 65% of truths (the ensemble's 64%); with each step's variance floored at the front end's
    state propagated without process noise, 95%, as cv's. Within the training range nothing changes."""
    import hybridtraj.learned.forecaster as lf

    t, p, truth = _circles(300, 2.0)
    f = Predictor(method).predict_batch(t, p)
    e = truth - f.positions
    inside = (np.einsum("whi,whij,whj->wh", e, np.linalg.inv(f.position_cov), e) <= 7.815).mean(axis=0)
    assert inside.min() >= 0.9
    t2, p2, _ = _circles(50, 0.05)
    within = Predictor(method).predict_batch(t2, p2).position_cov
    monkeypatch.setattr(lf, "trained_noise", lambda model: float("inf"))  # as before: no floor
    before = Predictor(method)
    g = before.predict_batch(t, p)
    np.testing.assert_array_equal(g.positions, f.positions)  # the mean stays the network's (anchored)
    e = truth - g.positions
    assert (np.einsum("wi,wij,wj->w", e[:, 0], np.linalg.inv(g.position_cov[:, 0]), e[:, 0]) <= 7.815).mean() < 0.8
    np.testing.assert_array_equal(before.predict_batch(t2, p2).position_cov, within)


def test_the_noise_limit_follows_the_model_record():
    from hybridtraj.learned.dataset import MAX_NOISE
    from hybridtraj.learned.forecaster import trained_noise

    m = _model()
    assert trained_noise(m) == MAX_NOISE == 0.3  # a record that does not say: the default of build_windows
    m.info = {"data": {"max_noise": 1.5}}
    assert trained_noise(m) == 1.5 and LearnedForecaster(m).noise_limit == 1.5
    m.info = {"data": {"max_noise": True}}
    assert trained_noise(m) == MAX_NOISE
    assert trained_noise(load_checkpoint(str(default_model_path()))) == MAX_NOISE
