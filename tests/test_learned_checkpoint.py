"""Safe checkpoints: ``save_checkpoint`` / ``load_checkpoint`` (hybridtraj.learned.checkpoint)."""

from __future__ import annotations

import json
import struct
import zipfile

import numpy as np
import pytest
import torch
from _helpers import Touch, npz_arrays

from hybridtraj import ModelNotAvailableError, ValidationError
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import (
    CheckpointError,
    LearnedForecaster,
    LearnedModel,
    ModelConfig,
    Normalizer,
    load_checkpoint,
    save_checkpoint,
)
from hybridtraj.learned.checkpoint import FORMAT
from hybridtraj.learned.dataset import WindowSet
from hybridtraj.learned.features import window_features
from hybridtraj.learned.train import predict_windows

META = "__metadata__"


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _histories(B: int = 4, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 0.12, size=(B, 25)), axis=1)
    v = rng.normal(scale=3.0, size=(B, 1, 3))
    a = rng.normal(scale=1.0, size=(B, 1, 3))
    p = v * t[..., None] + 0.5 * a * t[..., None] ** 2 + rng.normal(scale=0.02, size=(B, 25, 3))
    return t, p


def _model(seed: int = 0, features: str = "vel+acc", **kw) -> LearnedModel:
    """A tiny untrained model whose head is random (so it is not the constant-velocity baseline)."""
    torch.manual_seed(seed)
    cfg = ModelConfig(features=features, **{"hidden_size": 8, "num_layers": 1, **kw})
    net = cfg.build()
    torch.nn.init.normal_(net.fc.weight, std=0.3)
    torch.nn.init.normal_(net.fc.bias, std=0.3)
    t, p = _histories(16, seed + 100)
    x = window_features(KalmanFrontEnd(), t, p, features).x
    norm = Normalizer.fit(x, cfg.normalisation)
    return LearnedModel(cfg, norm, 1.3, net.eval(), 0.7, {"note": "tiny", "history": [{"epoch": 1}]})


@pytest.fixture
def saved(tmp_path):
    model = _model()
    return model, save_checkpoint(model, tmp_path / "sub" / "m.npz")


def _rewrite(src, dst, meta=None, **arrays):
    """Copy of checkpoint ``src`` at ``dst`` with its metadata replaced by ``meta`` and some arrays replaced."""
    a = npz_arrays(src)
    if meta is not None:
        a[META] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    a.update(arrays)
    np.savez(dst, **a)
    return dst


def _meta(path):
    return json.loads(npz_arrays(path)[META].tobytes().decode("utf-8"))


# ---------------------------------------------------------------- round trip
def test_round_trip_predicts_the_same(saved):
    model, path = saved
    assert path.is_file() and path.suffix == ".npz"
    back = load_checkpoint(path)
    assert back.config == model.config
    assert back.output_scale == model.output_scale and back.variance_scale == model.variance_scale
    assert back.info == model.info
    assert back.normalizer.mode == model.normalizer.mode
    np.testing.assert_array_equal(back.normalizer.matrix, model.normalizer.matrix)
    for k, v in model.net.state_dict().items():
        assert torch.equal(back.net.state_dict()[k], v), k
    assert not back.net.training
    t, p = _histories(3, seed=1)
    fut = t[:, -1:] + np.array([0.1, 0.25, 1.0, 1.4])
    a = LearnedForecaster(model).predict(t, p, fut)
    b = LearnedForecaster(back).predict(t, p, fut)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.position_cov, b.position_cov)
    # and the raw window predictions
    f = window_features(KalmanFrontEnd(), t, p, model.config.features)
    ws = WindowSet(f.x.astype(np.float32), f.origin, f.velocity, np.zeros((3, 10, 3)), np.zeros(3), np.zeros(3, int))
    da, la = predict_windows(model, ws)
    db, lb = predict_windows(back, ws)
    np.testing.assert_array_equal(da, db)
    np.testing.assert_array_equal(la, lb)


@pytest.mark.parametrize(
    "kw",
    [
        dict(cell="lstm"),
        dict(bidirectional=True, num_layers=2),
        dict(uncertainty=False, residual=False),
        dict(features="vel+acc+levels", normalisation="max"),
        dict(features="vel+acc+levels", frame="heading"),
        dict(features="raw", offset=True, frame="heading"),
    ],
)
def test_round_trip_of_other_architectures(tmp_path, kw):
    model = _model(3, **kw)
    back = load_checkpoint(save_checkpoint(model, tmp_path / "m.npz"))
    assert back.config == model.config
    t, p = _histories(2, seed=4)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    np.testing.assert_array_equal(
        LearnedForecaster(back).predict(t, p, fut).positions, LearnedForecaster(model).predict(t, p, fut).positions
    )


def test_file_holds_only_plainnpz_arrays(saved):
    _, path = saved
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    assert f"{META}.npy" in names
    for k, a in npz_arrays(path).items():  # loads with allow_pickle=False: no object arrays inside
        assert a.dtype.kind in "fu", k
    meta = _meta(path)
    assert meta["format"] == FORMAT == "hybridtraj-checkpoint-1"
    assert {"hybridtraj_version", "config", "normalizer", "output_scale", "variance_scale", "info"} <= set(meta)


# ---------------------------------------------------------------- refusals
def test_missing_file(tmp_path):
    missing = tmp_path / "nope" / "m.npz"
    with pytest.raises(ModelNotAvailableError, match="path must name an existing checkpoint file; got .*m.npz"):
        load_checkpoint(missing)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(missing)
    with pytest.raises(ModelNotAvailableError):
        load_checkpoint(tmp_path)  # a folder is not a checkpoint file


def test_truncated_file(saved, tmp_path):
    _, path = saved
    raw = path.read_bytes()
    half = tmp_path / "half.npz"
    half.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match=r"half.npz is not a readable hybridtraj checkpoint \(truncated"):
        load_checkpoint(half)
    assert issubclass(CheckpointError, ValidationError) and issubclass(CheckpointError, ValueError)


@pytest.mark.parametrize("content", [b"", b"not a zip file at all", b"PK\x03\x04garbage"])
def test_not_an_archive(tmp_path, content):
    p = tmp_path / "x.npz"
    p.write_bytes(content)
    with pytest.raises(CheckpointError, match="is not a readable hybridtraj checkpoint"):
        load_checkpoint(p)


def test_foreign_npz(tmp_path):
    p = tmp_path / "foreign.npz"
    np.savez(p, weights=np.ones((3, 3)), bias=np.zeros(3))
    with pytest.raises(CheckpointError, match="foreign.npz has no hybridtraj metadata: a foreign file"):
        load_checkpoint(p)


@pytest.mark.parametrize("payload", [b"{not json", b"\xff\xfe\x00binary", b""])
def test_corrupt_metadata(saved, tmp_path, payload):
    _, path = saved
    bad = _rewrite(path, tmp_path / "bad.npz")
    a = npz_arrays(bad)
    a[META] = np.frombuffer(payload, dtype=np.uint8)
    np.savez(bad, **a)
    with pytest.raises(CheckpointError, match="bad.npz: its metadata is corrupt"):
        load_checkpoint(bad)


@pytest.mark.parametrize("fmt", ["hybridtraj-checkpoint-2", None, ""])
def test_wrong_format(saved, tmp_path, fmt):
    _, path = saved
    meta = _meta(path)
    meta["format"] = fmt
    bad = _rewrite(path, tmp_path / "fmt.npz", meta)
    with pytest.raises(CheckpointError, match=f"fmt.npz: unknown checkpoint format {fmt!r}; expected "):
        load_checkpoint(bad)


def test_metadata_not_an_object(saved, tmp_path):
    _, path = saved
    bad = _rewrite(path, tmp_path / "list.npz", [1, 2, 3])
    with pytest.raises(CheckpointError, match="unknown checkpoint format"):
        load_checkpoint(bad)


@pytest.mark.parametrize(
    "change",
    [
        lambda m: m.pop("config"),
        lambda m: m.pop("output_scale"),
        lambda m: m["config"].update(features="acc"),
        lambda m: m["config"].update(colour="red"),
        lambda m: m["normalizer"].pop("mean"),
        lambda m: m["config"].update(frame="body"),
    ],
    ids=["no-config", "no-output-scale", "bad-features", "unknown-field", "no-normalizer-mean", "bad-frame"],
)
def test_metadata_that_describes_no_valid_model(saved, tmp_path, change):
    _, path = saved
    meta = _meta(path)
    change(meta)
    bad = _rewrite(path, tmp_path / "meta.npz", meta)
    with pytest.raises(CheckpointError, match="meta.npz: the metadata does not describe a valid model"):
        load_checkpoint(bad)


def test_metadata_of_another_architecture(saved, tmp_path):
    _, path = saved
    meta = _meta(path)
    meta["config"]["hidden_size"] = 16  # the weights are 8 wide
    bad = _rewrite(path, tmp_path / "arch.npz", meta)
    with pytest.raises(CheckpointError, match=r"arch.npz: weight \S+ must be finite floats of shape"):
        load_checkpoint(bad)


def test_weight_of_wrong_shape(saved, tmp_path):
    _, path = saved
    bad = _rewrite(path, tmp_path / "shape.npz", **{"fc.weight": np.zeros((3, 7), np.float32)})
    with pytest.raises(
        CheckpointError,
        match=r"shape.npz: weight fc.weight must be finite floats of shape \(3, 8\); got "
        r"float32 \(3, 7\)",
    ):
        load_checkpoint(bad)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_weight_not_finite(saved, tmp_path, value):
    _, path = saved
    w = npz_arrays(path)["gru1.weight_hh_l0"].copy()
    w[2, 3] = value
    bad = _rewrite(path, tmp_path / "nan.npz", **{"gru1.weight_hh_l0": w})
    with pytest.raises(CheckpointError, match="nan.npz: weight gru1.weight_hh_l0 must be finite floats"):
        load_checkpoint(bad)


def test_weight_of_integer_dtype(saved, tmp_path):
    _, path = saved
    bad = _rewrite(path, tmp_path / "int.npz", **{"fc.bias": np.zeros(3, np.int64)})
    with pytest.raises(CheckpointError, match="int.npz: weight fc.bias must be finite floats"):
        load_checkpoint(bad)


def test_missing_and_extra_weights(saved, tmp_path):
    _, path = saved
    a = npz_arrays(path)
    a.pop("fc.bias")
    a["evil.weight"] = np.zeros(2, np.float32)
    p = tmp_path / "keys.npz"
    np.savez(p, **a)
    with pytest.raises(CheckpointError, match=r"missing \['fc.bias'\], unexpected \['evil.weight'\]"):
        load_checkpoint(p)


def test_hostile_object_array_is_never_unpickled(saved, tmp_path):
    _, path = saved
    marker = tmp_path / "pwned"
    hostile = tmp_path / "hostile.npz"
    _rewrite(path, hostile, **{"fc.bias": np.array([Touch(marker)], dtype=object)})
    with pytest.raises(CheckpointError, match="hostile.npz is not a readable hybridtraj checkpoint"):
        load_checkpoint(hostile)
    assert not marker.exists()
    # the payload is live: a loader that allowed pickles would have run it
    with np.load(hostile, allow_pickle=True) as z:
        z["fc.bias"]
    assert marker.exists()


def test_hostile_metadata_is_never_unpickled(saved, tmp_path):
    _, path = saved
    marker = tmp_path / "pwned-meta"
    hostile = tmp_path / "meta-hostile.npz"
    a = npz_arrays(path)
    a[META] = np.array([Touch(marker)], dtype=object)
    np.savez(hostile, **a)
    with pytest.raises(CheckpointError):
        load_checkpoint(hostile)
    assert not marker.exists()


def _member_data_span(path, name):
    """Byte range of the compressed data of archive member ``name``."""
    raw = path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(name)
    n, m = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
    start = info.header_offset + 30 + n + m
    return start, start + info.compress_size


def test_corrupt_compressed_member(saved, tmp_path):
    _, path = saved
    a, b = _member_data_span(path, "gru1.weight_ih_l0.npy")
    raw = bytearray(path.read_bytes())
    raw[a:b] = b"\xff" * (b - a)  # a deflate block of the reserved type 11: "invalid block type"
    bad = tmp_path / "deflate.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="deflate.npz is not a readable hybridtraj checkpoint"):
        load_checkpoint(bad)


@pytest.mark.parametrize(
    "change",
    [
        lambda m: m["normalizer"].update(matrix=[[1.0]]),
        lambda m: m["normalizer"].update(mean=[0.0, 0.0]),
        lambda m: m.update(output_scale=float("nan")),
        lambda m: m.update(variance_scale=-1.0),
    ],
    ids=["normalizer-matrix-shape", "normalizer-mean-shape", "nan-output-scale", "negative-variance-scale"],
)
def test_tampered_normaliser_or_scales(saved, tmp_path, change):
    _, path = saved
    meta = _meta(path)
    change(meta)
    bad = _rewrite(path, tmp_path / "tampered.npz", meta)
    with pytest.raises(CheckpointError, match="tampered.npz"):
        load_checkpoint(bad)
