"""The importer of the published VECTOR checkpoints (hybridtraj.learned.vector), checked against the
independent NumPy forward pass (hybridtraj.learned.numpy_rnn) and a by-hand reproduction of the
authors' pipeline. Tiny random checkpoints made here need no ../shared; the published ones do."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from _helpers import Touch

from hybridtraj import ModelNotAvailableError
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import CheckpointError, TrajectoryRNN, VectorForecaster, gru_encoder_decoder, load_vector
from hybridtraj.learned.features import window_features

VECTOR = Path(__file__).resolve().parents[2] / "shared" / "data" / "vector"
VECTOR_FILES = sorted(p for sub in ("sim", "mixed") for p in (VECTOR / sub).glob("*.pth")) if VECTOR.is_dir() else []
_ABSENT = pytest.param(None, marks=pytest.mark.skip(reason=f"no VECTOR checkpoints under {VECTOR}"))


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _stats(seed: int = 0, kind: str = "vel") -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    cov = A @ A.T
    out = {
        "input_mean": rng.normal(scale=0.5, size=3),
        "L_matrix": np.linalg.inv(np.linalg.cholesky(cov)),  # the whitening matrix itself
        "cov_matrix": cov,
        "input_std": np.sqrt(np.diag(cov)),
    }
    out["max_velocity" if kind == "vel" else "max_length"] = np.array(7.5 if kind == "vel" else 40.0)
    return out


def _tiny(folder: Path, name: str = "vel_max_8x1.pth", seed: int = 0, hidden: int = 8, layers: int = 1) -> Path:
    """A random published-style checkpoint and its statistics file in ``folder``."""
    torch.manual_seed(seed)
    sd = TrajectoryRNN(3, hidden, layers).state_dict()
    p = folder / name
    torch.save(sd, p)
    kind = name.split("_")[0]
    np.savez(folder / f"{kind}_stats.npz", **_stats(seed, kind))
    return p


def _grid_history(B: int = 3, seed: int = 1, t0: float = 5.0):
    """Histories already on the 0.1 s grid: 21 samples of a smooth curved path."""
    rng = np.random.default_rng(seed)
    t = t0 + 0.1 * np.arange(21)
    v = rng.normal(scale=3.0, size=(B, 1, 3))
    w = rng.uniform(0.3, 1.0, size=(B, 1, 3))
    tt = np.broadcast_to(t, (B, 21))
    p = rng.normal(scale=20.0, size=(B, 1, 3)) + v * tt[..., None] + np.sin(w * tt[..., None])
    return np.array(tt), p


def _numpy_weights(ckpt) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy() for k, v in ckpt.net.state_dict().items()}


def _authors_by_hand(ckpt, t, p) -> np.ndarray:
    """Finite differences (last repeated) -> normalise -> NumPy forward -> denormalise -> Euler steps."""
    v = np.diff(p, axis=1) / 0.1
    v = np.concatenate([v, v[:, -1:]], axis=1)
    st = ckpt.stats
    if ckpt.norm == "white":
        x = (v - st["input_mean"]) @ st["L_matrix"].T
    else:
        x = v / float(st["max_velocity"])
    y = gru_encoder_decoder(_numpy_weights(ckpt), x)
    if ckpt.norm == "white":
        vel = y @ np.linalg.inv(st["L_matrix"].T) + st["input_mean"]
    else:
        vel = y * float(st["max_velocity"])
    return p[:, -1:] + np.cumsum(vel * 0.1, axis=1)


# ---------------------------------------------------------------- tiny checkpoints made here
@pytest.mark.parametrize("name", ["vel_max_8x1.pth", "vel_white_8x1.pth", "pos_max_8x2.pth", "pos_white_16x2.pth"])
def test_tiny_checkpoint_loads_and_matches_numpy(tmp_path, name):
    h, layers = (int(s) for s in name[:-4].split("_")[2].split("x"))
    path = _tiny(tmp_path, name, seed=2, hidden=h, layers=layers)
    ckpt = load_vector(path)
    assert ckpt.kind == name[:3] and ckpt.norm == name.split("_")[1] and ckpt.name == name[:-4]
    assert ckpt.hidden_size == h and ckpt.num_layers == layers
    assert not ckpt.net.training
    x = np.random.default_rng(3).normal(size=(4, 21, 3))
    with torch.no_grad():
        y, lv = ckpt.net(torch.as_tensor(x, dtype=torch.float32))
    assert lv is None
    np.testing.assert_allclose(y.numpy(), gru_encoder_decoder(_numpy_weights(ckpt), x), rtol=0, atol=1e-5)


@pytest.mark.parametrize("norm", ["max", "white"])
def test_normalise_round_trip(tmp_path, norm):
    ckpt = load_vector(_tiny(tmp_path, f"vel_{norm}_8x1.pth"))
    x = np.random.default_rng(4).normal(scale=3.0, size=(2, 21, 3))
    np.testing.assert_allclose(ckpt.denormalise(ckpt.normalise(x)), x, rtol=0, atol=1e-10)
    if norm == "white":  # whitening: the statistics' covariance maps to the identity
        st = ckpt.stats
        np.testing.assert_allclose(st["L_matrix"] @ st["cov_matrix"] @ st["L_matrix"].T, np.eye(3), atol=1e-10)
    else:
        np.testing.assert_allclose(ckpt.normalise(x), x / 7.5, rtol=0, atol=1e-12)


@pytest.mark.parametrize("norm", ["max", "white"])
def test_authors_mode_reproduced_by_hand(tmp_path, norm):
    ckpt = load_vector(_tiny(tmp_path, f"vel_{norm}_8x1.pth", seed=5))
    t, p = _grid_history()
    fc = VectorForecaster(ckpt)  # frontend=None: the authors' way
    assert fc.name == f"vector-vel_{norm}_8x1-authors"
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = fc.predict(t, p, fut)
    expect = _authors_by_hand(ckpt, t, p)
    np.testing.assert_allclose(f.positions, expect, rtol=0, atol=1e-4)
    np.testing.assert_allclose(
        f.velocities, np.diff(np.concatenate([p[:, -1:], expect], 1), axis=1) / 0.1, rtol=0, atol=1e-3
    )
    assert f.position_cov.shape == (3, 10, 3, 3) and np.all(np.isfinite(f.position_cov))
    # between grid points the forecast is interpolated linearly
    half = fc.predict(t, p, t[:, -1:] + np.array([0.05, 0.15]))
    np.testing.assert_allclose(half.positions[:, 0], 0.5 * (p[:, -1] + expect[:, 0]), rtol=0, atol=1e-4)
    np.testing.assert_allclose(half.positions[:, 1], 0.5 * (expect[:, 0] + expect[:, 1]), rtol=0, atol=1e-4)


def test_authors_mode_resamples_off_grid_histories(tmp_path):
    ckpt = load_vector(_tiny(tmp_path, "vel_max_8x1.pth", seed=6))
    t, p = _grid_history(B=2, seed=7)
    # the same straight-line-between-samples path, sampled at twice the rate: the resampled grid is the same
    tm = 0.5 * (t[:, 1:] + t[:, :-1])
    pm = 0.5 * (p[:, 1:] + p[:, :-1])
    t2 = np.sort(np.concatenate([t, tm], axis=1), axis=1)
    p2 = np.empty((2, 41, 3))
    p2[:, 0::2], p2[:, 1::2] = p, pm
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    fc = VectorForecaster(ckpt)
    np.testing.assert_allclose(fc.predict(t2, p2, fut).positions, fc.predict(t, p, fut).positions, rtol=0, atol=1e-9)


def test_filtered_mode_reproduced_by_hand(tmp_path):
    ckpt = load_vector(_tiny(tmp_path, "vel_white_8x1.pth", seed=8))
    t, p = _grid_history(seed=9)
    fe = KalmanFrontEnd()
    fc = VectorForecaster(ckpt, frontend=fe)
    assert fc.name.endswith("-filtered")
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = fc.predict(t, p, fut)
    feat = window_features(fe, t - t[:, -1:], p - p[:, -1:], "vel")
    st = ckpt.stats
    y = gru_encoder_decoder(_numpy_weights(ckpt), (feat.x - st["input_mean"]) @ st["L_matrix"].T)
    vel = y @ np.linalg.inv(st["L_matrix"].T) + st["input_mean"]
    expect = (feat.origin + p[:, -1])[:, None] + np.cumsum(vel * 0.1, axis=1)
    np.testing.assert_allclose(f.positions, expect, rtol=0, atol=1e-4)


def test_position_model(tmp_path):
    ckpt = load_vector(_tiny(tmp_path, "pos_max_8x1.pth", seed=10))
    t, p = _grid_history(seed=11)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = VectorForecaster(ckpt).predict(t, p, fut)
    expect = gru_encoder_decoder(_numpy_weights(ckpt), p / 40.0) * 40.0  # absolute positions in and out
    np.testing.assert_allclose(f.positions, expect, rtol=0, atol=1e-4)


def test_explicit_stats_path(tmp_path):
    path = _tiny(tmp_path, "vel_max_8x1.pth")
    other = tmp_path / "elsewhere.npz"
    np.savez(other, **{**_stats(0), "max_velocity": np.array(2.0)})
    assert load_vector(path, stats=other).stats["max_velocity"] == 2.0
    assert load_vector(path).stats["max_velocity"] == 7.5


# ---------------------------------------------------------------- refusals
def test_bad_name(tmp_path):
    p = tmp_path / "model.pth"
    p.write_bytes(b"")
    with pytest.raises(
        CheckpointError, match="path must name a VECTOR checkpoint like vel_white_64x2.pth; got 'model.pth'"
    ):
        load_vector(p)


def test_missing_checkpoint_and_stats(tmp_path):
    with pytest.raises(ModelNotAvailableError, match="no VECTOR checkpoint at .*vel_max_8x1.pth"):
        load_vector(tmp_path / "vel_max_8x1.pth")
    torch.save(TrajectoryRNN(3, 8, 1).state_dict(), tmp_path / "vel_max_8x1.pth")
    with pytest.raises(
        ModelNotAvailableError, match="the statistics file .*vel_stats.npz.* of vel_max_8x1.pth is missing"
    ):
        load_vector(tmp_path / "vel_max_8x1.pth")
    with pytest.raises(FileNotFoundError):
        load_vector(tmp_path / "vel_max_8x1.pth")


def test_not_vector_weights(tmp_path):
    np.savez(tmp_path / "vel_stats.npz", **_stats())
    torch.save(torch.zeros(3), tmp_path / "vel_max_8x1.pth")
    with pytest.raises(
        CheckpointError, match=r"vel_max_8x1.pth does not hold VECTOR weights \(gru1.\*, gru2.\*, fc.\*\)"
    ):
        load_vector(tmp_path / "vel_max_8x1.pth")
    torch.save(TrajectoryRNN(4, 8, 1).state_dict(), tmp_path / "vel_max_8x1.pth")  # 4 inputs, not 3
    with pytest.raises(CheckpointError, match="vel_max_8x1.pth: weights do not fit a 8x1 VECTOR network"):
        load_vector(tmp_path / "vel_max_8x1.pth")
    (tmp_path / "vel_max_8x1.pth").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="is not a loadable weights-only PyTorch state_dict"):
        load_vector(tmp_path / "vel_max_8x1.pth")


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("writer", ["torch.save", "pickle.dump"])
def test_hostile_pickle_is_never_run(tmp_path, writer):
    marker = tmp_path / "pwned"
    np.savez(tmp_path / "vel_stats.npz", **_stats())
    p = tmp_path / "vel_white_8x1.pth"
    payload = {"gru1.weight_hh_l0": Touch(marker), "fc.weight": Touch(marker)}
    if writer == "torch.save":
        torch.save(payload, p)
    else:
        with p.open("wb") as fh:
            pickle.dump(payload, fh)
    with pytest.raises(CheckpointError, match="vel_white_8x1.pth is not a loadable weights-only PyTorch state_dict"):
        load_vector(p)
    assert not marker.exists()
    # the payload is live: an unrestricted loader would have run it
    if writer == "torch.save":
        torch.load(p, weights_only=False)
    else:
        with p.open("rb") as fh:
            pickle.load(fh)
    assert marker.exists()


def test_hostile_stats_are_never_unpickled(tmp_path):
    path = _tiny(tmp_path, "vel_max_8x1.pth")
    marker = tmp_path / "pwned"
    np.savez(tmp_path / "vel_stats.npz", **{**_stats(), "input_mean": np.array([Touch(marker)], dtype=object)})
    with pytest.raises(ValueError, match="holds Python objects, which is refused unread"):
        load_vector(path)
    assert not marker.exists()


def test_hostile_stats_raise_checkpoint_error(tmp_path):
    path = _tiny(tmp_path, "vel_max_8x1.pth")
    np.savez(tmp_path / "vel_stats.npz", **{**_stats(), "input_mean": np.array([Touch(tmp_path / "m")], dtype=object)})
    with pytest.raises(CheckpointError, match="vel_stats.npz"):
        load_vector(path)


def test_truncated_stats_raise_checkpoint_error(tmp_path):
    path = _tiny(tmp_path, "vel_max_8x1.pth")
    raw = (tmp_path / "vel_stats.npz").read_bytes()
    (tmp_path / "vel_stats.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="vel_stats.npz"):
        load_vector(path)


def test_stats_without_the_needed_keys(tmp_path):
    path = _tiny(tmp_path, "vel_white_8x1.pth")
    np.savez(tmp_path / "vel_stats.npz", max_velocity=np.array(5.0))  # white needs input_mean and L_matrix
    with pytest.raises(CheckpointError, match="vel_stats.npz"):
        load_vector(path)


# ---------------------------------------------------------------- published checkpoints (../shared)
def _normalised_inputs(ckpt, seed: int) -> np.ndarray:
    """Random inputs in the normalised space: within [-1, 1] for max scaling, standard normal for white."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(8, 21, 3)) if ckpt.norm == "max" else rng.normal(size=(8, 21, 3))


@pytest.mark.shared
@pytest.mark.parametrize("path", VECTOR_FILES or [_ABSENT], ids=lambda p: p and f"{p.parent.name}/{p.name}")
def test_published_checkpoint_matches_numpy(shared_dir, path):
    """The imported network is the published one: its forward equals the independent NumPy forward.

    Exactly (1e-8) in float64. In float32, as ``VectorCheckpoint.run`` evaluates it, within 1e-4 plus the
    model's own sensitivity: some published 128x3 models (sim/vel_max, sim/vel_white) move their outputs by
    ~1e-2 for a 1e-7 change of the input even in float64, so float32 rounding alone cannot agree to 1e-4.
    """
    ckpt = load_vector(path)
    assert ckpt.kind == path.name[:3] and ckpt.norm == path.name.split("_")[1]
    assert not ckpt.net.training
    x = _normalised_inputs(ckpt, seed=12)
    w = _numpy_weights(ckpt)
    ref = gru_encoder_decoder(w, x)
    net64 = copy.deepcopy(ckpt.net).double()
    with torch.no_grad():
        y64, _ = net64(torch.as_tensor(x, dtype=torch.float64))
        y32, _ = ckpt.net(torch.as_tensor(x, dtype=torch.float32))
    np.testing.assert_allclose(y64.numpy(), ref, rtol=0, atol=1e-8)
    sensitivity = np.abs(gru_encoder_decoder(w, x * (1 + 1e-7 * np.random.default_rng(13).normal(size=x.shape))) - ref)
    np.testing.assert_allclose(y32.numpy(), ref, rtol=0, atol=1e-4 + 20 * float(sensitivity.max()))


@pytest.mark.shared
@pytest.mark.parametrize("name", ["sim/vel_white_64x2.pth", "sim/vel_max_64x2.pth", "mixed/vel_white_128x3.pth"])
def test_published_vel_model_authors_mode_by_hand(shared_dir, name):
    path = VECTOR / name
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    ckpt = load_vector(path)
    t, p = _grid_history(B=4, seed=13)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = VectorForecaster(ckpt).predict(t, p, fut)
    np.testing.assert_allclose(f.positions, _authors_by_hand(ckpt, t, p), rtol=0, atol=1e-4)


# ---------------------------------------------------------------- values beyond float32, bad stats, past 1 s
def test_float64_weights_beyond_float32_are_refused(tmp_path):
    """A float64 1e300 is finite in the file and infinite in the float32 network: it used to load, and every
    forecast then failed with "positions must be finite" about the user's data."""
    path = _tiny(tmp_path, "vel_max_8x1.pth")
    sd = {k: v.double() for k, v in torch.load(path, weights_only=True).items()}
    sd["fc.weight"][0, 0] = 1e300
    torch.save(sd, path)
    with pytest.raises(CheckpointError, match=r"vel_max_8x1.pth: the weights must be finite in float32.*: fc.weight"):
        load_vector(path)


@pytest.mark.parametrize(
    "entry, found",
    [
        ({"note": np.array(["made by me"])}, r"note \(<U10\)"),
        ({"L_matrix": np.eye(3) * (1 + 1j)}, r"L_matrix \(complex128\)"),
    ],
    ids=["string", "complex"],
)
def test_stats_entries_must_be_real_numbers(tmp_path, entry, found):
    """A string entry raised a bare ValueError ("could not convert string to float")."""
    path = _tiny(tmp_path, "vel_white_8x1.pth")
    np.savez(tmp_path / "vel_stats.npz", **{**_stats(), **entry})
    with pytest.raises(CheckpointError, match=f"vel_stats.npz: every entry .* must hold real numbers; got {found}"):
        load_vector(path)


def test_stats_beyond_float32_are_refused(tmp_path):
    path = _tiny(tmp_path, "vel_white_8x1.pth")
    np.savez(tmp_path / "vel_stats.npz", **{**_stats(), "L_matrix": 1e300 * np.eye(3)})
    with pytest.raises(CheckpointError, match="vel_stats.npz: L_matrix must be finite in float32"):
        load_vector(path)


@pytest.mark.parametrize("frontend", [None, KalmanFrontEnd()], ids=["authors", "filtered"])
def test_forecast_past_one_second_goes_on_at_the_last_velocity(tmp_path, frontend):
    """Beyond the network's 1 s the position was frozen (the same x at 1, 1.5, 2 and 3 s)."""
    ck = load_vector(_tiny(tmp_path, "vel_max_8x1.pth", seed=3))
    t, p = _grid_history(2, seed=4)
    fc = VectorForecaster(ck, frontend)
    t_last = t[:, -1:]
    grid = fc.predict(t, p, t_last + 0.1 * np.arange(1, 11))
    far = fc.predict(t, p, t_last + np.array([1.0, 1.5, 2.0, 3.0]))
    v_end = grid.velocities[:, -1]
    np.testing.assert_allclose(far.positions[:, 0], grid.positions[:, -1], atol=1e-12)
    for k, tau in enumerate([1.0, 1.5, 2.0, 3.0]):
        np.testing.assert_allclose(far.positions[:, k], grid.positions[:, -1] + (tau - 1.0) * v_end, atol=1e-9)
        np.testing.assert_allclose(far.velocities[:, k], v_end, atol=1e-12)
    assert np.all(np.linalg.norm(far.positions[:, 3] - far.positions[:, 0], axis=-1) > 1e-3)  # it moves


@pytest.mark.parametrize("name", ["vel_max_8x1.pth", "pos_max_8x1.pth"])
def test_authors_mode_extends_a_short_history_at_its_first_velocity(tmp_path, name):
    """A 1 s history of a straight line at constant velocity: the 2 s grid the network reads is the same line
    (before, the grid held the first sample for the missing second: a standstill, then a jump in velocity),
    so the forecast equals that of a 2 s history of the line."""
    ckpt = load_vector(_tiny(tmp_path, name, seed=12))
    v = np.array([[4.0, -2.0, 0.5]])
    t_long = 3.0 + 0.1 * np.arange(21)[None, :]
    p_long = np.array([1.0, 2.0, 3.0]) + (t_long - 3.0)[..., None] * v
    fut = t_long[:, -1:] + 0.1 * np.arange(1, 11)
    fc = VectorForecaster(ckpt)
    whole = fc.predict(t_long, p_long, fut).positions
    short = fc.predict(t_long[:, 10:], p_long[:, 10:], fut).positions
    np.testing.assert_allclose(short, whole, rtol=0, atol=1e-9)
