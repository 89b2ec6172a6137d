"""Review of the training pipeline (train, pipeline, dataset, flights_file and the simulate / train / grid
commands): refusals that exit 2, strict and whole JSON records, whole flights files, divergence, the best
epoch, the flight ids of a mixed fleet and the checks before simulating. Tiny runs on one thread."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import torch

from hybridtraj import TrainingDivergedError, ValidationError
from hybridtraj.cli import main
from hybridtraj.learned import ModelConfig, TrainConfig, save_checkpoint, train
from hybridtraj.learned import pipeline as pipeline_module
from hybridtraj.learned.dataset import concat_windows
from hybridtraj.learned.pipeline import load_flights, make_datasets, save_flights, train_model
from hybridtraj.learned.train import predict_windows, write_record
from hybridtraj.synth import simulate_flights


@pytest.fixture(autouse=True)
def _one_thread(cli_training_one_thread):
    """Training on one thread (conftest.cli_training_one_thread)."""


@pytest.fixture(scope="module")
def tiny():
    """A tiny configuration and its train / validation / test windows of 6 short point-mass flights."""
    sim = simulate_flights(6, duration=6.0, seed=5, vehicle="pointmass", every=10)
    cfg = ModelConfig(hidden_size=4, num_layers=1, dropout=0.0, uncertainty=False)
    return cfg, make_datasets(sim, cfg, seed=0)


def _strict(text: str) -> object:
    def refuse(token: str) -> None:
        raise AssertionError(f"{token} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--epochs", "2", "--anneal-epoch", "5"], "--anneal-epoch must be at most --epochs (2)"),
        (["--seed", str(2**64)], "--seed must be an integer in [0, 2**64 - 1]"),
    ],
)
def test_train_options_that_do_not_fit_together_exit_2(extra, message, tmp_path, monkeypatch, capsys):
    """They were a ValueError's traceback (status 1) from TrainConfig, after the checks of the options."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--out", "m.npz", "--quiet", "--flights", "3", *extra])
    assert exc.value.code == 2
    assert f"hybridtraj train: {message}" in capsys.readouterr().err
    assert not (tmp_path / "m.npz").exists()


def test_grid_seed_beyond_torch_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["grid", "--out", str(tmp_path / "g"), "--flights", "3", "--seed", str(2**64), "--quiet"])
    assert exc.value.code == 2
    assert "hybridtraj grid: --seed must be an integer in [0, 2**64 - 1]" in capsys.readouterr().err
    assert not (tmp_path / "g").exists()  # the folder made for --out is removed again (review 28)


def test_the_record_is_strict_json(tmp_path):
    """An epoch that diverged (NaN) and an infinite figure were written as NaN / Infinity, which are not JSON."""
    path = tmp_path / "r.json"
    info = {"history": [{"val_rmse": float("nan")}, {"val_rmse": np.float32("nan")}], "best": math.inf, "n": 3}
    write_record(path, ModelConfig(), info)
    record = _strict(path.read_text())
    assert record["history"] == [{"val_rmse": None}, {"val_rmse": None}]  # type: ignore[index]
    assert record["best"] is None and record["n"] == 3  # type: ignore[index]
    assert record["config"] == ModelConfig().to_dict()  # type: ignore[index]


def test_the_record_is_replaced_whole_not_overwritten_in_place(tmp_path):
    """Written in place, a crash mid-write left part of a record; a reader holding the old file saw it change."""
    path, held = tmp_path / "r.json", tmp_path / "held.json"
    path.write_text('{"old": true}')
    os.link(path, held)  # the old file, as a reader that opened it holds it
    write_record(path, ModelConfig(), {"new": 1})
    assert json.loads(held.read_text()) == {"old": True}
    assert json.loads(path.read_text())["new"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["held.json", "r.json"]  # no temporary file left


def test_the_flights_file_is_replaced_whole(tmp_path):
    sim = simulate_flights(1, duration=3.0, seed=0, vehicle="pointmass")
    path, held = tmp_path / "f.npz", tmp_path / "held.npz"
    path.write_bytes(b"old")
    os.link(path, held)
    assert save_flights(sim, path, seed=0) == path
    assert held.read_bytes() == b"old"
    np.testing.assert_allclose(load_flights(path).positions, sim.positions, atol=1e-4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.npz", "held.npz"]


def test_training_that_diverges_is_refused_not_returned(tiny, tmp_path):
    """With every validation RMSE NaN, train() returned the last (NaN) weights, best_val_rmse inf."""
    _, (ws, vs, _) = tiny
    cfg = ModelConfig(hidden_size=4, num_layers=1, dropout=0.0)  # the variance head's exp() overflows first
    with pytest.raises(TrainingDivergedError, match=r"training diverged: no epoch gave a finite validation RMSE"):
        train(cfg, ws, vs, TrainConfig(epochs=2, lr=1e8, threads=1, batch_size=8), progress=False)


def test_the_record_names_the_best_epoch_whose_weights_are_kept(tiny):
    cfg, (ws, vs, _) = tiny
    tc = TrainConfig(epochs=8, lr=3e-2, patience=1, threads=1, batch_size=32, seed=3)
    model = train(cfg, ws, vs, tc, progress=False)
    hist, k = model.info["history"], model.info["best_epoch"]
    vals = [h["val_rmse"] for h in hist]  # type: ignore[union-attr]
    assert 1 <= k <= len(vals) and vals[k - 1] == model.info["best_val_rmse"] <= min(vals) + 1e-5  # type: ignore[operator]
    if len(vals) < tc.epochs:  # stopped early: patience epochs without a lower validation RMSE after the best
        assert len(vals) == k + tc.patience  # type: ignore[operator]
    d, _ = predict_windows(model, vs)
    e = d - (vs.target - vs.origin[:, None])
    assert float(np.mean(np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1)))) == model.info["best_val_rmse"]


def test_a_mixed_fleet_names_each_flight_by_one_id_across_the_splits(monkeypatch):
    """Each split was renumbered on its own: one id named a point-mass flight in one split and a quadrotor
    flight in another."""
    seen = {}

    class Stop(Exception):
        pass

    def capture(config, ws, vs, *args, **kwargs):
        seen["sets"] = (ws, vs)
        raise Stop

    monkeypatch.setattr(pipeline_module, "train", capture)
    original = pipeline_module.simulate_flights
    monkeypatch.setattr(pipeline_module, "simulate_flights", lambda n, **kw: original(n, duration=4.0, **kw))
    cfg = ModelConfig(hidden_size=4, num_layers=1, dropout=0.0)
    with pytest.raises(Stop):
        train_model(cfg, flights=6, vehicle="mixed", progress=False)
    ws, vs = seen["sets"]
    train_ids, val_ids = set(ws.flight.tolist()), set(vs.flight.tolist())
    assert not train_ids & val_ids, (train_ids, val_ids)
    assert train_ids | val_ids <= set(range(6))


def test_concat_windows_takes_the_offsets(tiny):
    _, (ws, vs, _) = tiny
    both = concat_windows([ws, vs], [0, 100])
    np.testing.assert_array_equal(both.flight, np.concatenate([ws.flight, vs.flight + 100]))
    with pytest.raises(ValueError, match="offsets must hold one offset per set"):
        concat_windows([ws, vs], [0])


def test_a_checkpoint_given_as_flights_says_so(tiny, tmp_path):
    """The refusal gave the file the flights' format ('hybridtraj-flights-1'), which it does not name."""
    cfg, (ws, vs, _) = tiny
    model = train(cfg, ws, vs, TrainConfig(epochs=1, threads=1), progress=False)
    path = save_checkpoint(model, tmp_path / "m.npz")
    with pytest.raises(ValidationError, match="not a flights file") as exc:
        load_flights(path)
    assert "format" not in str(exc.value) and "looks like a model checkpoint" in str(exc.value)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"stamp_error_share": 1.5}, ValidationError, "stamp_error_share must be a share in"),
        ({"train_config": {"epochs": 1}}, TypeError, "train_config must be a TrainConfig"),
        ({"config": "gru"}, TypeError, "config must be a ModelConfig"),
    ],
)
def test_train_model_checks_its_inputs_before_simulating(kwargs, error, match, monkeypatch):
    """They were found after the simulation and the windows (hours for the shipped recipe)."""

    def no_simulation(*args, **kw):
        raise AssertionError("simulated before checking the inputs")

    monkeypatch.setattr(pipeline_module, "simulate_flights", no_simulation)
    config = kwargs.pop("config", ModelConfig(hidden_size=4, num_layers=1, dropout=0.0))
    with pytest.raises(error, match=match):
        train_model(config, flights=3, progress=False, **kwargs)


def test_train_twice_gives_the_same_weights_and_record_another_seed_not(tmp_path):
    flights = tmp_path / "f.npz"
    assert main(["simulate", "--flights", "5", "--duration", "5", "--seed", "1", "--vehicle", "pointmass",
                 "--out", str(flights)]) == 0  # fmt: skip
    argv = ["train", "--data", str(flights), "--hidden", "4", "--layers", "1", "--dropout", "0", "--epochs", "2",
            "--threads", "1", "--quiet"]  # fmt: skip
    runs = {}
    for name, seed in (("a", "0"), ("b", "0"), ("c", "1")):
        out, rec = tmp_path / f"{name}.npz", tmp_path / "records" / f"{name}.json"  # a folder to be made
        assert main([*argv, "--seed", seed, "--out", str(out), "--record", str(rec)]) == 0
        with np.load(out) as z:
            weights = {k: z[k] for k in z.files if k != "__metadata__"}
        runs[name] = (weights, _strict(rec.read_text()))

    def timeless(value: object) -> object:
        if isinstance(value, dict):
            return {k: timeless(v) for k, v in value.items() if k not in ("seconds", "minutes", "preparation_minutes")}
        return [timeless(v) for v in value] if isinstance(value, list) else value

    (wa, ra), (wb, rb), (wc, rc) = runs["a"], runs["b"], runs["c"]
    assert wa.keys() == wb.keys() and all(np.array_equal(wa[k], wb[k]) for k in wa)
    assert timeless(ra) == timeless(rb)
    assert not all(np.array_equal(wa[k], wc[k]) for k in wa)
    for key in ("config", "data", "environment", "train_config", "history", "best_val_rmse", "best_epoch"):
        assert key in ra, key  # type: ignore[operator]
    assert ra["data"]["split_seed"] == 0 and rc["data"]["split_seed"] == 1  # type: ignore[index]
    assert ra["test_windows"] >= 1 and ra["val_windows"] >= 1 and ra["train_windows"] >= 1  # type: ignore[index]
    assert torch.get_num_threads() >= 1
