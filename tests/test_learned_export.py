"""ONNX export: onnxruntime reproduces the torch forward map of a learned model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridtraj.learned.export import export_onnx
from hybridtraj.learned.model import LearnedModel, ModelConfig, Normalizer, displacements

ort = pytest.importorskip("onnxruntime")


def _model(uncertainty: bool, features: str = "vel+acc+levels") -> LearnedModel:
    torch.manual_seed(0)
    cfg = ModelConfig(features=features, hidden_size=12, num_layers=2, uncertainty=uncertainty, residual=True)
    net = cfg.build()
    with torch.no_grad():  # non-trivial output layer, so the test can fail
        net.fc.weight.normal_(0, 0.3)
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
