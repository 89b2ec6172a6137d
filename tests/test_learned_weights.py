"""A learned model's weights without torch: the shape table of ``ModelConfig.parameter_shapes`` and the
two forms of ``LearnedModel`` (NumPy weights, a torch network built on first use) (hybridtraj.learned.model)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster, LearnedModel, ModelConfig, Normalizer, TrajectoryRNN
from hybridtraj.learned.features import FEATURE_KINDS, feature_size

pytestmark = pytest.mark.usefixtures("torch_one_thread")


# ---------------------------------------------------------------- the shape table
@pytest.mark.parametrize("features", FEATURE_KINDS)
@pytest.mark.parametrize("uncertainty", [False, True])
@pytest.mark.parametrize("num_layers", [1, 2, 3])
@pytest.mark.parametrize("bidirectional", [False, True])
@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_parameter_shapes_equal_the_torch_state_dict(cell, bidirectional, num_layers, uncertainty, features):
    cfg = ModelConfig(
        features=features,
        hidden_size=5,
        num_layers=num_layers,
        cell=cell,
        bidirectional=bidirectional,
        uncertainty=uncertainty,
    )
    table = cfg.parameter_shapes()
    torch_shapes = [(k, tuple(v.shape)) for k, v in cfg.build().state_dict().items()]
    assert list(table.items()) == torch_shapes  # names, shapes and order


def test_parameter_shapes_of_the_default_configuration():
    shapes = ModelConfig(features="vel", hidden_size=4, num_layers=1).parameter_shapes()
    assert shapes == {
        "gru1.weight_ih_l0": (12, 3),
        "gru1.weight_hh_l0": (12, 4),
        "gru1.bias_ih_l0": (12,),
        "gru1.bias_hh_l0": (12,),
        "gru2.weight_ih_l0": (12, 4),
        "gru2.weight_hh_l0": (12, 4),
        "gru2.bias_ih_l0": (12,),
        "gru2.bias_hh_l0": (12,),
        "fc.weight": (3, 4),
        "fc.bias": (3,),
        "var_head.weight": (2, 4),
        "var_head.bias": (2,),
    }


# ---------------------------------------------------------------- LearnedModel
def _cfg(**kw) -> ModelConfig:
    return ModelConfig(**{"features": "vel+acc", "hidden_size": 6, "num_layers": 2, **kw})


def _norm(cfg: ModelConfig) -> Normalizer:
    x = np.random.default_rng(0).normal(size=(40, 21, feature_size(cfg.features)))
    return Normalizer.fit(x, cfg.normalisation)


def _random_weights(cfg: ModelConfig, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.normal(scale=0.3, size=s).astype(np.float32) for k, s in cfg.parameter_shapes().items()}


def test_model_from_weights_builds_its_net_on_first_use():
    cfg = _cfg()
    w = _random_weights(cfg)
    model = LearnedModel(cfg, _norm(cfg), 1.5, weights=w, variance_scale=0.8, info={"note": "x"})
    assert (model.output_scale, model.variance_scale, model.info) == (1.5, 0.8, {"note": "x"})
    assert repr(model).endswith("output_scale=1.5, holds=weights)")
    got = model.weights
    assert list(got) == list(cfg.parameter_shapes())
    for k, a in got.items():
        assert a.dtype == np.float32 and not a.flags.writeable
        np.testing.assert_array_equal(a, w[k])
    w["fc.bias"][:] = 99.0  # the model keeps copies
    assert not np.any(model.weights["fc.bias"] == 99.0)
    net = model.net
    assert isinstance(net, TrajectoryRNN) and not net.training
    assert model.net is net  # built once
    assert repr(model).endswith("holds=net)")
    for k, v in net.state_dict().items():
        np.testing.assert_array_equal(v.numpy(), got[k])


def test_weights_follow_the_net_once_it_exists():
    cfg = _cfg(uncertainty=False)
    net = cfg.build()
    model = LearnedModel(cfg, _norm(cfg), 1.0, net)
    with torch.no_grad():
        net.fc.bias.fill_(0.25)  # training changes the parameters in place
    w = model.weights
    np.testing.assert_array_equal(w["fc.bias"], np.full(3, 0.25, np.float32))
    assert w["fc.bias"].flags.writeable  # a copy, the caller's
    w["fc.bias"][:] = 1.0
    assert torch.all(net.fc.bias == 0.25)


@pytest.mark.parametrize("frame", ["world", "heading"])
def test_numpy_and_torch_engines_agree_on_a_model_from_weights(frame):
    cfg = _cfg(frame=frame)
    model = LearnedModel(cfg, _norm(cfg), 1.3, weights=_random_weights(cfg, seed=1))
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.05, 0.12, size=(3, 25)), axis=1)
    p = rng.normal(scale=3.0, size=(3, 1, 3)) * t[..., None] + rng.normal(scale=0.02, size=(3, 25, 3))
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    a = LearnedForecaster(model, KalmanFrontEnd(), engine="numpy").predict(t, p, fut)
    b = LearnedForecaster(model, KalmanFrontEnd(), engine="torch").predict(t, p, fut)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-4)
    np.testing.assert_allclose(a.position_cov, b.position_cov, rtol=1e-4, atol=1e-9)


# ---------------------------------------------------------------- refusals
def test_exactly_one_of_net_and_weights():
    cfg = _cfg()
    with pytest.raises(ValueError, match="give exactly one of net .* and weights .*; got neither"):
        LearnedModel(cfg, _norm(cfg), 1.0)
    with pytest.raises(ValueError, match="give exactly one of net .* and weights .*; got both"):
        LearnedModel(cfg, _norm(cfg), 1.0, cfg.build(), weights=_random_weights(cfg))


def test_config_must_be_a_model_config():
    cfg = _cfg()
    with pytest.raises(TypeError, match="config must be a ModelConfig; got dict"):
        LearnedModel(cfg.to_dict(), _norm(cfg), 1.0, weights=_random_weights(cfg))  # type: ignore[arg-type]


def test_net_must_be_a_trajectory_rnn_of_the_configuration():
    cfg = _cfg()
    with pytest.raises(TypeError, match="net must be a TrajectoryRNN; got Linear"):
        LearnedModel(cfg, _norm(cfg), 1.0, torch.nn.Linear(2, 2))  # type: ignore[arg-type]
    with pytest.raises(
        ValueError,
        match=r"net must have the architecture of config .*; parameter gru1.weight_ih_l0: config needs shape "
        r"\(18, 9\), the net has \(36, 9\)",
    ):
        LearnedModel(cfg, _norm(cfg), 1.0, _cfg(hidden_size=12).build())
    with pytest.raises(ValueError, match="parameter var_head.weight: config needs shape none, the net has"):
        LearnedModel(_cfg(uncertainty=False), _norm(cfg), 1.0, cfg.build())


def test_weights_must_be_a_mapping():
    cfg = _cfg()
    with pytest.raises(TypeError, match="weights must be a mapping of parameter names to arrays; got list"):
        LearnedModel(cfg, _norm(cfg), 1.0, weights=list(_random_weights(cfg).values()))  # type: ignore[arg-type]


def test_weights_must_match_the_configuration():
    cfg = _cfg()
    w = _random_weights(cfg)
    w.pop("fc.bias")
    w["evil.weight"] = np.zeros(2, np.float32)
    with pytest.raises(
        ValueError, match=r"weights do not match .* \(missing \['fc.bias'\], unexpected \['evil.weight'\]\)"
    ):
        LearnedModel(cfg, _norm(cfg), 1.0, weights=w)


@pytest.mark.parametrize(
    "bad, got",
    [
        (np.zeros((3, 5), np.float32), r"float32 \(3, 5\)"),
        (np.zeros((3, 6), np.int64), r"int64 \(3, 6\)"),
        (np.full((3, 6), np.nan, np.float32), r"float32 \(3, 6\)"),
    ],
    ids=["shape", "dtype", "nan"],
)
def test_each_weight_must_be_finite_floats_of_its_shape(bad, got):
    cfg = _cfg()
    w = _random_weights(cfg)
    w["fc.weight"] = bad
    with pytest.raises(ValueError, match=rf"weight fc.weight must be finite floats of shape \(3, 6\); got {got}"):
        LearnedModel(cfg, _norm(cfg), 1.0, weights=w)


def test_float64_weights_are_kept_as_float32():
    cfg = _cfg()
    w = {k: v.astype(np.float64) for k, v in _random_weights(cfg).items()}
    model = LearnedModel(cfg, _norm(cfg), 1.0, weights=w)
    assert all(a.dtype == np.float32 for a in model.weights.values())
