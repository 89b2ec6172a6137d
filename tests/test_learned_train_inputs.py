"""What `hybridtraj simulate` / `train` and the training functions refuse, and what they record: flights that
cannot be cut into windows, malformed flights files, option combinations that do not fit, the record of
a model trained on a flights file, the learning rate of each epoch, dropout on one layer."""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest

from hybridtraj.cli import main
from hybridtraj.exceptions import ValidationError
from hybridtraj.learned import ModelConfig, TrainConfig
from hybridtraj.learned.pipeline import load_flights, make_datasets, save_flights, train_model
from hybridtraj.learned.train import train
from hybridtraj.synth import simulate_flights


@pytest.fixture(autouse=True)
def _one_thread(cli_training_one_thread):
    """Training on one thread (conftest.cli_training_one_thread)."""


@pytest.fixture
def no_simulation(monkeypatch):
    """Make any simulation of training flights fail the test: what is refused must be refused before."""

    def refuse(*args, **kwargs):
        raise AssertionError("flights were simulated before the options were refused")

    monkeypatch.setattr(sys.modules["hybridtraj.learned.pipeline"], "simulate_flights", refuse)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """4 point-mass flights of 4 s, seed 1: the arrays of a valid flights file."""
    p = save_flights(
        simulate_flights(4, duration=4.0, seed=1, vehicle="pointmass"), tmp_path_factory.mktemp("f") / "f.npz", 1
    )
    with np.load(p, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# ---------------------------------------------------------------- sampling that cannot be trained on
@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--rate", "15", "rate must be a multiple of 10 Hz .*got 15 Hz"),
        ("--rate", "10.5", "rate must be a multiple of 10 Hz .*got 10.5 Hz"),
        ("--rate", "1e-3", "rate must be a multiple of 10 Hz .*got 0.001 Hz"),
        ("--duration", "2", r"duration must be at least 3 s \(one training window.*got 2 s"),
        ("--duration", "0.001", "duration must be at least 3 s .*got 0.001 s"),
    ],
)
def test_simulate_refuses_flights_that_cannot_be_trained_on(tmp_path, capsys, option, value, message):
    """They were written (--rate 1e-3: one sample, while printing "wrote 3 flights of 60 s"), and
    `train --data` then failed with a ValueError or IndexError traceback."""
    out = tmp_path / "f.npz"
    assert main(["simulate", "--flights", "3", option, value, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hybridtraj simulate: ") and "Traceback" not in err
    assert re.search(message, err)
    assert not out.exists()


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(rate=15.0, duration=5.0), r"r.npz: its times: the sample step \(0.0666667 s, 15 Hz\) must divide"),
        (dict(duration=2.0), "r.npz: its times span 2 s; a training window needs 3 s"),
        (dict(samples=1), r"r.npz: its times must hold at least 2 samples .*got shape \(1,\)"),
    ],
    ids=["15-Hz", "2-s", "one-sample"],
)
def test_train_on_flights_that_cannot_be_cut_into_windows(tmp_path, capsys, kw, message):
    kw = dict(kw)  # (the parameter itself stays as it is)
    samples = kw.pop("samples", None)
    path = save_flights(simulate_flights(3, seed=0, vehicle="pointmass", **kw), tmp_path / "r.npz", 0)
    if samples is not None:  # a file cut to its first samples (simulate_flights refuses so short a flight)
        with np.load(path) as z:
            a = {k: z[k] for k in z.files}
        a["times"] = a["times"][:samples]
        for k in ("positions", "velocities", "accelerations"):
            a[k] = a[k][:, :samples]
        np.savez(path, **a)
    cfg = ModelConfig(hidden_size=4, num_layers=1, dropout=0.0)
    with pytest.raises(ValidationError, match=message):
        train_model(cfg, flights_path=str(path), progress=False)
    argv = ["train", "--data", str(path), "--hidden", "4", "--layers", "1", "--out", str(tmp_path / "m.npz")]
    assert main([*argv, "--quiet"]) == 2
    assert "hybridtraj train: r.npz: its times" in capsys.readouterr().err


# ---------------------------------------------------------------- options that do not fit
def test_train_refuses_one_file_for_checkpoint_and_record(tmp_path, capsys, no_simulation):
    """--out X --record X wrote the checkpoint, then the record over it."""
    same = tmp_path / "m.npz"
    same.write_bytes(b"an earlier checkpoint")
    argv = ["train", "--flights", "3", "--out", str(same), "--record", str(tmp_path / "." / "m.npz"), "--quiet"]
    with pytest.raises(SystemExit) as exit_:  # refused with the command's other outputs checks
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err  # the command line's check of its outputs (session 29) comes first
    assert "hybridtraj train: --record " in err and "expected a file other than --out" in err
    assert same.read_bytes() == b"an earlier checkpoint"


def test_train_absolute_on_the_quadrotor_baseline_exits_2(tmp_path, capsys, no_simulation):
    """ModelConfig raised a plain ValueError, which the command line let through as a traceback (the command
    line now refuses any --baseline beside --absolute itself, test_review29_cli)."""
    assert main(["train", "--baseline", "quadrotor", "--absolute", "--out", str(tmp_path / "m.npz")]) == 2
    assert "hybridtraj train: --baseline quadrotor is what residuals correct" in capsys.readouterr().err
    with pytest.raises(ValidationError):
        ModelConfig(baseline="quadrotor", residual=False)


@pytest.mark.parametrize("vehicle", ["pointmass", "quadrotor"])
def test_train_ideal_refuses_a_vehicle(tmp_path, capsys, no_simulation, vehicle):
    """--vehicle was ignored with --ideal (identical weights), where `simulate` refuses the same pair."""
    assert main(["train", "--ideal", "--vehicle", vehicle, "--out", str(tmp_path / "m.npz")]) == 2
    assert (
        f"--ideal trains on the ideal curves, which no vehicle flies; got --vehicle {vehicle}"
        in capsys.readouterr().err
    )


# ---------------------------------------------------------------- the record of a model trained on a file
def test_the_record_of_a_model_trained_on_ideal_flights_says_what_they_are(tmp_path):
    """It said "vehicle": "quadrotor", "flown": null, "seed": 3 for ideal curves simulated with seed 7."""
    f, m, r = tmp_path / "ideal.npz", tmp_path / "m.npz", tmp_path / "m.json"
    assert main(["simulate", "--ideal", "--seed", "7", "--flights", "3", "--duration", "4", "--out", str(f)]) == 0
    with np.load(f, allow_pickle=False) as z:
        assert json.loads(z["metadata"].tobytes())["flown"] is False
    argv = ["train", "--data", str(f), "--seed", "3", "--hidden", "4", "--layers", "1", "--dropout", "0"]
    assert main([*argv, "--epochs", "1", "--stride", "20", "--out", str(m), "--record", str(r), "--quiet"]) == 0
    data = json.loads(r.read_text())["data"]
    assert (data["flown"], data["vehicle"], data["seed"], data["split_seed"]) == (False, None, 7, 3)
    flown = tmp_path / "flown.npz"
    assert (
        main(
            [
                "simulate",
                "--vehicle",
                "pointmass",
                "--seed",
                "5",
                "--flights",
                "3",
                "--duration",
                "4",
                "--out",
                str(flown),
            ]
        )
        == 0
    )
    with np.load(flown, allow_pickle=False) as z:
        meta = json.loads(z["metadata"].tobytes())
    assert (meta["flown"], meta["vehicle"], meta["seed"]) == (True, "pointmass", 5)


# ---------------------------------------------------------------- malformed flights files
def _bad(flights, **changes):
    a = dict(flights)
    a.update(changes)
    return a


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: _bad(a, times=a["times"][::-1].copy()), "times must be finite and strictly increasing"),
        (lambda a: _bad(a, velocities=a["velocities"][:2]), r"velocities must be real numbers of shape \(4, 401, 3\)"),
        (lambda a: _bad(a, positions=a["positions"][0]), r"positions must be real numbers of shape \(F, 401, 3\)"),
        (lambda a: _bad(a, param_drag=a["param_drag"][:1]), r"param_drag must be 4 real numbers .*got float64 \(1,\)"),
        (
            lambda a: _bad(
                a,
                positions=np.where(
                    np.arange(a["positions"].size).reshape(a["positions"].shape) == 50, np.nan, a["positions"]
                ),
            ),
            "positions must be finite; got a non-finite value in flight 0 at sample 16",
        ),
        (lambda a: _bad(a, kinds=np.array(["zzz"] * 4)), r"kinds must be reference shapes from .*got \['zzz'\]"),
        (lambda a: _bad(a, kinds=np.arange(4)), r"kinds must be 4 strings \(one per flight\); got int64"),
        (
            lambda a: _bad(a, metadata=np.frombuffer(b"[" * 100_000 + b"]" * 100_000, np.uint8)),
            "its metadata is corrupt .*nested too deeply",
        ),
    ],
    ids=[
        "reversed-times",
        "few-velocities",
        "2d-positions",
        "short-param",
        "nan-position",
        "unknown-kind",
        "int-kinds",
        "deep-json",
    ],
)
def test_load_flights_checks_every_array(flights, tmp_path, change, message):
    """Reversed times trained on garbage; short velocities or 2-D positions raised IndexError later; wrong
    parameter lengths were accepted; a NaN position gave a message about measurement variance."""
    p = tmp_path / "bad.npz"
    np.savez(p, **change(flights))
    with pytest.raises(ValidationError, match=f"bad.npz: {message}"):
        load_flights(p)


def test_load_flights_reads_a_valid_file(flights, tmp_path):
    p = tmp_path / "ok.npz"
    np.savez(p, **flights)
    sim = load_flights(p)
    assert sim.positions.shape == (4, 401, 3) and sim.vehicle == "pointmass" and len(sim.params.drag) == 4


# ---------------------------------------------------------------- the history and dropout
@pytest.fixture(scope="module")
def windows():
    sim = simulate_flights(4, duration=4.0, seed=2, vehicle="pointmass", every=10)
    tr, va, _ = make_datasets(sim, ModelConfig(features="vel"), seed=0, stride=10)
    return tr, va


def test_the_history_gives_the_rate_each_epoch_trained_at(windows):
    """Under StepLR the entry was read after the scheduler's step: epoch 1 trained at 1e-3 read 1e-4."""
    tc = TrainConfig(epochs=3, step_size=1, gamma=0.1, patience=10, threads=1, seed=0)
    cfg = ModelConfig(features="vel", hidden_size=4, num_layers=2, dropout=0.0)
    model = train(cfg, *windows, tc, progress=False)
    np.testing.assert_allclose([h["lr"] for h in model.info["history"]], [1e-3, 1e-4, 1e-5], rtol=1e-12)


def test_dropout_on_one_layer_is_recorded_as_none(windows, tmp_path):
    """A 1-layer network applies no dropout (it acts between stacked layers); the model said 0.5."""
    cfg = ModelConfig(features="vel", hidden_size=4, num_layers=1, dropout=0.5)
    tc = TrainConfig(epochs=1, threads=1, seed=0)
    record = tmp_path / "r.json"
    with pytest.warns(UserWarning, match="dropout 0.5 acts between stacked layers .* recorded, with dropout 0"):
        model = train(cfg, *windows, tc, progress=False, record=record)
    assert model.config.dropout == 0.0 and json.loads(record.read_text())["config"]["dropout"] == 0.0
    assert model.net.gru1.dropout == 0.0
    deep = train(ModelConfig(features="vel", hidden_size=4, num_layers=2, dropout=0.5), *windows, tc, progress=False)
    assert deep.config.dropout == 0.5 and deep.net.gru1.dropout == 0.5
