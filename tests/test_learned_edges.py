"""Bad checkpoints, configurations, VECTOR files and flights files: each gets a clear error that names what is
wrong, before any work is done (each test fails on the code before its fix)."""

from __future__ import annotations

import gc
import json
import warnings
import zipfile

import numpy as np
import pytest
import torch
from _helpers import tiny_learned_model

from hybridtraj import Predictor
from hybridtraj.exceptions import ValidationError
from hybridtraj.learned import LearnedModel, ModelConfig, TrainConfig
from hybridtraj.learned.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hybridtraj.learned.network import TrajectoryRNN
from hybridtraj.learned.pipeline import load_flights, train_model
from hybridtraj.learned.vector import load_vector


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(21) * 0.1, (4, 1))
    p = np.cumsum(rng.normal(0, 0.1, (4, 21, 3)), axis=1)
    return tiny_learned_model(t, p, hidden_size=8, num_layers=1)


def test_a_single_array_file_is_not_a_checkpoint(tmp_path):
    np.save(tmp_path / "arr.npy", np.zeros(3))
    with pytest.raises(CheckpointError, match="arr.npy is not a hybridtraj checkpoint: it holds a single ndarray"):
        load_checkpoint(tmp_path / "arr.npy")
    with pytest.raises(CheckpointError, match="arr.npy"):
        Predictor.load(tmp_path / "arr.npy")


def test_a_zip_with_a_raw_metadata_member_is_refused(tmp_path):
    p = tmp_path / "raw.npz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("__metadata__", json.dumps({"format": "hybridtraj-checkpoint-1"}))
    with pytest.raises(CheckpointError, match="raw.npz is not a hybridtraj checkpoint: its entry '__metadata__'"):
        load_checkpoint(p)


def test_a_truncated_checkpoint_leaves_no_file_open(tmp_path, model):
    good = save_checkpoint(model, tmp_path / "good.npz")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:200])
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        errors = []
        for _ in range(3):
            try:
                load_checkpoint(cut)
            except CheckpointError as exc:
                errors.append(exc)
        assert len(errors) == 3
        del errors
        gc.collect()
    assert not [w for w in seen if issubclass(w.category, ResourceWarning)]


def test_normaliser_mode_must_agree_with_the_configuration(tmp_path, model):
    path = save_checkpoint(model, tmp_path / "m.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["__metadata__"].tobytes())
    meta["normalizer"]["mode"] = "max"  # the configuration says "white"
    arrays["__metadata__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "mixed.npz", **arrays)
    with pytest.raises(CheckpointError, match="normaliser's mode is 'max' but the configuration's normalisation"):
        load_checkpoint(tmp_path / "mixed.npz")


def test_save_refuses_what_load_would_refuse(tmp_path, model):
    bad = LearnedModel(model.config, model.normalizer, model.output_scale, model.net, 1.0)
    bad.variance_scale = float("nan")
    with pytest.raises(CheckpointError, match=r"variance_scale must be a finite number in \[1e-06, 1e\+06\]; got nan"):
        save_checkpoint(bad, tmp_path / "nan.npz")
    assert not (tmp_path / "nan.npz").exists()


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"bidirectional": "no"}, "bidirectional must be True or False; got str 'no'"),
        ({"residual": "false"}, "residual must be True or False"),
        ({"dropout": "0.5"}, "dropout must be a number in"),
        ({"horizon": 10.0}, "horizon must be the integer 10"),
    ],
)
def test_model_config_checks_types(kw, message):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**kw)


def test_model_config_accepts_numpy_integers():
    assert ModelConfig(hidden_size=np.int64(8)).hidden_size == 8


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"batch_size": 0}, "batch_size must be a positive integer; got 0"),
        ({"step_size": 0}, "step_size must be a positive integer; got 0"),
        ({"epochs": 0}, "epochs must be a positive integer; got 0"),
        ({"epochs": 2.5}, "epochs must be a positive integer; got 2.5"),
        ({"patience": -3}, "patience must be an integer >= 0; got -3"),
        ({"lr": -1.0}, r"lr must be a finite number in \(0, inf\); got -1.0"),
        ({"lr": float("nan")}, "lr must be a finite number"),
        ({"lr": "0.001"}, "lr must be a finite number"),
        ({"gamma": -1.0}, r"gamma must be a finite number in \(0, 1\]"),
        ({"nll_weight": float("nan")}, "nll_weight must be a finite number"),
        ({"max_minutes": "5"}, "max_minutes must be a finite number"),
        ({"max_minutes": -1.0}, "max_minutes must be a finite number"),
        ({"distill": "0.5"}, r"distill must be a weight in \[0, 1\); got '0.5'"),
    ],
)
def test_train_config_checks_every_field(kw, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(**kw)


def _vector_files(tmp_path, sd, stats):
    torch.save(sd, tmp_path / "vel_max_8x1.pth")
    np.savez(tmp_path / "vel_stats.npz", **stats)
    return tmp_path / "vel_max_8x1.pth"


def test_vector_importer_refuses_foreign_state_dicts(tmp_path):
    good = TrajectoryRNN(3, 8, 1, horizon=10, dropout=0.5).state_dict()
    stats = {"max_velocity": np.array(5.0)}
    assert load_vector(_vector_files(tmp_path, good, stats)).run(np.zeros((1, 21, 3))).shape == (1, 10, 3)
    with pytest.raises(CheckpointError, match="every entry must be a floating-point tensor"):
        load_vector(
            _vector_files(
                tmp_path, {"gru1.weight_hh_l0": torch.zeros(3, dtype=torch.long), "fc.weight": torch.zeros(1)}, stats
            )
        )
    with pytest.raises(CheckpointError, match=r"gru1.weight_hh_l0 must have shape \(3 H, H\)"):
        load_vector(_vector_files(tmp_path, {"gru1.weight_hh_l0": torch.zeros(3), "fc.weight": torch.zeros(1)}, stats))
    for value in (0.0, -8.0, np.ones(3)):
        with pytest.raises(CheckpointError, match="max_velocity must be one positive finite number"):
            load_vector(_vector_files(tmp_path, good, {"max_velocity": np.asarray(value)}))


def test_train_model_checks_stride_and_seed_before_simulating():
    cfg = ModelConfig(hidden_size=8, num_layers=1)
    with pytest.raises(ValidationError, match="stride must be an integer >= 1; got 0"):
        train_model(cfg, flights=3, vehicle="pointmass", stride=0)
    with pytest.raises(ValidationError, match="seed must be an integer >= 0; got -1"):
        train_model(cfg, flights=3, vehicle="pointmass", seed=-1)


def test_load_flights_names_a_bad_file(tmp_path, model):
    cut = tmp_path / "cut.npz"
    cut.write_bytes(b"PK\x03\x04" + b"\0" * 40)
    with pytest.raises(ValidationError, match="cut.npz is not a readable hybridtraj flights file"):
        load_flights(cut)
    ckpt = save_checkpoint(model, tmp_path / "ckpt.npz")
    with pytest.raises(ValidationError, match="ckpt.npz is not a flights file written by `hybridtraj simulate`"):
        load_flights(ckpt)
    np.save(tmp_path / "a.npy", np.zeros(2))
    with pytest.raises(ValidationError, match="a.npy is not a hybridtraj flights file"):
        load_flights(tmp_path / "a.npy")
    with pytest.raises(ValidationError, match="which does not exist"):
        load_flights(tmp_path / "none.npz")


def test_a_position_model_refuses_a_front_end(tmp_path):
    """A position model reads raw positions; with a front end it was named '-filtered' and ran unfiltered."""
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.learned import VectorForecaster

    torch.save(TrajectoryRNN(3, 8, 1, horizon=10, dropout=0.5).state_dict(), tmp_path / "pos_max_8x1.pth")
    np.savez(tmp_path / "pos_stats.npz", max_length=np.array(4.0))
    ckpt = load_vector(tmp_path / "pos_max_8x1.pth")
    assert VectorForecaster(ckpt).name.endswith("-authors")
    with pytest.raises(ValidationError, match="frontend: a position model .* reads raw positions"):
        VectorForecaster(ckpt, KalmanFrontEnd())


def test_export_creates_the_folder(tmp_path, model):
    from hybridtraj.learned.export import export_onnx

    out = export_onnx(model, tmp_path / "new" / "m.onnx")
    assert out.is_file() and out.parent.name == "new"


def test_a_normaliser_mode_is_checked_and_the_reference_gru_refuses_a_bidirectional_one():
    """A typo in the mode gave a whitening normaliser; bidirectional weights ended in a KeyError."""
    from hybridtraj.learned.model import Normalizer
    from hybridtraj.learned.numpy_rnn import gru_encoder_decoder

    x = np.random.default_rng(0).normal(size=(50, 4))
    assert Normalizer.fit(x, "white").mode == "white" and Normalizer.fit(x, "max").mode == "max"
    with pytest.raises(ValidationError, match="mode must be 'max' or 'white'; got 'whitee'"):
        Normalizer.fit(x, "whitee")
    net = TrajectoryRNN(input_size=3, hidden_size=4, num_layers=1, bidirectional=True)
    weights = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    with pytest.raises(ValueError, match="unidirectional GRU networks; got a bidirectional one"):
        gru_encoder_decoder(weights, np.zeros((2, 21, 3)))
