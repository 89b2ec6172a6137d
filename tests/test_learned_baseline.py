"""The learned model as a residual on the quadrotor baseline (the hybrid of the physics issue)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridtraj import ValidationError
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster, ModelConfig, TrainConfig, train
from hybridtraj.learned.checkpoint import load_checkpoint, save_checkpoint
from hybridtraj.learned.dataset import baseline_velocities, build_windows
from hybridtraj.learned.export import export_onnx
from hybridtraj.learned.model import displacements
from hybridtraj.physics import QuadrotorForecaster
from hybridtraj.synth import simulate_flights

pytestmark = pytest.mark.usefixtures("restore_torch_threads")  # training sets the thread count


@pytest.fixture(scope="module")
def windows():
    sim = simulate_flights(4, duration=8.0, rate=100.0, seed=2, kinds=("circle", "tour"))
    fe = KalmanFrontEnd()
    return (
        build_windows(sim, np.array([0, 1, 2]), fe, "vel+acc", stride=12, seed=1, baseline="quadrotor"),
        build_windows(sim, np.array([3]), fe, "vel+acc", stride=12, seed=2, baseline="quadrotor"),
    )


def test_config_validates_the_baseline():
    with pytest.raises(ValueError, match="baseline must be one of"):
        ModelConfig(baseline="kalman")
    with pytest.raises(ValueError, match="needs residual=True"):
        ModelConfig(baseline="quadrotor", residual=False)
    assert ModelConfig().baseline == "cv"


def test_windows_carry_the_quadrotor_rollout(windows):
    ws, _ = windows
    assert ws.baseline is not None and ws.baseline.shape == (len(ws), 10, 3)
    assert np.all(np.isfinite(ws.baseline))
    sub = ws.subset(np.arange(len(ws)) < 3)
    assert sub.baseline.shape == (3, 10, 3)


def test_baseline_velocities_are_the_quadrotor_forecasts():
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(21) * 0.1 - 2.0, (2, 1))
    p = np.stack([np.column_stack([2 * t[0], np.sin(t[0]), 0 * t[0]])] * 2) + rng.normal(0, 0.02, (2, 21, 3))
    b = baseline_velocities("quadrotor", KalmanFrontEnd(), t, p)
    f = QuadrotorForecaster().predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    np.testing.assert_allclose(b, f.velocities, atol=1e-6)
    assert baseline_velocities("cv", KalmanFrontEnd(), t, p) is None


def test_untrained_hybrid_reproduces_its_baseline(windows):
    """The output layer starts at zero: before training, the model's velocities are the baseline's."""
    ws, _ = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", baseline="quadrotor")
    from hybridtraj.learned.model import LearnedModel, Normalizer

    model = LearnedModel(cfg, Normalizer.fit(ws.x, "white"), 1.0, cfg.build())
    model.net.eval()
    with torch.no_grad():
        _, v, _ = displacements(
            model,
            torch.as_tensor(ws.x),
            torch.as_tensor(ws.velocity, dtype=torch.float32),
            torch.as_tensor(ws.baseline),
        )
    np.testing.assert_allclose(v.numpy(), ws.baseline, atol=1e-6)


def test_hybrid_trains_saves_loads_and_forecasts(windows, tmp_path):
    ws, vs = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", baseline="quadrotor")
    model = train(cfg, ws, vs, TrainConfig(epochs=3, batch_size=16, seed=0, threads=1), progress=False)
    hist = model.info["history"]
    assert hist[-1]["train_rmse"] < hist[0]["train_rmse"] * 1.05
    path = save_checkpoint(model, tmp_path / "hybrid.npz")
    back = load_checkpoint(path)
    assert back.config.baseline == "quadrotor"
    t = np.arange(21)[None] * 0.1
    p = np.column_stack([3 * t[0], np.cos(t[0]), 5 + 0 * t[0]])[None]
    fc = LearnedForecaster(back)
    f = fc.predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    assert np.all(np.isfinite(f.positions)) and f.position_cov.shape == (1, 10, 3, 3)
    kept = fc._baseline
    g = fc.predict(t + 1000.0, p + 5.0, t[:, -1:] + 1000.0 + 0.1 * np.arange(1, 11))
    assert fc._baseline is kept is not None  # the baseline's optimisation problem is built once
    np.testing.assert_allclose(g.positions - 5.0, f.positions, atol=1e-6)
    with pytest.raises(ValidationError, match="computed outside the network"):
        export_onnx(back, tmp_path / "h.onnx")


def test_training_refuses_windows_without_the_baseline():
    sim = simulate_flights(3, duration=6.0, rate=100.0, seed=1, vehicle="pointmass")
    fe = KalmanFrontEnd()
    ws = build_windows(sim, np.array([0, 1]), fe, "vel+acc", stride=10, seed=1)
    vs = build_windows(sim, np.array([2]), fe, "vel+acc", stride=10, seed=2)
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", baseline="quadrotor")
    with pytest.raises(ValueError, match="carry no baseline velocities"):
        train(cfg, ws, vs, TrainConfig(epochs=1, threads=1), progress=False)


def test_a_stream_passes_its_frame_to_the_quadrotor_baseline(windows):
    """Through the Predictor (histories relative to their last sample) the baseline's warm start knows the
    absolute time and place of each fit, so a stream shifts it by the intervals elapsed."""
    from hybridtraj import Predictor
    from hybridtraj.learned.model import LearnedModel, Normalizer

    ws, _ = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", baseline="quadrotor")
    model = LearnedModel(cfg, Normalizer.fit(ws.x, "white"), 1.0, cfg.build())
    fc = LearnedForecaster(model)
    assert fc.min_history == 1.0  # the baseline's fit window: a Predictor checks its history against it
    with pytest.raises(ValidationError, match="history must cover the 1 s"):
        Predictor(forecaster=fc, history=0.8)
    pred = Predictor(forecaster=fc)
    t = 100.0 + 0.1 * np.arange(30)
    p = np.column_stack([2 * t, np.cos(t), 5 + 0 * t])
    for k in range(20):
        pred.update(t[k], p[k])
    for k in range(20, 23):
        pred.update(t[k], p[k])
        pred.forecast()
        t_last, p_last, _ = fc._baseline._last
        assert t_last == pytest.approx(t[k]) and np.allclose(p_last, p[k])


def test_a_residual_on_the_coordinated_turn_starts_from_it():
    """``baseline="ct"``: the windows carry ct's velocities, the untrained network forecasts them, and its
    forecaster's positions are ct's (the trapezoidal rule of ct's velocities against ct's closed form, a few
    millimetres apart on a 1.5 g circle), not cv's; a few steps of training lower the loss."""
    from hybridtraj.baselines import KinematicForecaster
    from hybridtraj.learned.model import LearnedModel, Normalizer

    sim = simulate_flights(4, duration=8.0, rate=100.0, seed=2, kinds=("circle", "agile"), vehicle="pointmass")
    fe = KalmanFrontEnd()
    ws = build_windows(sim, np.array([0, 1, 2]), fe, "vel+acc", stride=12, seed=1, baseline="ct")
    vs = build_windows(sim, np.array([3]), fe, "vel+acc", stride=12, seed=2, baseline="ct")
    assert ws.baseline is not None and ws.baseline.shape == (len(ws), 10, 3)
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", baseline="ct")
    model = LearnedModel(cfg, Normalizer.fit(ws.x, "white"), 1.0, cfg.build())
    radius, speed = 5.0, np.sqrt(1.5 * 9.81 * 5.0)
    t = np.arange(21)[None] * 0.1
    th = speed / radius * t[0]
    p = np.column_stack([radius * np.cos(th), radius * np.sin(th), 5.0 + 0 * th])[None]
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = LearnedForecaster(model).predict(t, p, fut)
    ct = KinematicForecaster("ct", fe).predict(t, p, fut)
    cv = KinematicForecaster("cv", fe).predict(t, p, fut)
    np.testing.assert_allclose(f.velocities, ct.velocities, atol=1e-5)
    assert np.abs(f.positions - ct.positions).max() < 0.02
    assert np.abs(f.positions - cv.positions).max() > 1.0
    trained = train(cfg, ws, vs, TrainConfig(epochs=3, batch_size=16, seed=0, threads=1), progress=False)
    hist = trained.info["history"]
    assert hist[-1]["train_rmse"] < hist[0]["train_rmse"]
