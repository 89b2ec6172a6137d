"""Review of hybridtraj.learned (train, checkpoint, numpy_rnn, vector, export, pipeline): each test here
failed before the fix it names."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from hybridtraj.exceptions import ValidationError
from hybridtraj.learned import ModelConfig, TrainConfig, train
from hybridtraj.learned.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hybridtraj.learned.dataset import WindowSet
from hybridtraj.learned.features import feature_size
from hybridtraj.learned.model import LearnedModel, Normalizer
from hybridtraj.learned.numpy_rnn import NumpyGRUNet, gru_encoder_decoder
from hybridtraj.learned.train import calibrate_variance, predict_windows, teacher_displacements

pytestmark = pytest.mark.usefixtures("restore_torch_threads")  # training sets the thread count


def _windows(n: int, seed: int, features: str = "vel+acc") -> WindowSet:
    """Synthetic windows whose future is learnable: constant velocity plus a drift read from the inputs."""
    rng = np.random.default_rng(seed)
    F = feature_size(features)
    x = rng.normal(size=(n, 21, F)).astype(np.float32)
    v0 = rng.normal(size=(n, 3))
    drift = 0.5 * x[:, -1, :3].astype(np.float64)  # what the cv baseline misses, in the inputs
    tau = 0.1 * np.arange(1, 11)
    origin = rng.normal(size=(n, 3))
    target = (
        origin[:, None] + tau[None, :, None] * (v0 + drift)[:, None] + 0.5 * tau[None, :, None] ** 2 * drift[:, None]
    )
    return WindowSet(x, origin, v0, target, np.zeros(n), np.arange(n))


@pytest.fixture(scope="module")
def windows():
    return _windows(160, 0), _windows(40, 1)


def _tiny_model(cfg: ModelConfig | None = None) -> LearnedModel:
    cfg = cfg or ModelConfig(hidden_size=8, num_layers=1, dropout=0.0)
    torch.manual_seed(0)
    F = feature_size(cfg.features)
    x = np.random.default_rng(0).normal(size=(200, F))
    return LearnedModel(cfg, Normalizer.fit(x, cfg.normalisation), 1.0, cfg.build(), 1.1)


# ---------------------------------------------------------------- train.py: early stopping, schedule, seed
def _scripted_val(monkeypatch, vs: WindowSet, rmses: list[float]) -> None:
    """Make every epoch's validation score the next of ``rmses`` (m): the forecasts the training scores are
    the truth plus an error of that length at every step."""
    import sys

    scoring = sys.modules["hybridtraj.learned.scoring"]  # where validation runs the model over the windows
    truth = vs.target - vs.origin[:, None]
    it = iter(rmses)

    def fake(model, ws, batch=4096):
        return truth + next(it) / np.sqrt(3.0), None

    monkeypatch.setattr(scoring, "predict_windows", fake)


@pytest.mark.parametrize(
    ("patience", "rmses", "epochs_run"),
    [
        (0, [1.0, 0.9, 0.8, 0.85, 0.7, 0.6], 4),  # before the fix: 1, though the first epoch lowered it
        (0, [1.0, 0.9, 0.8, 0.7, 0.6, 0.5], 6),  # every epoch lowers it: none stops training
        (1, [1.0, 0.9, 0.8, 0.85, 0.7, 0.6], 4),
        (2, [1.0, 0.9, 0.95, 0.7, 0.8, 0.9], 6),  # two in a row without a lower one: stops after the 6th
        (2, [1.0, 0.9, 0.95, 0.96, 0.5, 0.4], 4),
    ],
)
def test_patience_counts_epochs_without_a_lower_rmse(windows, monkeypatch, patience, rmses, epochs_run):
    ws, vs = windows
    _scripted_val(monkeypatch, vs, rmses)
    cfg = ModelConfig(hidden_size=4, num_layers=1, dropout=0.0, uncertainty=False)
    tc = TrainConfig(epochs=6, batch_size=80, patience=patience, threads=1)
    model = train(cfg, ws, vs, tc, progress=False)
    hist = model.info["history"]
    assert len(hist) == epochs_run
    np.testing.assert_allclose([h["val_rmse"] for h in hist], rmses[:epochs_run], rtol=1e-9)
    assert model.info["best_val_rmse"] == pytest.approx(min(rmses[:epochs_run]))


def test_anneal_epoch_after_the_last_epoch_is_refused():
    with pytest.raises(ValueError, match=r"anneal_epoch must be at most epochs \(3\).*got anneal_epoch=4"):
        TrainConfig(epochs=3, anneal_epoch=4)
    assert TrainConfig(epochs=3, anneal_epoch=3).anneal_epoch == 3  # a timed run's record may say so


def test_a_seed_torch_cannot_take_is_refused_by_the_config():
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*64 - 1\].*got 18446744073709551616"):
        TrainConfig(seed=2**64)
    assert TrainConfig(seed=2**64 - 1).seed == 2**64 - 1
    torch.manual_seed(2**64 - 1)  # the largest the config takes, torch takes too


def test_train_names_windows_of_other_features_and_a_wrong_train_config(windows):
    ws, vs = windows
    cfg = ModelConfig(features="vel", hidden_size=8, num_layers=1, dropout=0.0)
    tc = TrainConfig(epochs=1, threads=1)
    with pytest.raises(ValidationError, match=r"train_set must hold windows of the configuration's features 'vel' "):
        train(cfg, ws, vs, tc, progress=False)
    good = ModelConfig(hidden_size=8, num_layers=1, dropout=0.0)
    with pytest.raises(ValidationError, match=r"val_set must hold windows .*got windows of shape \(40, 21, 3\)"):
        train(good, ws, _windows(40, 1, "vel"), tc, progress=False)
    with pytest.raises(TypeError, match="tc must be a TrainConfig; got str"):
        train(good, ws, vs, "fast", progress=False)  # type: ignore[arg-type]


def test_prediction_and_calibration_name_a_bad_batch_or_share(windows):
    _, vs = windows
    model = _tiny_model()
    with pytest.raises(ValueError, match="batch must be a positive integer; got 0"):
        predict_windows(model, vs, batch=0)
    with pytest.raises(ValueError, match="batch must be a positive integer; got 0"):
        teacher_displacements([model], vs, batch=0)
    with pytest.raises(ValueError, match=r"target must be a share in \(0, 1\); got 1.5"):
        calibrate_variance(model, vs, target=1.5)
    assert calibrate_variance(model, vs) > 0


def test_the_record_holds_numpy_scalars_of_the_info_and_config(windows, tmp_path):
    ws, vs = windows
    cfg = ModelConfig(hidden_size=8, num_layers=2, dropout=np.float32(0.25))
    rec = tmp_path / "rec.json"
    # before the fix: TypeError (int64 is not JSON serializable) after training, and the model was lost
    model = train(
        cfg, ws, vs, TrainConfig(epochs=1, threads=1), progress=False, info={"stride": np.int64(3)}, record=rec
    )
    back = json.loads(rec.read_text())
    assert back["stride"] == 3 and back["config"]["dropout"] == 0.25
    assert back["history"] == model.info["history"]


def test_train_model_writes_its_record_for_a_numpy_stride(tmp_path):
    from hybridtraj.learned.pipeline import save_flights, train_model
    from hybridtraj.synth import simulate_flights

    flights = tmp_path / "flights.npz"
    save_flights(simulate_flights(10, duration=8.0, seed=3, every=10), flights, seed=3)
    out, rec = tmp_path / "m.npz", tmp_path / "m.json"
    cfg = ModelConfig(hidden_size=8, num_layers=1, dropout=0.0)
    train_model(
        cfg,
        flights_path=str(flights),
        stride=np.int64(5),
        train_config=TrainConfig(epochs=1, threads=1),
        out=out,
        record=rec,
        progress=False,
    )
    assert out.is_file() and json.loads(rec.read_text())["data"]["stride"] == 5  # before: no record, TypeError


# ---------------------------------------------------------------- checkpoint.py: hostile and lossy metadata
def test_metadata_with_an_integer_too_long_to_read_is_a_checkpoint_error(tmp_path):
    p = tmp_path / "long.npz"
    meta = '{"format": "hybridtraj-checkpoint-1", "hybridtraj_version": "0.1.0", "x": ' + "1" * 5000 + "}"
    np.savez(p, __metadata__=np.frombuffer(meta.encode(), dtype=np.uint8))
    with pytest.raises(CheckpointError, match="long.npz: its metadata is corrupt"):  # before: a bare ValueError
        load_checkpoint(p)


def test_save_refuses_info_keys_json_would_turn_into_strings(tmp_path):
    model = _tiny_model()
    model.info = {"runs": {1: "first", "1": "second"}}  # JSON would hold two keys "1", and read back one
    p = tmp_path / "m.npz"
    with pytest.raises(CheckpointError, match=r"m.npz: .*the key 1 \(int\) would come back as another"):
        save_checkpoint(model, p)
    assert not p.exists()
    model.info = {"runs": {"1": "first"}, "list": [{"a": 1}]}
    assert load_checkpoint(save_checkpoint(model, p)).info == model.info


# ---------------------------------------------------------------- numpy_rnn.py: GRU weights only
@pytest.mark.parametrize("hidden", [3, 6])
def test_the_numpy_gru_names_lstm_weights(hidden):
    cfg = ModelConfig(features="vel", hidden_size=hidden, num_layers=2, cell="lstm", residual=False)
    w = {k: v.detach().numpy() for k, v in cfg.build().state_dict().items()}
    x = np.zeros((2, 21, 3), dtype=np.float32)
    # before: a broadcasting error (4 H rows pass a test of divisibility by 3 when 3 divides H)
    with pytest.raises(ValueError, match=r"weights: NumpyGRUNet handles GRU cells.*\(an LSTM's\)"):
        NumpyGRUNet(w, 10)(x)
    with pytest.raises(ValueError, match=r"weights: gru_encoder_decoder handles GRU cells.*\(an LSTM's\)"):
        gru_encoder_decoder(w, x)


@pytest.mark.parametrize(("features", "layers", "hidden"), [("pos", 3, 6), ("vel+acc", 2, 9), ("vel", 1, 5)])
def test_the_numpy_gru_still_matches_torch(features, layers, hidden):
    cfg = ModelConfig(features=features, hidden_size=hidden, num_layers=layers, residual=False)
    torch.manual_seed(1)
    net = cfg.build().eval()
    w = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    for B in (1, 20):
        x = np.random.default_rng(B).normal(size=(B, 21, feature_size(features))).astype(np.float32)
        with torch.no_grad():
            y, lv = net(torch.as_tensor(x))
        yn, lvn = NumpyGRUNet(w, 10)(x)
        np.testing.assert_allclose(yn, y.numpy(), rtol=0, atol=2e-5)
        np.testing.assert_allclose(lvn, lv.numpy(), rtol=0, atol=2e-5)


# ---------------------------------------------------------------- vector.py: the name's size
def test_a_vector_checkpoint_whose_name_says_another_size_is_refused(tmp_path):
    from hybridtraj.learned.network import TrajectoryRNN
    from hybridtraj.learned.vector import load_vector

    torch.manual_seed(0)
    torch.save(TrajectoryRNN(3, 8, 1).state_dict(), tmp_path / "vel_max_16x2.pth")
    np.savez(tmp_path / "vel_stats.npz", max_velocity=np.array([10.0]))
    with pytest.raises(
        CheckpointError, match="vel_max_16x2.pth: its name says a 16x2 network; the weights are of a 8x1"
    ):
        load_vector(tmp_path / "vel_max_16x2.pth")  # before: loaded, named vel_max_16x2, of width 8
    (tmp_path / "vel_max_16x2.pth").rename(tmp_path / "vel_max_8x1.pth")
    assert load_vector(tmp_path / "vel_max_8x1.pth").hidden_size == 8


# ---------------------------------------------------------------- export.py: the opset
@pytest.mark.parametrize("opset", ["17", 10, 11.0, True])
def test_export_names_a_bad_opset(tmp_path, opset):
    pytest.importorskip("onnx")
    from hybridtraj.learned.export import export_onnx

    with pytest.raises(ValidationError, match=r"opset must be an integer >= 11 .*got"):
        export_onnx(_tiny_model(), tmp_path / "m.onnx", opset=opset)
    assert not (tmp_path / "m.onnx").exists()


def test_model_config_takes_a_numpy_integer_horizon_as_it_takes_its_sizes():
    """horizon=np.int64(10) was refused ("must be the integer 10") where hidden_size=np.int64(64) was taken."""
    c = ModelConfig(horizon=np.int64(10), hidden_size=np.int64(16))
    assert type(c.horizon) is int and c.horizon == 10 and type(c.hidden_size) is int
    for bad in (11, np.True_, 10.0):
        with pytest.raises(ValidationError, match="horizon must be the integer 10"):
            ModelConfig(horizon=bad)  # type: ignore[arg-type]
