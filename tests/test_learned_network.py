"""The learned network and its forward map: ``TrajectoryRNN``, ``ModelConfig``, ``Normalizer``,
``integrate`` and ``displacements`` (hybridtraj.learned.network / model / numpy_rnn)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridtraj.learned import TrajectoryRNN, gru_encoder_decoder
from hybridtraj.learned.features import FEATURE_KINDS, STEP, feature_size
from hybridtraj.learned.model import LearnedModel, ModelConfig, Normalizer, displacements, integrate

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _x(B: int, F: int, seed: int, N: int = 21) -> torch.Tensor:
    return torch.as_tensor(np.random.default_rng(seed).normal(size=(B, N, F)), dtype=torch.float32)


# ---------------------------------------------------------------- TrajectoryRNN
@pytest.mark.parametrize("cell", ["gru", "lstm"])
@pytest.mark.parametrize("bidirectional", [False, True])
@pytest.mark.parametrize("uncertainty", [False, True])
@pytest.mark.parametrize("num_layers", [1, 2])
def test_output_shapes(cell, bidirectional, uncertainty, num_layers):
    torch.manual_seed(0)
    net = TrajectoryRNN(
        5, 8, num_layers, horizon=7, dropout=0.5, cell=cell, bidirectional=bidirectional, uncertainty=uncertainty
    ).eval()
    with torch.no_grad():
        y, lv = net(_x(4, 5, seed=1))
    assert y.shape == (4, 7, 3) and torch.isfinite(y).all()
    if uncertainty:
        assert lv is not None and lv.shape == (4, 7, 2) and torch.isfinite(lv).all()
        assert net.var_head is not None
    else:
        assert lv is None and net.var_head is None
    # the published parameter names
    names = set(net.state_dict())
    assert {"gru1.weight_ih_l0", "gru2.weight_hh_l0", "fc.weight", "fc.bias"} <= names
    assert any(k.endswith("_reverse") for k in names if k.startswith("gru1.")) == bidirectional
    assert not any(k.endswith("_reverse") for k in names if k.startswith("gru2."))
    assert isinstance(net.gru1, torch.nn.GRU if cell == "gru" else torch.nn.LSTM)


def test_batch_rows_are_independent():
    torch.manual_seed(0)
    net = TrajectoryRNN(3, 8, 2, uncertainty=True).eval()
    x = _x(5, 3, seed=2)
    with torch.no_grad():
        y, lv = net(x)
        y2, lv2 = net(x[2:3])
    torch.testing.assert_close(y[2:3], y2, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(lv[2:3], lv2, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
@pytest.mark.parametrize("num_layers", [1, 2])
def test_bidirectional_encoder_sums_final_states_per_layer(cell, num_layers):
    torch.manual_seed(3)
    net = TrajectoryRNN(4, 6, num_layers, horizon=5, cell=cell, bidirectional=True).eval()
    x = _x(3, 4, seed=4)
    with torch.no_grad():
        y, _ = net(x)
        _, state = net.gru1(x)
        # PyTorch orders h_n as (layer0 fwd, layer0 bwd, layer1 fwd, ...)
        if cell == "lstm":
            h, c = state
            init = (h[0::2] + h[1::2], c[0::2] + c[1::2])
        else:
            init = state[0::2] + state[1::2]
        out, _ = net.gru2(torch.zeros(3, 5, 6), init)
        ref = net.fc(out)
    torch.testing.assert_close(y, ref, rtol=1e-6, atol=1e-6)


def test_invalid_cell():
    with pytest.raises(ValueError, match="cell must be 'gru' or 'lstm'; got 'rnn'"):
        TrajectoryRNN(3, 8, 1, cell="rnn")


@pytest.mark.parametrize("num_layers", [1, 2])
def test_numpy_forward_matches_torch(num_layers):
    torch.manual_seed(5)
    net = TrajectoryRNN(3, 8, num_layers, horizon=10, dropout=0.5).eval()
    x = np.random.default_rng(6).normal(size=(4, 21, 3))
    with torch.no_grad():
        y, _ = net(torch.as_tensor(x, dtype=torch.float32))
    w = {k: v.numpy() for k, v in net.state_dict().items()}
    ref = gru_encoder_decoder(w, x)
    assert ref.shape == (4, 10, 3) and ref.dtype == np.float64
    np.testing.assert_allclose(y.numpy(), ref, rtol=0, atol=1e-5)
    # a different horizon runs the decoder for that many steps: its first steps are unchanged
    np.testing.assert_allclose(gru_encoder_decoder(w, x, horizon=4), ref[:, :4], rtol=0, atol=1e-12)


# ---------------------------------------------------------------- ModelConfig
@pytest.mark.parametrize("features", FEATURE_KINDS)
def test_build_residual_starts_at_constant_velocity(features):
    torch.manual_seed(7)
    cfg = ModelConfig(features=features, hidden_size=8, num_layers=2, uncertainty=True)
    net = cfg.build()
    assert torch.count_nonzero(net.fc.weight) == 0 and torch.count_nonzero(net.fc.bias) == 0
    F = feature_size(features)
    assert net.gru1.input_size == F
    norm = Normalizer.fit(np.random.default_rng(8).normal(size=(30, 21, F)), "white")
    model = LearnedModel(cfg, norm, 2.5, net)
    net.eval()
    v0 = torch.as_tensor(np.random.default_rng(9).normal(scale=3.0, size=(6, 3)), dtype=torch.float32)
    with torch.no_grad():
        d, v, lv = displacements(model, _x(6, F, seed=10), v0)
    assert d.shape == v.shape == (6, 10, 3) and lv.shape == (6, 10, 2)
    assert torch.equal(v, v0[:, None].expand(6, 10, 3))  # residual zero: exactly the baseline velocity
    k = torch.arange(1, 11, dtype=torch.float32)
    torch.testing.assert_close(d, v0[:, None] * k[None, :, None] * 0.1, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("cell, bidirectional", [("gru", False), ("lstm", False), ("gru", True)])
def test_offset_head_reads_the_encoders_final_top_layer_state(cell, bidirectional):
    torch.manual_seed(3)
    net = TrajectoryRNN(5, 8, 2, horizon=4, cell=cell, bidirectional=bidirectional, uncertainty=True, offset=True)
    net.eval()
    torch.nn.init.normal_(net.offset_head.weight, std=0.5)
    x = _x(3, 5, seed=4)
    with torch.no_grad():
        y, lv, off = net.forward_all(x)
        y1, lv1 = net(x)  # forward is forward_all without the offset
        _, state = net.gru1(x)
    h = state[0] if cell == "lstm" else state
    top = h[-1] if not bidirectional else h.view(2, 2, 3, 8).sum(dim=1)[-1]
    torch.testing.assert_close(off, net.offset_head(top))
    assert off.shape == (3, 3) and torch.equal(y, y1) and torch.equal(lv, lv1)
    assert TrajectoryRNN(5, 8, 1).forward_all(x)[2] is None


def test_offset_model_starts_at_the_baseline_and_shifts_every_step():
    torch.manual_seed(5)
    cfg = ModelConfig(features="raw", hidden_size=8, num_layers=1, offset=True)
    net = cfg.build().eval()
    assert torch.count_nonzero(net.offset_head.weight) == 0 and torch.count_nonzero(net.offset_head.bias) == 0
    assert cfg.parameter_shapes()["offset_head.weight"] == (3, 8)
    assert list(cfg.parameter_shapes()) == list(net.state_dict())
    norm = Normalizer.fit(np.random.default_rng(6).normal(size=(30, 21, 14)), "white")
    model = LearnedModel(cfg, norm, 2.0, net)
    x, v0 = _x(4, 14, seed=7), torch.ones(4, 3)
    with torch.no_grad():
        d0, v_0, _ = displacements(model, x, v0)
        torch.nn.init.normal_(net.offset_head.bias, std=1.0)
        d1, v_1, _ = displacements(model, x, v0)
    torch.testing.assert_close(d0, integrate(v0, v_0, 0.1))  # zero head: no correction
    assert torch.equal(v_0, v_1)  # the offset moves positions, not velocities
    shift = 2.0 * 0.1 * net.offset_head.bias.detach()  # output scale x step x head
    torch.testing.assert_close(d1 - d0, shift.expand(4, 10, 3), rtol=0, atol=1e-6)


def test_build_absolute_does_not_zero_the_head():
    torch.manual_seed(0)
    net = ModelConfig(hidden_size=8, num_layers=1, residual=False).build()
    assert torch.count_nonzero(net.fc.weight) > 0


def test_displacements_absolute_and_scaled():
    torch.manual_seed(11)
    cfg = ModelConfig(features="vel", hidden_size=8, num_layers=1, residual=False, uncertainty=False)
    net = cfg.build().eval()
    norm = Normalizer("max", np.zeros(3), np.eye(3), 4.0)
    model = LearnedModel(cfg, norm, 3.0, net)
    x = _x(2, 3, seed=12)
    v0 = torch.ones(2, 3)
    with torch.no_grad():
        d, v, lv = displacements(model, x, v0)
        out, _ = net(x / 4.0)
    assert lv is None
    torch.testing.assert_close(v, 3.0 * out)  # no baseline added
    torch.testing.assert_close(d, integrate(v0, v, 0.1))


def test_integrate_is_the_trapezoidal_rule():
    rng = np.random.default_rng(13)
    v0 = rng.normal(size=(4, 3))
    v = rng.normal(size=(4, 10, 3))
    dt = 0.1
    d = integrate(torch.as_tensor(v0), torch.as_tensor(v), dt).numpy()
    full = np.concatenate([v0[:, None], v], axis=1)  # velocity at 0, dt, ..., 10 dt
    ref = np.stack([np.trapezoid(full[:, : k + 1], dx=dt, axis=1) for k in range(1, 11)], axis=1)
    np.testing.assert_allclose(d, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(features="acc"),
            r"features must be one of \('vel', 'pos', 'vel\+acc', 'vel\+acc\+levels', 'bank', 'raw'\); got 'acc'",
        ),
        (dict(normalisation="l2"), "normalisation must be 'white' or 'max'; got 'l2'"),
        (dict(cell="rnn"), "cell must be 'gru' or 'lstm'; got 'rnn'"),
    ],
)
def test_invalid_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(hidden_size=0), "hidden_size"),
        (dict(num_layers=0), "num_layers"),
        (dict(dropout=1.5), "dropout"),
        (dict(horizon=0), "horizon"),
        (dict(step=0.0), "step"),
    ],
)
def test_invalid_numeric_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kwargs)


def test_config_dict_round_trip():
    cfg = ModelConfig(features="vel", hidden_size=16, num_layers=3, cell="lstm", bidirectional=True, residual=False)
    d = cfg.to_dict()
    assert d["hidden_size"] == 16 and d["cell"] == "lstm" and d["step"] == STEP
    assert ModelConfig(**d) == cfg


# ---------------------------------------------------------------- Normalizer
def test_white_normalizer_whitens():
    rng = np.random.default_rng(14)
    A = rng.normal(size=(4, 4))
    x = rng.normal(size=(400, 21, 4)) @ A.T + np.array([1.0, -2.0, 3.0, 0.5])
    norm = Normalizer.fit(x, "white")
    assert norm.mode == "white" and norm.scale == 1.0
    z = norm.apply(torch.as_tensor(x)).numpy().reshape(-1, 4)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.cov(z, rowvar=False), np.eye(4), atol=1e-6)


def test_max_normalizer_scales_to_unit_max():
    x = np.random.default_rng(15).normal(scale=7.0, size=(50, 21, 3))
    norm = Normalizer.fit(x, "max")
    assert norm.mode == "max" and norm.scale == pytest.approx(np.abs(x).max())
    z = norm.apply(torch.as_tensor(x)).numpy()
    assert np.abs(z).max() == pytest.approx(1.0)
    # all-zero features do not divide by zero
    assert Normalizer.fit(np.zeros((2, 21, 3)), "max").scale == 1.0


@pytest.mark.parametrize("mode", ["white", "max"])
def test_normalizer_dict_round_trip(mode):
    x = np.random.default_rng(16).normal(size=(40, 21, 3))
    norm = Normalizer.fit(x, mode)
    back = Normalizer.from_dict(norm.to_dict())
    xt = torch.as_tensor(x[:3])
    assert back.mode == norm.mode and back.scale == norm.scale
    torch.testing.assert_close(back.apply(xt), norm.apply(xt), rtol=0, atol=0)
