"""The reproducible path from a seed to a model: `hybridtraj simulate` and `hybridtraj train`
(hybridtraj.cli, hybridtraj.learned.pipeline), kept tiny."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from hybridtraj import ValidationError
from hybridtraj.cli import main
from hybridtraj.learned import LearnedForecaster, ModelConfig, TrainConfig, load_checkpoint
from hybridtraj.learned.pipeline import load_flights, make_datasets, save_flights, train_model
from hybridtraj.synth import simulate_flights


@pytest.fixture(autouse=True)
def _one_thread(cli_training_one_thread):
    """Training on one thread (conftest.cli_training_one_thread)."""


@pytest.fixture(scope="module")
def flights_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "f.npz"
    assert main(["simulate", "--flights", "10", "--duration", "6", "--seed", "2", "--out", str(out)]) == 0
    return out


def test_simulate_writes_flights(tmp_path, capsys):
    out = tmp_path / "f.npz"
    rc = main(["simulate", "--flights", "3", "--duration", "5", "--out", str(out)])
    assert rc == 0
    assert f"wrote 3 flights of 5 s at 100 Hz (flown by the quadrotor model) to {out}" in capsys.readouterr().out
    sim = load_flights(out)
    ref = simulate_flights(3, duration=5.0, rate=100.0, seed=0)
    assert len(sim) == 3
    assert sim.positions.shape == sim.velocities.shape == sim.accelerations.shape == (3, 501, 3)
    np.testing.assert_array_equal(sim.times, ref.times)
    assert list(sim.kinds) == list(ref.kinds)
    np.testing.assert_allclose(sim.positions, ref.positions, rtol=1e-6, atol=1e-4)  # stored as float32
    for f in ref.params.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(sim.params, f), getattr(ref.params, f))
    with np.load(out, allow_pickle=False) as z:
        meta = json.loads(z["metadata"].tobytes())
    assert meta == {"format": "hybridtraj-flights-1", "seed": 0, "flights": 3, "vehicle": "quadrotor", "flown": True}
    assert sim.vehicle == "quadrotor"


def test_simulate_is_seeded(tmp_path):
    paths = []
    for name, seed in (("a", "1"), ("b", "1"), ("c", "2")):
        p = tmp_path / f"{name}.npz"
        assert main(["simulate", "--flights", "2", "--duration", "3", "--seed", seed, "--out", str(p)]) == 0
        paths.append(load_flights(p).positions)
    np.testing.assert_array_equal(paths[0], paths[1])
    assert not np.array_equal(paths[0], paths[2])


def test_train_writes_checkpoint_and_record(flights_file, tmp_path, capsys):
    m, r = tmp_path / "m.npz", tmp_path / "r.json"
    argv = [
        "train",
        "--data",
        str(flights_file),
        "--hidden",
        "8",
        "--layers",
        "1",
        "--epochs",
        "2",
        "--out",
        str(m),
        "--record",
        str(r),
        "--quiet",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.startswith("trained gru8x1 in ") and f"wrote {m}" in text
    model = load_checkpoint(m)
    # (dropout acts between stacked layers: a 1-layer network has none, and says so)
    assert model.config == ModelConfig(features="vel+acc+levels", hidden_size=8, num_layers=1, dropout=0.0)
    rec = json.loads(r.read_text())
    assert {"config", "history", "data"} <= set(rec)
    assert rec["config"] == model.config.to_dict()
    assert [h["epoch"] for h in rec["history"]] == [1, 2]
    assert rec["data"]["source"] == str(flights_file) and rec["data"]["flights"] == 10  # --flights is ignored
    assert rec["data"]["split"] == "80/10/10 by flight"
    assert np.isfinite(rec["test_rmse_sim"]) and np.isfinite(rec["best_val_rmse"])
    assert rec["train_config"]["epochs"] == 2 and rec["train_config"]["threads"] == 1
    assert rec["environment"]["torch"] == torch.__version__ and rec["environment"]["numpy"] == np.__version__
    assert model.info == {k: v for k, v in rec.items() if k != "config"}  # the record is the checkpoint's info
    assert np.isfinite(model.variance_scale) and model.variance_scale > 0
    # the checkpoint forecasts
    t = np.arange(21)[None] * 0.1
    p = np.stack([2.0 * t, -t, 0.5 * t + 3.0], axis=-1)
    f = LearnedForecaster(model).predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    assert np.all(np.isfinite(f.positions))


def test_train_options_reach_the_config(flights_file, tmp_path):
    m = tmp_path / "m.npz"
    argv = [
        "train",
        "--data",
        str(flights_file),
        "--hidden",
        "8",
        "--layers",
        "1",
        "--epochs",
        "1",
        "--features",
        "vel",
        "--cell",
        "lstm",
        "--bidirectional",
        "--absolute",
        "--normalisation",
        "max",
        "--stride",
        "10",
        "--out",
        str(m),
        "--quiet",
    ]
    assert main(argv) == 0
    cfg = load_checkpoint(m).config
    assert (cfg.features, cfg.cell, cfg.bidirectional, cfg.residual, cfg.normalisation) == (
        "vel",
        "lstm",
        True,
        False,
        "max",
    )
    assert load_checkpoint(m).info["data"]["stride"] == 10


def test_train_dropout_anneal_and_frame_reach_the_model(flights_file, tmp_path, capsys):
    m = tmp_path / "m.npz"
    base = ["train", "--data", str(flights_file), "--hidden", "8", "--layers", "2", "--epochs", "1", "--quiet"]
    extra = ["--dropout", "0.1", "--max-minutes", "30", "--anneal-at", "0.8", "--frame", "heading", "--threads", "1"]
    extra += ["--ema", "0.999"]
    threads = torch.get_num_threads()
    assert main([*base, *extra, "--out", str(m)]) == 0
    assert torch.get_num_threads() == threads  # training's own thread count does not outlive it
    ck = load_checkpoint(m)
    assert ck.config.dropout == 0.1 and ck.info["train_config"]["anneal_at"] == 0.8
    assert ck.info["train_config"]["ema"] == 0.999
    assert ck.info["train_config"]["threads"] == 1
    assert ck.config.frame == "heading"
    assert main([*base, "--anneal-at", "0.8", "--out", str(tmp_path / "n.npz")]) == 2
    assert "--anneal-at needs --max-minutes" in capsys.readouterr().err
    assert (
        main(
            [*base, "--anneal-at", "0.8", "--max-minutes", "5", "--anneal-epoch", "3", "--out", str(tmp_path / "n.npz")]
        )
        == 2
    )
    assert "--anneal-at and --anneal-epoch set the same drop" in capsys.readouterr().err
    assert main([*base, "--anneal-epoch", "1", "--threads", "1", "--out", str(tmp_path / "e.npz")]) == 0
    replay = load_checkpoint(tmp_path / "e.npz")
    assert replay.info["train_config"]["anneal_epoch"] == 1 and replay.info["annealed_after_epoch"] == 1
    assert not (tmp_path / "n.npz").exists()


def test_train_with_the_quadrotor_baseline(flights_file, tmp_path):
    m = tmp_path / "h.npz"
    argv = ["train", "--data", str(flights_file), "--hidden", "8", "--layers", "1", "--epochs", "1"]
    argv += ["--stride", "20", "--baseline", "quadrotor", "--out", str(m), "--quiet"]
    assert main(argv) == 0
    cfg = load_checkpoint(m).config
    assert cfg.residual and cfg.baseline == "quadrotor"


def test_train_on_a_mixed_fleet(tmp_path, capsys):
    m, rec = tmp_path / "m.npz", tmp_path / "m.json"
    argv = ["train", "--vehicle", "mixed", "--flights", "6", "--kinds", "hover,line", "--hidden", "8"]
    argv += ["--layers", "1", "--epochs", "1", "--stride", "20", "--quiet", "--out", str(m), "--record", str(rec)]
    assert main(argv) == 0
    data = json.loads(rec.read_text())["data"]
    assert data["vehicle"] == "mixed" and data["flights"] == 6
    assert data["flights_per_vehicle"] == {"pointmass": 3, "quadrotor": 3}
    assert data["kinds"] == ["hover", "line"]
    assert data["kind_counts"] == {"hover": 4, "line": 2}  # hover, line, hover for each vehicle
    env = data["envelope"]  # what the training windows say of the guard's envelope (hybridtraj.guard)
    assert env["windows"] == 2 * len(range(0, 601 - 31 + 1, 20)) and 0 <= env["noise_free_windows"] <= env["windows"]
    assert 0 < env["speed"]["p99.9"] <= env["speed"]["max"] < 40 and env["acceleration"]["max"] > 0
    # ... which the checkpoint holds too, and the guard of Predictor.load takes its bounds from
    from hybridtraj import Predictor
    from hybridtraj.guard import ACCELERATION_ENVELOPE, SPEED_ENVELOPE, envelope_bounds

    assert load_checkpoint(m).info["data"]["envelope"] == env
    fc = Predictor.load(m).forecaster
    assert (fc.acceleration, fc.speed) == envelope_bounds({"data": data}) != (ACCELERATION_ENVELOPE, SPEED_ENVELOPE)
    # each vehicle's 3 flights split by flight, one per split: 1 + 1 training flights of 601 grid samples
    assert load_checkpoint(m).info["train_windows"] == 2 * len(range(0, 601 - 31 + 1, 20))
    capsys.readouterr()
    assert main([*argv[:4], "4", *argv[5:]]) == 2  # the library's error, said without a traceback
    assert "hybridtraj train: a mixed fleet needs at least 6 flights" in capsys.readouterr().err
    assert main([*argv, "--ideal"]) == 2  # (--ideal takes no --vehicle at all, as in simulate)
    assert "--ideal trains on the ideal curves, which no vehicle flies; got --vehicle mixed" in capsys.readouterr().err
    with pytest.raises(ValidationError, match="simulates its own fleet of flown references; got flown=False"):
        train_model(ModelConfig(hidden_size=8, num_layers=1), vehicle="mixed", flown=False)


def test_train_with_stamp_errors_records_their_share(tmp_path):
    m, rec = tmp_path / "m.npz", tmp_path / "m.json"
    argv = ["train", "--vehicle", "pointmass", "--flights", "3", "--kinds", "dash", "--hidden", "8", "--layers", "1"]
    argv += ["--epochs", "1", "--stride", "20", "--quiet", "--out", str(m), "--record", str(rec)]
    assert main([*argv, "--stamp-errors", "0.5"]) == 0
    assert json.loads(rec.read_text())["data"]["stamp_error_share"] == 0.5
    assert main(argv) == 0  # none: the record reads as before the option
    assert "stamp_error_share" not in json.loads(rec.read_text())["data"]


def test_simulate_point_mass_and_ideal(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["simulate", "--flights", "3", "--duration", "3", "--vehicle", "pointmass", "--out", str(a)]) == 0
    assert main(["simulate", "--flights", "3", "--duration", "3", "--ideal", "--out", str(b)]) == 0
    fa, fb = load_flights(a), load_flights(b)
    assert fa.vehicle == "pointmass" and type(fa.params).__name__ == "VehicleParams"
    ref = simulate_flights(3, duration=3.0, rate=100.0, seed=0, flown=False)
    np.testing.assert_allclose(fb.positions, ref.positions, atol=1e-4)


def test_simulate_kinds(tmp_path, capsys):
    out = tmp_path / "s.npz"
    argv = ["simulate", "--flights", "4", "--duration", "3", "--vehicle", "pointmass", "--kinds", "sweep,hover"]
    assert main([*argv, "--out", str(out)]) == 0
    f = load_flights(out)
    assert list(f.kinds) == ["sweep", "hover", "sweep", "hover"]
    ref = simulate_flights(4, duration=3.0, rate=100.0, seed=0, vehicle="pointmass", kinds=("sweep", "hover"))
    np.testing.assert_allclose(f.positions, ref.positions, atol=1e-4)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--out", str(tmp_path / "m.npz"), "--kinds", "circle,spiral"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--kinds: expected a comma-separated list from circle,infinity,line,tour,hover,sweep" in err
    assert "spiral unknown" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["train"],  # --out is required
        ["train", "--out", "m.npz", "--kinds", ""],
        ["train", "--out", "m.npz", "--dropout", "1"],
        ["train", "--out", "m.npz", "--frame", "body"],
        ["train", "--out", "m.npz", "--max-minutes", "5", "--anneal-at", "1.5"],
        ["train", "--out", "m.npz", "--baseline", "ekf"],
        ["simulate", "--out", "f.npz", "--vehicle", "glider"],
        ["train", "--out", "m.npz", "--features", "acc"],
        ["train", "--out", "m.npz", "--hidden", "0"],
        ["train", "--out", "m.npz", "--stamp-errors", "1.5"],
        ["simulate", "--flights", "-1", "--out", "f.npz"],
        ["simulate"],
    ],
)
def test_bad_arguments_exit_2(argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert not any(tmp_path.iterdir())


def test_make_datasets_splits_by_flight():
    sim = simulate_flights(10, duration=6.0, rate=100.0, seed=4)
    tr, va, te = make_datasets(sim, ModelConfig(features="vel"), seed=0)
    sets = [set(s.flight) for s in (tr, va, te)]
    assert all(sets) and not (sets[0] & sets[1] or sets[0] & sets[2] or sets[1] & sets[2])
    assert sets[0] | sets[1] | sets[2] == set(range(10))


def test_train_on_too_few_flights_says_so(tmp_path, capsys):
    f = tmp_path / "f.npz"
    assert main(["simulate", "--flights", "2", "--duration", "5", "--out", str(f)]) == 0
    with pytest.raises(ValidationError, match="training needs at least 3 flights"):
        train_model(ModelConfig(hidden_size=8, num_layers=1), flights_path=str(f), progress=False)
    assert (
        main(
            [
                "train",
                "--data",
                str(f),
                "--hidden",
                "8",
                "--layers",
                "1",
                "--epochs",
                "1",
                "--out",
                str(tmp_path / "m.npz"),
                "--quiet",
            ]
        )
        == 2
    )
    assert "hybridtraj train: training needs at least 3 flights" in capsys.readouterr().err


def test_save_flights_returns_the_written_path(tmp_path):
    sim = simulate_flights(1, duration=2.0, rate=100.0, seed=0)
    out = save_flights(sim, tmp_path / "flights.dat", seed=0)
    assert out.is_file(), sorted(p.name for p in tmp_path.iterdir())


def test_train_distilled_from_the_shipped_ensemble_records_its_teachers(tmp_path, capsys):
    from hybridtraj._paths import ensemble_model_paths

    members = ensemble_model_paths()
    if not all(m.is_file() for m in members):
        pytest.skip("the shipped ensemble is not installed")
    m, rec = tmp_path / "m.npz", tmp_path / "m.json"
    argv = ["train", "--vehicle", "pointmass", "--flights", "4", "--kinds", "dash", "--hidden", "8", "--layers", "1"]
    argv += ["--epochs", "1", "--stride", "20", "--frame", "heading", "--quiet", "--out", str(m), "--record", str(rec)]
    assert main([*argv, "--teachers", "ensemble", "--distill", "0.25"]) == 0
    info = json.loads(rec.read_text())["distill"]
    assert info["weight"] == 0.25 and len(info["teachers"]) == len(members) >= 1
    assert info["teachers"] == [x.name for x in members] and info["teachers_argument"] == ["ensemble"]
    assert len(info["teacher_sha256"]) == len(members) and all(len(h) == 64 for h in info["teacher_sha256"])
    assert load_checkpoint(m).info["distill"]["weight"] == 0.25
    # the teachers read the heading frame: a student in world axes is refused before anything is simulated
    world = [a for a in argv if a not in ("--frame", "heading")]
    m.unlink()
    assert main([*world, "--teachers", "ensemble", "--distill", "0.25"]) == 2
    assert "teachers[0] reads features 'vel+acc+levels' in frame 'heading'" in capsys.readouterr().err
    assert not m.exists()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--distill", "0.5"], "--teachers and --distill go together (distillation needs both); got --teachers (none)"),
        (
            ["--teachers", "ensemble"],
            "--teachers and --distill go together (distillation needs both); got --teachers ensemble and --distill 0",
        ),
        (["--teachers", "missing.npz", "--distill", "0.5"], "expected a checkpoint file; got 'missing.npz'"),
        (["--teachers", "bad.npz", "--distill", "0.5"], "bad.npz"),
    ],
)
def test_train_distillation_arguments_exit_2(extra, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.npz").write_bytes(b"not a checkpoint")
    assert main(["train", "--out", "m.npz", "--flights", "3", *extra]) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz"]  # nothing written, nothing simulated


def test_train_model_checks_teachers_before_simulating(monkeypatch):
    from hybridtraj._paths import default_model_path
    from hybridtraj.learned import pipeline

    if not default_model_path().is_file():
        pytest.skip("the shipped model is not installed")

    def no_simulation(*a, **k):
        raise AssertionError("simulated before checking the teachers")

    monkeypatch.setattr(pipeline, "simulate_flights", no_simulation)
    cfg = ModelConfig(frame="world")
    tc = TrainConfig(epochs=1, threads=1, distill=0.5)
    with pytest.raises(ValidationError, match=r"teachers: teachers\[0\] reads features 'vel\+acc\+levels' in frame"):
        pipeline.train_model(cfg, flights=3, train_config=tc, teachers=[str(default_model_path())])
    with pytest.raises(ValidationError, match="distill=0.5 needs teachers; got None"):
        pipeline.train_model(cfg, flights=3, train_config=tc)
    with pytest.raises(ValidationError, match=r"teachers need distill > 0 \(they would be ignored\)"):
        pipeline.train_model(cfg, flights=3, train_config=TrainConfig(threads=1), teachers=["ensemble"])


def test_the_record_names_the_code_and_machine_that_trained_it(monkeypatch):
    """A replay gives the same weights only with the same code, builds and CPU (the shipped default's first
    epoch, replayed on another CPU with its own commit's code, agreed to 8-9 digits, not bit for bit; with a
    later front end, to 4): the record says which."""
    import subprocess
    from pathlib import Path

    import hybridtraj
    from hybridtraj.learned import pipeline

    env = pipeline.environment()
    assert env["hybridtraj"] == hybridtraj.__version__ and env["torch"] == torch.__version__
    assert isinstance(env["cpu"], str) and env["cpu"] and env["cpu_count"] == os.cpu_count()
    root = Path(hybridtraj.__file__).resolve().parents[1]
    git = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--show-toplevel", "HEAD"], capture_output=True, text=True
    )
    if git.returncode == 0 and Path(git.stdout.split()[0]).resolve() == root:  # a checkout (CI's clone)
        assert env["commit"] == git.stdout.split()[1] and isinstance(env["dirty"], bool)
    else:  # an installed package: no commit to name
        assert env["commit"] is None and env["dirty"] is None

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(pipeline.subprocess, "run", no_git)
    env = pipeline.environment()
    assert env["commit"] is None and env["dirty"] is None and env["torch"] == torch.__version__
