"""Fine-tuning: training that starts from a checkpoint's weights, normalisation and output scale."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from hybridtraj.cli import main
from hybridtraj.exceptions import ValidationError
from hybridtraj.learned import ModelConfig, TrainConfig
from hybridtraj.learned.checkpoint import load_checkpoint, save_checkpoint
from hybridtraj.learned.pipeline import make_datasets, train_model
from hybridtraj.learned.train import predict_windows, train
from hybridtraj.synth import simulate_flights

CFG = ModelConfig(features="vel+acc", hidden_size=6, num_layers=1, dropout=0.0)


@pytest.fixture(autouse=True)
def _one_thread(cli_training_one_thread):
    """Training on one thread (conftest.cli_training_one_thread)."""


@pytest.fixture(scope="module")
def windows():
    slow = simulate_flights(6, duration=5.0, seed=2, vehicle="pointmass", kinds=("circle",), every=10)
    fast = simulate_flights(6, duration=5.0, seed=3, vehicle="pointmass", kinds=("tight",), every=10)
    return (
        make_datasets(slow, CFG, seed=0, stride=3, progress=False)[:2],
        make_datasets(fast, CFG, seed=0, stride=3, progress=False)[:2],
    )


def _val_rmse(model, ws):
    pd, _ = predict_windows(model, ws)
    e = pd - (ws.target - ws.origin[:, None])
    return float(np.mean(np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1))))


def test_fine_tuning_starts_from_the_checkpoint_and_keeps_its_statistics(windows):
    (tr, va), (ftr, fva) = windows
    base = train(CFG, tr, va, TrainConfig(epochs=2, threads=1, seed=0), progress=False)
    # a rate too small to move anything: the fine-tuned weights are the checkpoint's, its statistics kept
    same = train(CFG, ftr, fva, TrainConfig(epochs=1, lr=1e-12, threads=1, seed=1), progress=False, init=base)
    for k, w in base.weights.items():
        np.testing.assert_allclose(same.weights[k], w, atol=1e-6)
    assert same.output_scale == base.output_scale
    np.testing.assert_array_equal(same.normalizer.mean, base.normalizer.mean)
    fresh = train(CFG, ftr, fva, TrainConfig(epochs=1, lr=1e-12, threads=1, seed=1), progress=False)
    assert fresh.output_scale != base.output_scale  # a fresh run fits its own to the new windows
    assert max(float(np.abs(fresh.weights[k] - w).max()) for k, w in base.weights.items()) > 1e-3
    # and it learns the new motion from there: lower error on the new flights than the checkpoint it started at
    tuned = train(CFG, ftr, fva, TrainConfig(epochs=4, lr=3e-3, threads=1, seed=1), progress=False, init=base)
    assert _val_rmse(tuned, fva) < _val_rmse(base, fva)


def test_fine_tuning_refuses_a_model_of_another_configuration(windows):
    (tr, va), _ = windows
    other = train(
        ModelConfig(features="vel+acc", hidden_size=5, num_layers=1, dropout=0.0),
        tr,
        va,
        TrainConfig(epochs=1, threads=1),
    )
    with pytest.raises(
        ValidationError, match=r"init must be a model of the configuration .*hidden_size: config 6, init 5"
    ):
        train(CFG, tr, va, TrainConfig(epochs=1, threads=1), progress=False, init=other)
    with pytest.raises(TypeError, match="init must be a LearnedModel; got str"):
        train(CFG, tr, va, TrainConfig(epochs=1, threads=1), progress=False, init="default.npz")


def test_train_model_records_what_it_fine_tuned(windows, tmp_path):
    (tr, va), _ = windows
    base = train(CFG, tr, va, TrainConfig(epochs=1, threads=1), progress=False, info={"data": {"flights": 6}})
    ckpt = save_checkpoint(base, tmp_path / "base.npz")
    out, record = tmp_path / "tuned.npz", tmp_path / "tuned.json"
    model = train_model(
        CFG, flights=4, seed=3, vehicle="pointmass", kinds=("tight",), progress=False, init=ckpt,
        train_config=TrainConfig(epochs=1, lr=1e-4, threads=1), out=out, record=record,
    )  # fmt: skip
    meta = json.loads(record.read_text())["init"]
    assert meta["checkpoint"] == "base.npz" and meta["data"] == {"flights": 6}
    assert meta["sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert load_checkpoint(out).info["init"]["sha256"] == meta["sha256"] and model.output_scale == base.output_scale


def test_train_model_refuses_a_missing_or_mismatched_init_before_simulating(tmp_path, monkeypatch, windows):
    import sys

    def refuse(*args, **kwargs):
        raise AssertionError("flights were simulated before the init was refused")

    monkeypatch.setattr(sys.modules["hybridtraj.learned.pipeline"], "simulate_flights", refuse)
    with pytest.raises(ValidationError, match=r"init: expected a checkpoint file or 'default'; got '.*nope.npz'"):
        train_model(CFG, flights=4, progress=False, init=tmp_path / "nope.npz")
    # the shipped default is a 64x2 network: a 6x1 configuration cannot start from it
    with pytest.raises(
        ValidationError, match=r"init: default.npz is a model of another configuration .*hidden_size: 64"
    ):
        train_model(CFG, flights=4, progress=False, init="default")


def test_cli_train_init_errors_exit_2_and_a_fine_tune_runs(tmp_path, capsys, windows):
    argv = ["train", "--vehicle", "pointmass", "--flights", "3", "--kinds", "tight", "--epochs", "1", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "a.npz"), "--init", str(tmp_path / "nope.npz")]) == 2
    assert "hybridtraj train: init: expected a checkpoint file or 'default'" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "a.npz"), "--init", "default", "--hidden", "8"]) == 2
    assert "init: default.npz is a model of another configuration" in capsys.readouterr().err
    small = ["--hidden", "6", "--layers", "1", "--dropout", "0", "--features", "vel+acc"]
    assert main([*argv, *small, "--out", str(tmp_path / "a.npz")]) == 0
    assert (
        main([*argv, *small, "--out", str(tmp_path / "b.npz"), "--init", str(tmp_path / "a.npz"), "--lr", "1e-4"]) == 0
    )
    tuned = load_checkpoint(tmp_path / "b.npz")
    assert tuned.info["init"]["checkpoint"] == "a.npz" and tuned.info["train_config"]["lr"] == 1e-4


def test_a_fine_tune_that_never_beats_the_checkpoint_returns_it(windows):
    """The checkpoint is epoch 0: a rate that wrecks the weights (Adam at 10 m/s of residual per step) leaves
    the best epoch at 0, and the model returned is the checkpoint, its validation RMSE recorded."""
    (tr, va), (ftr, fva) = windows
    base = train(CFG, tr, va, TrainConfig(epochs=1, threads=1, seed=0), progress=False)
    wrecked = train(CFG, ftr, fva, TrainConfig(epochs=2, lr=10.0, threads=1, seed=1), progress=False, init=base)
    assert wrecked.info["best_epoch"] == 0
    assert wrecked.info["init_val_rmse"] == pytest.approx(_val_rmse(base, fva), rel=1e-9)
    assert all(h["val_rmse"] > wrecked.info["init_val_rmse"] for h in wrecked.info["history"])
    for k, w in base.weights.items():
        np.testing.assert_array_equal(wrecked.weights[k], w)
