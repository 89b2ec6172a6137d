"""ONNX export: onnxruntime reproduces the torch forward map of a learned model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridtraj.learned.export import export_onnx
from hybridtraj.learned.model import LearnedModel, ModelConfig, Normalizer, displacements

ort = pytest.importorskip("onnxruntime")


def _model(uncertainty: bool, features: str = "vel+acc+levels", offset: bool = False) -> LearnedModel:
    torch.manual_seed(0)
    cfg = ModelConfig(
        features=features, hidden_size=12, num_layers=2, uncertainty=uncertainty, residual=True, offset=offset
    )
    net = cfg.build()
    with torch.no_grad():  # non-trivial output layer, so the test can fail
        net.fc.weight.normal_(0, 0.3)
        if offset:
            net.offset_head.weight.normal_(0, 0.3)
    x = np.random.default_rng(1).normal(size=(200, 21, net.gru1.input_size))
    return LearnedModel(cfg, Normalizer.fit(x, "white"), 1.7, net, 1.3)


@pytest.mark.parametrize("uncertainty", [True, False])
def test_onnxruntime_matches_torch(tmp_path, uncertainty):
    model = _model(uncertainty)
    path = export_onnx(model, tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(2)
    for B in (1, 7, 300):  # the batch axis is dynamic
        x = rng.normal(size=(B, 21, 11)).astype(np.float32)
        v0 = rng.normal(0, 5, size=(B, 3)).astype(np.float32)
        out = sess.run(None, {"features": x, "v0": v0})
        with torch.no_grad():
            d, v, lv = displacements(model, torch.as_tensor(x), torch.as_tensor(v0))
        assert len(out) == (3 if uncertainty else 2)
        np.testing.assert_allclose(out[0], d.numpy(), rtol=0, atol=1e-5)  # metres
        np.testing.assert_allclose(out[1], v.numpy(), rtol=0, atol=1e-5)
        if uncertainty:
            np.testing.assert_allclose(out[2], lv.numpy(), rtol=0, atol=1e-5)


def test_onnx_graph_holds_the_start_offset(tmp_path):
    model = _model(True, features="raw", offset=True)
    sess = ort.InferenceSession(str(export_onnx(model, tmp_path / "m.onnx")), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(3)
    x = rng.normal(size=(5, 21, 14)).astype(np.float32)
    v0 = rng.normal(0, 5, size=(5, 3)).astype(np.float32)
    out = sess.run(None, {"features": x, "v0": v0})
    with torch.no_grad():
        d, _, _ = displacements(model, torch.as_tensor(x), torch.as_tensor(v0))
        off = model.net.forward_all(model.normalizer.apply(torch.as_tensor(x)))[2]
    assert torch.abs(off).max() > 1e-2  # the offset is not nothing
    np.testing.assert_allclose(out[0], d.numpy(), rtol=0, atol=1e-5)


def test_shipped_model_export_command_matches_torch_and_the_default_engine(tmp_path):
    """`hybridtraj export --onnx` writes the shipped model; onnxruntime reproduces the torch forward map
    and the compiled default engine to 1e-5 m on real front-end features."""
    from hybridtraj.cli import main
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.learned import LearnedForecaster, default_model_path, load_checkpoint
    from hybridtraj.learned.features import heading, rotate_features, to_heading, window_features
    from hybridtraj.synth import simulate_flights

    out = tmp_path / "shipped.onnx"
    assert main(["export", "--onnx", str(out)]) == 0
    model = load_checkpoint(default_model_path())
    sim = simulate_flights(3, duration=20.0, rate=10.0, seed=5)
    rng = np.random.default_rng(3)
    idx = rng.integers(0, sim.times.shape[0] - 21, 40)[:, None] + np.arange(21)
    t = sim.times[idx]
    p = sim.positions[rng.integers(0, 3, 40)[:, None], idx] + rng.normal(0, 0.05, (40, 21, 3))
    f = window_features(KalmanFrontEnd(), t - t[:, -1:], p - p[:, -1:], model.config.features)
    xw, vw = f.x, f.velocity
    if model.config.frame == "heading":  # what the network sees: each history in its heading frame
        c, s = heading(vw)
        xw, vw = rotate_features(xw, model.config.features, c, s), to_heading(vw, c, s)
    x, v0 = xw.astype(np.float32), vw.astype(np.float32)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    d_ort, v_ort, lv_ort = sess.run(None, {"features": x, "v0": v0})
    with torch.no_grad():
        d_t, _, lv_t = displacements(model, torch.as_tensor(x), torch.as_tensor(v0))
    d_np, _, lv_np = LearnedForecaster(model)._network(xw, vw, None)
    assert np.abs(d_t.numpy()).max() > 0.5  # real displacements, not a vacuous comparison
    np.testing.assert_allclose(d_ort, d_t.numpy(), rtol=0, atol=1e-5)
    np.testing.assert_allclose(lv_ort, lv_t.numpy(), rtol=0, atol=1e-5)
    np.testing.assert_allclose(d_ort, d_np, rtol=0, atol=1e-5)


def test_the_graph_records_the_variance_scale_its_logvar_lacks(tmp_path):
    """The graph returns the raw log-variance; the calibration factor was nowhere in the file."""
    onnx = pytest.importorskip("onnx")
    model = _model(True)
    path = export_onnx(model, tmp_path / "m.onnx")
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert float(props["variance_scale"]) == model.variance_scale == 1.3
    assert props["frame"] == "world" and props["features"] == "vel+acc+levels"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert sess.get_modelmeta().custom_metadata_map["variance_scale"] == props["variance_scale"]
