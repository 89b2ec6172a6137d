"""Review 27 of checkpoints, the VECTOR importer and ONNX export: each test pins a fix (it fails on the code
before it), or the behaviour a fix must keep."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from _helpers import Touch, npz_arrays

from hybridtraj import Predictor
from hybridtraj.learned import (
    CheckpointError,
    LearnedForecaster,
    LearnedModel,
    default_model_path,
    load_checkpoint,
    save_checkpoint,
)
from hybridtraj.learned.dataset import MAX_NOISE
from hybridtraj.learned.forecaster import trained_noise

META = "__metadata__"


@pytest.fixture(scope="module")
def shipped() -> LearnedModel:
    return load_checkpoint(default_model_path())


def _rewritten(tmp_path: Path, change, name: str = "bad.npz") -> Path:  # noqa: ANN001
    """The shipped checkpoint with its metadata changed in place by ``change``."""
    arrays = npz_arrays(default_model_path())
    meta = json.loads(arrays[META].tobytes().decode("utf-8"))
    change(meta)
    arrays[META] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    np.savez(tmp_path / name, **arrays)
    return tmp_path / name


def _histories(seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.tile(0.1 * np.arange(30), (3, 1))
    v = rng.normal(scale=3.0, size=(3, 1, 3))
    p = v * t[..., None] + rng.normal(scale=0.02, size=(3, 30, 3))
    return t, p, t[:, -1:] + 0.1 * np.arange(1, 11)


# ---------------------------------------------------------------- metadata that lacks what every file records
@pytest.mark.parametrize("field", ["frame", "residual", "offset", "dropout"])
def test_a_config_field_missing_from_the_metadata_is_refused_not_defaulted(tmp_path, field):
    """The shipped model without its config's "frame" loaded as a world-frame model (its weights have the same
    shapes) and forecast 2.4 m off; any field missing took its default silently."""
    bad = _rewritten(tmp_path, lambda m: m["config"].pop(field))
    with pytest.raises(CheckpointError, match=rf"bad.npz: the metadata does not describe a valid model: its config "
                       rf"lacks \['{field}'\], which every checkpoint records"):  # fmt: skip
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match=rf"lacks \['{field}'\]"):  # as Predictor.load reaches it
        Predictor.load(bad)


@pytest.mark.parametrize(
    ("key", "value", "found"),
    [("info", [["note", 1]], "list"), ("info", None, "NoneType"), ("config", [1], "list"), ("normalizer", "x", "str")],
)
def test_metadata_entries_that_are_not_json_objects_are_named(tmp_path, key, value, found):
    """An info of [["note", 1]] loaded as {"note": 1}; None or a list config gave a bare TypeError's text."""
    bad = _rewritten(tmp_path, lambda m: m.update({key: value}))
    with pytest.raises(CheckpointError, match=f"bad.npz: .*: its {key} must be a JSON object; got {found}"):
        load_checkpoint(bad)


def test_a_config_field_of_a_newer_hybridtraj_is_named(tmp_path):
    bad = _rewritten(tmp_path, lambda m: m["config"].update(colour="red"))
    with pytest.raises(
        CheckpointError, match=r"its config holds fields this hybridtraj .* does not know: \['colour'\]"
    ):
        load_checkpoint(bad)


def test_a_metadata_without_its_info_still_loads(tmp_path, shipped):
    t, p, ft = _histories()
    model = load_checkpoint(_rewritten(tmp_path, lambda m: m.pop("info")))
    assert model.info == {}
    assert np.array_equal(LearnedForecaster(model).predict(t, p, ft).positions[0, :1], LearnedForecaster(
        shipped).predict(t, p, ft).positions[0, :1])  # fmt: skip


# ---------------------------------------------------------------- saving
@pytest.mark.parametrize("name", ["m" * 250 + ".npz", "模" * 80 + ".npz", "a model with spaces ü.npz"])
def test_save_takes_any_name_the_file_system_takes_and_loads_it_back_bit_for_bit(tmp_path, shipped, name):
    """A 254-byte name is valid, but the temporary file's name (the whole name plus 45 bytes) was not:
    saving raised OSError 'File name too long'."""
    path = save_checkpoint(shipped, tmp_path / name)
    t, p, ft = _histories(1)
    a, b = LearnedForecaster(shipped).predict(t, p, ft), LearnedForecaster(load_checkpoint(path)).predict(t, p, ft)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.position_cov, b.position_cov)
    assert sorted(os.listdir(tmp_path)) == [name]  # no temporary file left


def test_save_writes_through_a_symbolic_link(tmp_path, shipped):
    """A link to the models' store (``current.npz -> store/v2.npz``) was replaced by a regular file, the
    link gone and its target left as it was."""
    store = tmp_path / "store"
    store.mkdir()
    (store / "v2.npz").write_bytes(b"old")
    link = tmp_path / "current.npz"
    link.symlink_to(store / "v2.npz")
    assert save_checkpoint(shipped, link) == link
    assert link.is_symlink() and os.readlink(link) == str(store / "v2.npz")
    assert load_checkpoint(store / "v2.npz").config == shipped.config
    assert sorted(os.listdir(store)) == ["v2.npz"] and sorted(os.listdir(tmp_path)) == ["current.npz", "store"]


def test_save_puts_the_data_on_disk_before_the_rename(tmp_path, shipped, monkeypatch):
    """Without an fsync before os.replace, a crash of the machine could leave the new name on an empty file,
    the old checkpoint gone."""
    events: list[str] = []
    fsync, replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append("fsync"), fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append("replace"), replace(a, b))[1])
    save_checkpoint(shipped, tmp_path / "m.npz")
    assert "fsync" in events and events.index("fsync") < events.index("replace")
    load_checkpoint(tmp_path / "m.npz")


def test_trained_noise_takes_no_unusable_record(shipped):
    """A record's max_noise of NaN (or inf, or -1) became the forecaster's noise limit: with NaN the variance
    floor never applied, with -1 always."""
    for value, expected in ((float("nan"), MAX_NOISE), (float("inf"), MAX_NOISE), (-1.0, MAX_NOISE), (0.3, 0.3)):
        m = LearnedModel(shipped.config, shipped.normalizer, shipped.output_scale, None, shipped.variance_scale,
                         {"data": {"max_noise": value}}, weights=shipped.weights)  # fmt: skip
        assert trained_noise(m) == expected


# ---------------------------------------------------------------- the VECTOR importer
def _vector(tmp_path: Path, name: str = "vel_max_8x1.pth", **stats) -> Path:
    torch = pytest.importorskip("torch")
    from hybridtraj.learned import TrajectoryRNN

    torch.manual_seed(0)
    torch.save(TrajectoryRNN(3, 8, 1).state_dict(), tmp_path / name)
    np.savez(tmp_path / "vel_stats.npz", **{"max_velocity": np.array(7.5), **stats})
    return tmp_path / name


def test_a_hostile_vector_file_gets_no_advice_to_unpickle_it(tmp_path):
    """torch's message, passed on whole, advised loading the file with weights_only=False or allowlisting
    its global (here pathlib.Path.touch): the very code execution the weights-only load refused."""
    torch = pytest.importorskip("torch")
    from hybridtraj.learned import load_vector

    _vector(tmp_path)
    marker = tmp_path / "pwned"
    p = tmp_path / "vel_max_8x1.pth"
    torch.save({"gru1.weight_hh_l0": Touch(marker), "fc.weight": torch.zeros(3, 8)}, p)
    with pytest.raises(CheckpointError, match="vel_max_8x1.pth is not a loadable weights-only PyTorch state_dict "
                       r"\(it holds something other than tensors.*\); nothing in it was executed") as info:  # fmt: skip
        load_vector(p)
    msg = str(info.value)
    assert "weights_only" not in msg and "safe_globals" not in msg and "trusted" not in msg and len(msg) < 300
    assert not marker.exists()
    p.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"state_dict \(the file is empty\)"):  # was "(EOFError: )"
        load_vector(p)


def test_a_vector_max_statistic_too_small_for_float32_is_refused_at_load(tmp_path):
    """A max_velocity of 1e-300 loaded; every forecast then failed on NaN positions."""
    pytest.importorskip("torch")
    from hybridtraj.learned import load_vector

    p = _vector(tmp_path, max_velocity=np.array(1e-300))
    with pytest.raises(CheckpointError, match="vel_stats.npz: max_velocity must be .* within float32's normal range"):
        load_vector(p)


# ---------------------------------------------------------------- ONNX export
def _tiny_model():  # noqa: ANN202
    pytest.importorskip("torch")
    from _helpers import tiny_learned_model

    t, p, _ = _histories(2)
    return tiny_learned_model(t, p, hidden_size=4, num_layers=1)


def test_an_opset_beyond_the_exporter_is_refused_before_export(tmp_path):
    """opset=24 printed torch's whole graph and raised a bare RuntimeError."""
    pytest.importorskip("onnx")
    import torch

    from hybridtraj import ValidationError
    from hybridtraj.learned.export import export_onnx

    newest = getattr(getattr(torch.onnx, "_constants", None), "ONNX_MAX_OPSET", None)
    if not isinstance(newest, int):
        pytest.skip("this torch does not say its newest opset")
    with pytest.raises(ValidationError, match=f"opset must be at most {newest}, the newest the installed torch"):
        export_onnx(_tiny_model(), tmp_path / "m.onnx", opset=newest + 1)
    assert not (tmp_path / "m.onnx").exists()


def test_export_replaces_the_file_whole(tmp_path, monkeypatch):
    """The graph was written onto the path, then read and written again with its metadata: a failure in
    between left the old file destroyed and a graph without its variance scale in its place."""
    onnx = pytest.importorskip("onnx")
    from hybridtraj.learned.export import export_onnx

    path = tmp_path / "m.onnx"
    path.write_bytes(b"the old graph")

    def broken(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise OSError("disk full")

    monkeypatch.setattr(onnx, "load", broken)
    with pytest.raises(OSError, match="disk full"):
        export_onnx(_tiny_model(), path)
    assert path.read_bytes() == b"the old graph" and os.listdir(tmp_path) == ["m.onnx"]
