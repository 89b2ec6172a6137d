"""Checkpoints that are hostile or out of range: refused with a CheckpointError that names the file and the
array, before anything the file does not back is allocated (hybridtraj.learned.checkpoint, ._npz)."""

from __future__ import annotations

import io
import json
import pickle
import zipfile

import numpy as np
import pytest
import torch
from _helpers import Touch, npz_arrays

from hybridtraj._paths import default_model_path
from hybridtraj.cli import main
from hybridtraj.learned import CheckpointError, LearnedModel, ModelConfig, Normalizer, load_checkpoint, save_checkpoint

META = "__metadata__"

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def model() -> LearnedModel:
    """A tiny model with a random (not zero) output layer, normalised on seeded features."""
    torch.manual_seed(0)
    cfg = ModelConfig(features="vel", hidden_size=8, num_layers=1, dropout=0.0)
    net = cfg.build()
    torch.nn.init.normal_(net.fc.weight, std=0.3)
    x = np.random.default_rng(0).normal(size=(32, 21, 3))
    return LearnedModel(cfg, Normalizer.fit(x, "white"), 1.3, net.eval(), 0.7, {"note": "tiny"})


@pytest.fixture
def saved(tmp_path, model):
    return save_checkpoint(model, tmp_path / "m.npz")


def _rewrite(src, dst, change=None, **arrays):
    """Copy of checkpoint ``src`` at ``dst``, its metadata changed in place by ``change``, arrays replaced."""
    a = npz_arrays(src)
    if change is not None:
        meta = json.loads(a[META].tobytes())
        change(meta)
        a[META] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    a.update(arrays)
    np.savez(dst, **a)
    return dst


def _add_member(src, dst, name, data, compress=zipfile.ZIP_STORED):
    """Copy of the archive ``src`` at ``dst`` with one more member ``name`` holding the bytes ``data``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        zout.writestr(name, data, compress_type=compress)
    return dst


def _npy_header(shape, descr="<f4"):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


# ---------------------------------------------------------------- values beyond float32
def test_float64_weights_beyond_float32_are_refused(saved, tmp_path):
    """1e300 is finite in float64 but infinite in float32, the network's dtype: it used to load and every
    forecast then failed with "positions must be finite", blaming the user's data."""
    big = np.full((3, 8), 1e300)
    bad = _rewrite(saved, tmp_path / "f64.npz", **{"fc.weight": big})
    with pytest.raises(CheckpointError, match=r"f64.npz: weight fc.weight .* beyond float32's range \(up to 1e\+300"):
        load_checkpoint(bad)
    # a float64 weight that float32 holds still loads, as float32
    fine = _rewrite(saved, tmp_path / "f64ok.npz", **{"fc.weight": np.full((3, 8), 0.25)})
    assert load_checkpoint(fine).weights["fc.weight"].dtype == np.float32


def test_constructor_checks_weights_after_the_float32_cast(model):
    weights = {**model.weights, "fc.bias": np.array([1e300, 0.0, 0.0])}
    with pytest.raises(ValueError, match="weight fc.bias must be finite floats .* beyond float32's range"):
        LearnedModel(model.config, model.normalizer, 1.0, weights=weights)


@pytest.mark.parametrize("key", ["mean", "matrix"])
def test_normaliser_beyond_float32_is_refused(saved, tmp_path, key):
    def change(meta):
        n = meta["normalizer"]
        n[key] = (np.asarray(n[key]) * 0 + 1e300).tolist() if key == "mean" else (1e300 * np.eye(3)).tolist()

    bad = _rewrite(saved, tmp_path / "norm.npz", change)
    with pytest.raises(CheckpointError, match=rf"norm.npz: the normaliser's {key} must be finite in float32"):
        load_checkpoint(bad)


def test_export_of_an_overflowing_checkpoint_exits_2(saved, tmp_path, capsys):
    """`hybridtraj export --model` wrote an ONNX graph full of inf and exited 0."""
    bad = _rewrite(saved, tmp_path / "f64.npz", **{"fc.weight": np.full((3, 8), 1e300)})
    out = tmp_path / "m.onnx"
    assert main(["export", "--model", str(bad), "--onnx", str(out)]) == 2
    assert "f64.npz: weight fc.weight" in capsys.readouterr().err
    assert not out.exists()


# ---------------------------------------------------------------- scales
@pytest.mark.parametrize("value", [1e-320, 1e-7, 1e7])
def test_variance_scale_out_of_range_is_refused_at_load_and_save(saved, tmp_path, model, value):
    bad = _rewrite(saved, tmp_path / "vs.npz", lambda m: m.update(variance_scale=value))
    with pytest.raises(CheckpointError, match=r"vs.npz: variance_scale must be a finite number in \[1e-06, 1e\+06\]"):
        load_checkpoint(bad)
    odd = LearnedModel(model.config, model.normalizer, model.output_scale, None, value, weights=model.weights)
    with pytest.raises(CheckpointError, match="the model to save as odd.npz: variance_scale must be"):
        save_checkpoint(odd, tmp_path / "odd.npz")
    assert not (tmp_path / "odd.npz").exists()


def test_numpy_scalars_are_saved_as_numbers(tmp_path, model):
    """np.float32 scales and np.int64 values in info made save_checkpoint crash with "not JSON serializable"."""
    m = LearnedModel(
        model.config,
        model.normalizer,
        np.float32(1.5),
        None,
        np.float64(0.9),
        {"seed": np.int64(3)},
        weights=model.weights,
    )
    back = load_checkpoint(save_checkpoint(m, tmp_path / "np.npz"))
    assert back.output_scale == 1.5 and back.info["seed"] == 3 and isinstance(back.info["seed"], int)
    bad = LearnedModel(model.config, model.normalizer, 1.0, None, 1.0, {"x": object()}, weights=model.weights)
    with pytest.raises(CheckpointError, match="save as bad.npz: its metadata cannot be written as JSON"):
        save_checkpoint(bad, tmp_path / "bad.npz")


def test_save_replaces_the_file_whole(saved, tmp_path, model, monkeypatch):
    """A save that fails part-way leaves the checkpoint that was there, and no temporary file."""
    before = saved.read_bytes()

    def broken(fh, **arrays):
        fh.write(b"PK\x03\x04 half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(model, saved)
    assert saved.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]
    load_checkpoint(saved)


def test_a_saved_checkpoint_has_the_permissions_of_a_new_file(tmp_path, model):
    """(written through a temporary file, which is created private: the checkpoint must not be)"""
    plain = tmp_path / "plain"
    plain.write_bytes(b"")
    saved = save_checkpoint(model, tmp_path / "m.npz")
    assert saved.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777


# ---------------------------------------------------------------- hostile archives
def test_deeply_nested_metadata_is_refused(saved, tmp_path):
    a = npz_arrays(saved)
    a[META] = np.frombuffer(b"[" * 100_000 + b"]" * 100_000, dtype=np.uint8)
    np.savez(tmp_path / "deep.npz", **a)
    with pytest.raises(CheckpointError, match="deep.npz: its metadata is corrupt .*nested too deeply"):
        load_checkpoint(tmp_path / "deep.npz")


def test_a_header_that_declares_more_than_the_member_holds(saved, tmp_path):
    """A header declaring 10**12 float32 (4 TB) in a member of a few bytes: MemoryError before."""
    bad = _add_member(saved, tmp_path / "huge.npz", "junk.npy", _npy_header((10**12,)))
    with pytest.raises(CheckpointError, match=r"huge.npz: weights do not match .*unexpected \['junk'\]"):
        load_checkpoint(bad)
    # in place of a weight the configuration expects: refused from its header, which the member does not back
    a = npz_arrays(saved)
    a.pop("fc.bias")
    np.savez(tmp_path / "base.npz", **a)
    bad = _add_member(tmp_path / "base.npz", tmp_path / "huge2.npz", "fc.bias.npy", _npy_header((10**12,)))
    with pytest.raises(CheckpointError, match=r"huge2.npz is not a readable .*'fc.bias' declares .*\(1000000000000,\)"):
        load_checkpoint(bad)


def test_an_unexpected_member_is_refused_without_decompressing_it(saved, tmp_path):
    """The member's compressed data is garbage: a loader that decompressed it first would report a damaged
    file; the names are checked first (an extra member of a gigabyte of zeros was inflated before)."""
    p = _add_member(saved, tmp_path / "extra.npz", "junk.npy", _npy_header((4,)) + bytes(16), zipfile.ZIP_DEFLATED)
    raw = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as zf:
        info = zf.getinfo("junk.npy")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    raw[start : start + info.compress_size] = b"\xff" * info.compress_size  # an invalid deflate block
    p.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"extra.npz: weights do not match .*unexpected \['junk'\]"):
        load_checkpoint(p)


def test_a_member_that_claims_more_than_deflate_can_expand_is_refused(tmp_path):
    from hybridtraj.learned.checkpoint import read_npz

    p = tmp_path / "bomb.npz"
    np.savez_compressed(p, a=np.zeros(1000))
    raw = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as zf:
        info = zf.getinfo("a.npy")
    cd = raw.rfind(b"PK\x01\x02")  # the central directory entry: uncompressed size at offset 24
    raw[cd + 24 : cd + 28] = (2**31).to_bytes(4, "little")
    assert int.from_bytes(raw[cd + 20 : cd + 24], "little") == info.compress_size
    p.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"bomb.npz is not a readable .* declares 2147483648 bytes, more than"):
        read_npz(p, "test archive")


@pytest.mark.parametrize("n", [10**6, 1025])  # (MAX_HIDDEN_SIZE is 1024)
def test_configuration_sizes_are_bounded(saved, tmp_path, n):
    """num_layers = 10**6 in the metadata took 18 s and 1.9 GB to build the names it implies."""
    key = "num_layers" if n == 10**6 else "hidden_size"
    bad = _rewrite(saved, tmp_path / "big.npz", lambda m: m["config"].update({key: n}))
    with pytest.raises(CheckpointError, match=rf"big.npz: .*{key} must be at most \d+; got {n}"):
        load_checkpoint(bad)
    with pytest.raises(ValueError, match=f"{key} must be at most"):
        ModelConfig(**{key: n})


def test_many_unexpected_members_give_a_short_message(saved, tmp_path):
    a = npz_arrays(saved)
    a.update({f"x{k:04d}": np.zeros(1, np.float32) for k in range(300)})
    np.savez(tmp_path / "many.npz", **a)
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(tmp_path / "many.npz")
    msg = str(info.value)
    assert "unexpected ['x0000', 'x0001', 'x0002', 'x0003', 'x0004', and 295 more]" in msg and len(msg) < 300


@pytest.mark.parametrize("kind", ["pickle", "text"])
def test_a_pickle_or_text_file_is_not_a_checkpoint_and_gets_no_unpickling_advice(tmp_path, kind):
    marker = tmp_path / "pwned"
    p = tmp_path / "x.npz"
    p.write_bytes(pickle.dumps(Touch(marker)) if kind == "pickle" else b"hello, not a checkpoint\n")
    with pytest.raises(CheckpointError, match="x.npz is not a readable hybridtraj checkpoint") as info:
        load_checkpoint(p)
    assert "pickle" not in str(info.value).replace("no pickle", "") and "allow_pickle" not in str(info.value)
    assert not marker.exists()


# ---------------------------------------------------------------- format and version
def test_a_checkpoint_without_its_version_is_refused(saved, tmp_path):
    bad = _rewrite(saved, tmp_path / "nov.npz", lambda m: m.pop("hybridtraj_version"))
    with pytest.raises(CheckpointError, match="nov.npz: the metadata's hybridtraj_version must be .* got None"):
        load_checkpoint(bad)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda m: m.update(hybridtraj_version="1.0.0"), "written by hybridtraj 1.0.0, a newer major version"),
        (lambda m: m.update(format="hybridtraj-checkpoint-2"), "written by a newer hybridtraj"),
        (lambda m: m.update(hybridtraj_version=7), "hybridtraj_version must be the version that wrote it"),
    ],
    ids=["newer-major", "newer-format", "not-a-string"],
)
def test_a_newer_checkpoint_is_refused(saved, tmp_path, change, message):
    bad = _rewrite(saved, tmp_path / "new.npz", change)
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(bad)


def test_a_checkpoint_of_a_newer_minor_version_loads(saved, tmp_path):
    ok = _rewrite(saved, tmp_path / "minor.npz", lambda m: m.update(hybridtraj_version="0.9.1"))
    assert load_checkpoint(ok).config.hidden_size == 8


def test_every_shipped_model_still_loads():
    paths = sorted(default_model_path().parent.glob("*.npz"))
    assert len(paths) >= 3  # the default and the ensemble's two other members
    for p in paths:
        m = load_checkpoint(p)
        assert m.config.hidden_size == 64 and 1 < m.variance_scale < 2, p.name


def _npy_bytes(shape, data: bytes) -> bytes:
    """An .npy member declaring float64 of ``shape`` (sizes need not be valid), followed by ``data``."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buf.getvalue() + data


def test_a_member_of_negative_sizes_or_encrypted_is_refused(tmp_path, saved):
    """A header of shape (-1, -2) with 16 bytes of data reached reshape (a bare ValueError; a traceback from
    `train --data`), and a member flagged as encrypted a RuntimeError from zipfile."""
    from hybridtraj.learned._npz import read_npz

    neg = tmp_path / "neg.npz"
    with zipfile.ZipFile(neg, "w") as z:
        z.writestr("positions.npy", _npy_bytes((-1, -2), b"\0" * 16))
    with pytest.raises(CheckpointError, match=r"declares the shape \(-1, -2\)"):
        read_npz(neg, "flights file", CheckpointError)
    raw = bytearray(saved.read_bytes())  # the encryption bit set in every central directory entry
    at = raw.find(b"PK\x01\x02")
    while at >= 0:
        raw[at + 8] |= 0x1
        at = raw.find(b"PK\x01\x02", at + 4)
    locked = tmp_path / "locked.npz"
    locked.write_bytes(bytes(raw))
    with zipfile.ZipFile(locked) as z:
        assert all(i.flag_bits & 0x1 for i in z.infolist())
    with pytest.raises(CheckpointError, match="is encrypted"):
        load_checkpoint(locked)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the overflow itself
def test_a_forecast_that_overflows_blames_the_forecaster_not_a_sample(tmp_path, saved):
    """Weights of 3e38 are valid float32 and load; the forecast overflows, and the error said "(drop or
    repair that sample)" of the user's data."""
    from hybridtraj import Predictor, ValidationError

    a = npz_arrays(saved)
    big = {k: np.full_like(a[k], 3e38) for k in ("fc.weight", "fc.bias")}  # their sum passes float32's range
    path = _rewrite(saved, tmp_path / "big.npz", **big)
    t = np.arange(21) * 0.1
    p = np.column_stack([t, 0 * t, 0 * t])
    with pytest.raises(ValidationError, match="must be finite") as exc:
        Predictor.load(path, fallback=None).predict(t, p)
    assert "drop or repair" not in str(exc.value) and "a forecast of 'learned'" in str(exc.value)
