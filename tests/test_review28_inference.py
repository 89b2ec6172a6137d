"""Review 28 of the learned forecaster's inference engines: every engine that accepts a model agrees with
the torch module, the others refuse it by name, and odd windows and bad forecast times are handled."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hybridtraj import ValidationError
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.blend import BlendedForecaster
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster, LearnedModel, ModelConfig, Normalizer, default_model_path
from hybridtraj.learned.checkpoint import load_checkpoint
from hybridtraj.learned.features import FEATURE_KINDS, feature_size, window_features
from hybridtraj.learned.fused import FusedForecaster, fusable
from hybridtraj.learned.numpy_rnn import NumpyGRUNet

torch = pytest.importorskip("torch")
pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _histories(B: int, seed: int, N: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """B noisy curved histories (B, N), (B, N, 3) with irregular timing, far from the origin."""
    rng = np.random.default_rng(seed)
    t = 50.0 + np.cumsum(rng.uniform(0.05, 0.12, (B, N)), axis=1)
    tt = (t - t[:, :1])[..., None]
    v, a = rng.normal(0, 4, (B, 1, 3)), rng.normal(0, 3, (B, 1, 3))
    p = rng.normal(0, 100, (B, 1, 3)) + v * tt + 0.5 * a * tt**2 + rng.normal(0, 0.05, (B, N, 3))
    return t, p


def _model(seed: int = 0, train_mode: bool = False, **kw) -> LearnedModel:
    """A small model of the library's own constructors with EVERY parameter random (the offset head and a
    residual head start at zero otherwise, and a comparison of engines could not fail), normalised on the
    features of a few histories."""
    torch.manual_seed(seed)
    cfg = ModelConfig(**{"hidden_size": 8, "num_layers": 2, "dropout": 0.5, **kw})
    net = cfg.build()
    with torch.no_grad():
        for p in net.parameters():
            p.normal_(0.0, 0.4)
    t, p = _histories(10, 99)
    x = window_features(KalmanFrontEnd(), t - t[:, -1:], p - p[:, -1:], cfg.features).x
    return LearnedModel(cfg, Normalizer.fit(x, cfg.normalisation), 1.3, net.train(train_mode), 1.2)


def _close(a, b, atol: float = 2e-5, rows: slice = slice(None)) -> None:
    """Forecasts a and b (the rows ``rows`` of b) equal to the float32 rounding of a network."""
    np.testing.assert_allclose(a.positions, b.positions[rows], rtol=0, atol=atol)
    np.testing.assert_allclose(a.velocities, b.velocities[rows], rtol=0, atol=5 * atol)
    scale = np.abs(b.position_cov[rows]).max()
    np.testing.assert_allclose(a.position_cov, b.position_cov[rows], rtol=0, atol=1e-5 * scale)


#: (residual, uncertainty, normalisation): all eight, two per feature kind and frame (each four times in all)
FLAGS = list(itertools.product((False, True), (False, True), ("white", "max")))
PAIRS = list(itertools.product(FEATURE_KINDS, ("world", "heading")))


@pytest.mark.parametrize(("features", "frame"), PAIRS)
def test_numpy_engine_is_the_torch_module_for_every_gru_configuration(features, frame):
    """Every unidirectional GRU without an offset head (what the NumPy engine takes): its forecasts, means and
    covariances, on and off the network's grid and past its end, equal the torch module's, and a batch equals
    its rows forecast one at a time (the matrix-vector kernel of a stream against the blocks of a batch)."""
    t, p = _histories(5, 1)
    fut = t[:, -1:] + np.array([0.05, 0.1, 0.37, 1.0, 1.6])
    j = PAIRS.index((features, frame))
    for k, (residual, uncertainty, norm) in enumerate([FLAGS[j % 8], FLAGS[(j + 3) % 8]]):
        m = _model(j + k, features=features, frame=frame, residual=residual, uncertainty=uncertainty,
                   normalisation=norm, num_layers=1 + (j + k) % 3)  # fmt: skip
        fast = LearnedForecaster(m, engine="numpy")
        a, b = fast.predict(t, p, fut), LearnedForecaster(m, engine="torch").predict(t, p, fut)
        assert np.abs(a.positions - p[:, -1:]).max() > 0.5  # a real network's forecast
        _close(a, b)
        for i in (0, 4):
            _close(fast.predict(t[i : i + 1], p[i : i + 1], fut[i : i + 1]), a, atol=2e-6, rows=slice(i, i + 1))


@pytest.mark.parametrize(
    "kw", [{"cell": "lstm"}, {"bidirectional": True}, {"offset": True}, {"cell": "lstm", "offset": True}]
)
def test_engines_refuse_what_they_cannot_run(kw):
    """The NumPy network dropped a start-offset head silently (its outputs those of ``net.forward``, which the
    offset is not part of); now it refuses one as it refuses an LSTM or a bidirectional encoder, and so do
    ``engine='numpy'`` and the fused pass, while "auto" runs the torch module."""
    m = _model(3, features="vel", **kw)
    with pytest.raises(ValueError, match="NumpyGRUNet"):
        NumpyGRUNet(m.weights, 10)
    with pytest.raises(ValueError, match="engine 'numpy'"):
        LearnedForecaster(m, engine="numpy")
    assert not fusable(m, KalmanFrontEnd())
    with pytest.raises(ValueError, match="FusedForecaster computes"):
        FusedForecaster(m)
    auto = LearnedForecaster(m)
    assert auto._numpy is None
    t, p = _histories(3, 2)
    _close(auto.predict(t, p, t[:, -1:] + 0.2), LearnedForecaster(m, engine="torch").predict(t, p, t[:, -1:] + 0.2))


def test_numpy_network_of_an_offset_model_would_lose_the_offset():
    """Why the refusal: the offset moves every step of the torch forecast, which the NumPy outputs lacked."""
    m = _model(4, features="vel", offset=True)
    x = torch.as_tensor(np.random.default_rng(0).normal(size=(3, 21, 3)), dtype=torch.float32)
    with torch.no_grad():
        _, _, off = m.net.forward_all(x)
    assert float(off.abs().max()) > 0.1


def test_inference_runs_in_evaluation_mode():
    """A model holding a torch network left in training mode (dropout 0.5 between its layers): every engine
    forecasts without dropout, the same numbers on every call, the torch module's in evaluation mode."""
    t, p = _histories(4, 3)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    m = _model(5, train_mode=True, features="vel+acc", num_layers=3)
    assert m.net.training
    torch_fc = LearnedForecaster(m, engine="torch")
    a = torch_fc.predict(t, p, fut)
    np.testing.assert_array_equal(torch_fc.predict(t, p, fut).positions, a.positions)
    _close(LearnedForecaster(m, engine="numpy").predict(t, p, fut), a)
    _close(FusedForecaster(m).primary.predict(t, p, fut), a)
    lstm = _model(6, train_mode=True, features="vel", cell="lstm", bidirectional=True, offset=True)
    f = LearnedForecaster(lstm)
    np.testing.assert_array_equal(f.predict(t, p, fut).positions, f.predict(t, p, fut).positions)


def test_onnx_graph_is_the_torch_module_for_torch_only_configurations(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    from hybridtraj.learned.export import export_onnx
    from hybridtraj.learned.model import displacements

    rng = np.random.default_rng(7)
    cases = [
        {"cell": "lstm", "bidirectional": True, "offset": True, "features": "raw"},
        {"cell": "gru", "bidirectional": True, "uncertainty": False, "residual": False, "normalisation": "max"},
    ]
    for k, kw in enumerate(cases):
        m = _model(8 + k, train_mode=True, **kw)  # exported in evaluation mode
        path = export_onnx(m, tmp_path / f"m{k}.onnx")
        F = feature_size(m.config.features)
        x, v0 = rng.normal(size=(5, 21, F)).astype(np.float32), rng.normal(0, 3, (5, 3)).astype(np.float32)
        got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"features": x, "v0": v0})
        m.net.eval()
        with torch.no_grad():
            want = [w for w in displacements(m, torch.as_tensor(x), torch.as_tensor(v0)) if w is not None]
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w.numpy(), rtol=0, atol=1e-5)


def _rot(psi: float, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    out = a.copy()
    out[..., 0], out[..., 1] = c * a[..., 0] - s * a[..., 1], s * a[..., 0] + c * a[..., 1]
    return out


@pytest.mark.parametrize("psi", [0.7, np.pi, 2 * np.pi - 1e-9, 2 * np.pi, -np.pi / 2])
def test_a_heading_model_turns_with_the_history_across_the_yaw_wrap(psi):
    """A heading-frame model reads no yaw: a history turned about the vertical (through 2 pi too) is forecast
    turned, by the modular path and the fused pass alike (horizontal variances unchanged)."""
    t, p = _histories(3, 4)
    fut = t[:, -1:] + np.array([0.1, 0.55, 1.0, 1.5])
    m = _model(10, features="vel+acc+levels", frame="heading")
    for fc in (LearnedForecaster(m), FusedForecaster(m)):
        base, turned = fc.predict(t, p, fut), fc.predict(t, _rot(psi, p), fut)
        np.testing.assert_allclose(_rot(-psi, turned.positions), base.positions, rtol=0, atol=1e-6)
        np.testing.assert_allclose(turned.position_cov[..., 2, 2], base.position_cov[..., 2, 2], rtol=1e-6)
        horizontal = np.trace(turned.position_cov[..., :2, :2], axis1=-2, axis2=-1)
        np.testing.assert_allclose(horizontal, np.trace(base.position_cov[..., :2, :2], axis1=-2, axis2=-1), rtol=1e-6)


def test_odd_windows_give_finite_sane_forecasts():
    """A constant position (a zero velocity, whose heading is the world axes), a huge speed, a circle through
    the 2 pi yaw wrap, a vertical climb: the shipped model, fused and modular, and torch-only heading models
    forecast finite numbers near the obvious answer, with positive variances."""
    t = 0.1 * np.arange(30)
    psi = np.linspace(2 * np.pi - 0.3, 2 * np.pi + 0.3, t.size)
    cases = {
        "constant": (np.tile([3.0, -2.0, 1.0], (t.size, 1)), np.zeros(3), 0.05),
        "huge speed": (np.outer(t, [3e4, -2e4, 1e3]), np.array([3e4, -2e4, 1e3]), 10.0),
        "yaw wrap": (np.stack([5 * np.cos(psi), 5 * np.sin(psi), 0 * t], -1), None, None),
        "vertical": (np.outer(t, [0.0, 0.0, 2.0]), np.array([0.0, 0.0, 2.0]), 0.05),
    }
    ship = load_checkpoint(default_model_path())
    fcs = {
        "fused": FusedForecaster(ship),
        "modular": BlendedForecaster(LearnedForecaster(ship), KinematicForecaster("cv")),
    }
    rand = [_model(11, features="vel+acc+levels", frame="heading", cell="lstm", bidirectional=True, offset=True)]
    fut = t[None, -1:] + np.array([[0.1, 0.5, 1.0, 2.0]])
    for name, (p, v, tol) in cases.items():
        got = {k: f.predict(t[None], p[None], fut) for k, f in fcs.items()}
        got.update({f"random {i}": LearnedForecaster(m).predict(t[None], p[None], fut) for i, m in enumerate(rand)})
        for k, f in got.items():
            assert np.isfinite(f.positions).all() and np.isfinite(f.position_cov).all(), (name, k)
            assert (np.linalg.eigvalsh(f.position_cov) > 0).all(), (name, k)
            assert np.sqrt(f.position_cov[0, 2].diagonal()).max() < 3.0, (name, k)  # no exploding variance
            if v is not None and not k.startswith("random"):  # the shipped model: near the straight line
                np.testing.assert_allclose(f.positions[0, 2], p[-1] + v, rtol=0, atol=tol, err_msg=f"{name} {k}")
        _close(got["fused"], got["modular"], atol=1e-4)
    # the heading of a zero velocity is the world axes: a heading model's forecast of a hover is its
    # world-frame twin's (the same weights)
    hover = np.tile([3.0, -2.0, 1.0], (t.size, 1))[None]
    a = LearnedForecaster(_model(12, features="vel", frame="heading")).predict(t[None], hover, fut)
    b = LearnedForecaster(_model(12, features="vel", frame="world")).predict(t[None], hover, fut)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)


@pytest.mark.parametrize("engine", ["learned", "torch", "fused"])
@pytest.mark.parametrize("first", [-0.3, -0.01, 0.0])
def test_a_forecast_time_not_after_the_last_sample_is_named(engine, first):
    """Forecast times at or before the last sample were read off the network's grid extrapolated backwards:
    a covariance that is not positive semi-definite, blamed on the forecast ("position_cov must be ..."), or at
    the last sample itself a silent answer where every other forecaster refuses; now future_times is named."""
    ship = load_checkpoint(default_model_path())
    fc = {
        "learned": lambda: LearnedForecaster(ship),
        "torch": lambda: LearnedForecaster(_model(13, features="vel", cell="lstm")),
        "fused": lambda: FusedForecaster(ship),
    }[engine]()
    t, p = _histories(2, 5)
    fut = t[:, -1:] + np.array([first, 0.5])
    with pytest.raises(ValidationError, match=r"future_times must lie after each history's last sample time"):
        fc.predict(t, p, fut)


@pytest.mark.parametrize("engine", ["learned", "fused"])
def test_bad_inputs_are_named_as_inputs(engine):
    """Unsorted forecast times were reported as the forecast's "times", a NaN sample by the fused pass as its
    model's overflow, and a list of times by the learned forecaster as a bare TypeError."""
    ship = load_checkpoint(default_model_path())
    fc = LearnedForecaster(ship) if engine == "learned" else FusedForecaster(ship)
    t, p = _histories(2, 6)
    with pytest.raises(ValidationError, match=r"^future_times must be strictly increasing"):
        fc.predict(t, p, t[:, -1:] + np.array([0.5, 0.1]))
    with pytest.raises(ValidationError, match=r"^future_times must be finite"):
        fc.predict(t, p, t[:, -1:] + np.array([0.1, np.nan]))
    bad = p.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValidationError, match=r"^positions must be finite.*drop or repair that sample"):
        fc.predict(t, bad, t[:, -1:] + 0.1)
    f = fc.predict(t.tolist(), p.tolist(), (t[:, -1:] + 0.1).tolist())  # sequences are arrays
    assert f.positions.shape == (2, 1, 3)
