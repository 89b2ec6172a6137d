"""Inference needs no torch: ``Predictor.load()`` and a user checkpoint load and forecast in a fresh
interpreter that never imports torch (hybridtraj.learned: lazy names, NumPy weights, the NumPy engine)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import hybridtraj.learned
from hybridtraj import Predictor
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster, LearnedModel, ModelConfig, Normalizer, save_checkpoint
from hybridtraj.learned.features import window_features

pytestmark = pytest.mark.usefixtures("torch_one_thread")

ROOT = Path(__file__).resolve().parents[1]

#: Run in a fresh interpreter: stream samples into a predictor, forecast, and report the forecast and
#: whether torch got imported. ``PATH`` is a checkpoint, or None for the shipped model.
_SCRIPT = """
import json, sys
import numpy as np
from hybridtraj import Predictor

path = {path!r}
t = np.arange(25) * 0.1
p = np.column_stack([3.0 * t, 2.0 * np.sin(t), 10.0 + 0.5 * t])
pred = Predictor.load(path)
for ti, pi in zip(t, p):
    pred.update(ti, pi)
f = pred.forecast()
net = Predictor.load(path, fallback=None).predict_batch(np.stack([t, t]), np.stack([p, p + 1.0]))
out = {{"positions": f.positions.tolist(), "cov": f.position_cov.tolist(), "net": net.positions.tolist()}}
if path is not None:  # the learned package itself, and a save / load round trip
    from hybridtraj.learned import LearnedForecaster, load_checkpoint, save_checkpoint
    model = load_checkpoint(path)
    again = load_checkpoint(save_checkpoint(model, path + ".copy.npz"))
    g = LearnedForecaster(again).predict(t[None], p[None], t[None, -1:] + 0.1 * np.arange(1, 11))
    out["round_trip"] = g.positions[0].tolist()
out["torch"] = "torch" in sys.modules
print(json.dumps(out))
"""


def _run(path: Path | None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    script = _SCRIPT.format(path=None if path is None else str(path))
    res = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300, check=False
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _history():
    t = np.arange(25) * 0.1
    return t, np.column_stack([3.0 * t, 2.0 * np.sin(t), 10.0 + 0.5 * t])


def _user_checkpoint(path: Path, **kw) -> Path:
    """A small trained-looking checkpoint (random head), saved with torch in this process."""
    torch.manual_seed(0)
    cfg = ModelConfig(**{"features": "vel+acc+levels", "hidden_size": 8, "num_layers": 2, **kw})
    net = cfg.build()
    torch.nn.init.normal_(net.fc.weight, std=0.3)
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.05, 0.12, size=(12, 25)), axis=1)
    p = rng.normal(scale=3.0, size=(12, 1, 3)) * t[..., None] + rng.normal(scale=0.02, size=(12, 25, 3))
    x = window_features(KalmanFrontEnd(), t - t[:, -1:], p - p[:, -1:], cfg.features).x
    return save_checkpoint(LearnedModel(cfg, Normalizer.fit(x, cfg.normalisation), 1.3, net.eval(), 0.9), path)


def test_shipped_model_forecasts_without_torch():
    out = _run(None)
    assert out["torch"] is False
    t, p = _history()
    ref = Predictor.load().predict(t, p)  # the same forecast in this process, where torch is loaded
    np.testing.assert_allclose(out["positions"], ref.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["cov"], ref.position_cov, rtol=1e-9, atol=0)


def test_user_checkpoint_forecasts_without_torch(tmp_path):
    path = _user_checkpoint(tmp_path / "user.npz")
    out = _run(path)
    assert out["torch"] is False
    t, p = _history()
    fut = t[-1] + 0.1 * np.arange(1, 11)
    ref = Predictor.load(path).predict(t, p)
    np.testing.assert_allclose(out["positions"], ref.positions, rtol=0, atol=1e-9)
    # the NumPy network of the torch-free process against the torch module of the saved model
    model = hybridtraj.learned.load_checkpoint(path)
    torch_net = LearnedForecaster(model, KalmanFrontEnd(), engine="torch").predict(t[None], p[None], fut[None])
    np.testing.assert_allclose(out["round_trip"], torch_net.positions[0], rtol=0, atol=1e-4)
    np.testing.assert_allclose(out["net"][0], torch_net.positions[0], rtol=0, atol=1e-4)


def test_an_lstm_checkpoint_runs_in_torch(tmp_path):
    """The boundary: networks the NumPy engine does not run import torch when they forecast."""
    out = _run(_user_checkpoint(tmp_path / "lstm.npz", cell="lstm"))
    assert out["torch"] is True


# ---------------------------------------------------------------- the package's lazy names
def test_lazy_names_resolve_to_their_objects():
    from hybridtraj.learned.network import TrajectoryRNN
    from hybridtraj.learned.vector import VectorForecaster, load_vector

    assert hybridtraj.learned.TrajectoryRNN is TrajectoryRNN
    assert hybridtraj.learned.VectorForecaster is VectorForecaster
    assert hybridtraj.learned.load_vector is load_vector
    assert set(hybridtraj.learned.__all__) <= set(dir(hybridtraj.learned))
    with pytest.raises(AttributeError, match="module 'hybridtraj.learned' has no attribute 'nothing'"):
        hybridtraj.learned.nothing  # noqa: B018


def test_train_is_the_function_not_its_module():
    importlib.import_module("hybridtraj.learned.train")
    importlib.import_module("hybridtraj.learned.pipeline")
    from hybridtraj.learned import train
    from hybridtraj.learned.train import train as train_function

    assert train is train_function and callable(train)
