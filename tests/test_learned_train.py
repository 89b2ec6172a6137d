"""Training windows and training (hybridtraj.learned.dataset / train), on a few tiny simulated flights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import ModelConfig, TrainConfig, train
from hybridtraj.learned.dataset import (
    HORIZON_STEPS,
    WindowSet,
    build_windows,
    concat_windows,
    split_flights,
    stamp_errors,
)
from hybridtraj.learned.train import calibrate_variance, position_loss, predict_windows, teacher_displacements
from hybridtraj.metrics import CHI2_3DOF_95
from hybridtraj.synth import simulate_flights

N_FLIGHTS = 12
EVERY = 10  # 100 Hz simulation, 0.1 s grid


pytestmark = pytest.mark.usefixtures("restore_torch_threads")  # training sets the thread count


@pytest.fixture(scope="module")
def sim():
    return simulate_flights(N_FLIGHTS, duration=12.0, rate=100.0, seed=3)


@pytest.fixture(scope="module")
def splits():
    return split_flights(N_FLIGHTS, seed=0)


@pytest.fixture(scope="module")
def windows(sim, splits):
    tr, va, _ = splits
    fe = KalmanFrontEnd()
    return (
        build_windows(sim, tr, fe, "vel+acc", stride=3, seed=1),
        build_windows(sim, va, fe, "vel+acc", stride=3, seed=2),
    )


def _train(windows, seed=0, **kw):
    ws, vs = windows
    cfg = ModelConfig(hidden_size=16, num_layers=1, features="vel+acc", **kw)
    return train(cfg, ws, vs, TrainConfig(epochs=4, batch_size=64, seed=seed, threads=1), progress=False)


@pytest.fixture(scope="module")
def trained(windows):
    old = torch.get_num_threads()
    model = _train(windows)
    torch.set_num_threads(old)
    return model


# ---------------------------------------------------------------- split and windows
@pytest.mark.parametrize("n", [10, 12, 37, 100])
def test_split_flights_is_a_partition(n):
    tr, va, te = split_flights(n, seed=4)
    both = np.concatenate([tr, va, te])
    assert np.array_equal(np.sort(both), np.arange(n))  # every flight exactly once: no flight in two splits
    assert not (set(tr) & set(va) or set(tr) & set(te) or set(va) & set(te))
    assert len(tr) == round(0.8 * n) and len(va) >= 1 and len(te) >= 1
    for s in (tr, va, te):
        assert np.all(np.diff(s) > 0)
    # seeded: reproducible, and another seed gives another split
    assert all(np.array_equal(a, b) for a, b in zip((tr, va, te), split_flights(n, seed=4), strict=True))
    assert not np.array_equal(tr, split_flights(n, seed=5)[0])


def _grid_starts(sim, stride):
    S = sim.times[::EVERY].shape[0]
    return np.arange(0, S - 21 - HORIZON_STEPS + 1, stride)


def test_windows_carry_their_flight_and_only_its_truth(sim):
    """Without jitter, quantisation or yaw the targets are the simulated truth of the window's own flight."""
    flights = np.array([1, 4, 7])
    stride = 4
    ws = build_windows(
        sim,
        flights,
        KalmanFrontEnd(),
        "vel",
        stride=stride,
        max_truth_jitter=0.0,
        quantised_share=0.0,
        yaw=False,
        seed=5,
    )
    starts = _grid_starts(sim, stride)
    assert len(ws) == flights.size * starts.size
    assert ws.x.shape == (len(ws), 21, 3) and ws.target.shape == (len(ws), 10, 3) and ws.noise.shape == (len(ws),)
    assert set(np.unique(ws.flight)) == set(flights)
    truth = sim.positions[:, ::EVERY]
    for f in flights:
        rows = np.flatnonzero(ws.flight == f)
        assert rows.size == starts.size
        expect = np.stack([truth[f, s + 21 : s + 31] for s in starts])
        np.testing.assert_allclose(ws.target[rows], expect, rtol=0, atol=1e-9)
        # and not some other flight's truth
        other = flights[flights != f][0]
        assert np.abs(ws.target[rows] - np.stack([truth[other, s + 21 : s + 31] for s in starts])).max() > 1.0
    # histories are the 21 samples before the target: the last one is close to the origin
    last_hist = np.stack([truth[f, s + 20] for f in flights for s in starts])
    assert np.median(np.linalg.norm(ws.origin - last_hist, axis=1)) < 0.3


def test_windows_of_the_grid_flights_are_those_of_the_full_rate_ones(sim, splits):
    """Training keeps the truth on the 0.1 s grid (``simulate_flights(every=10)``): the same windows, bit for bit."""
    grid = simulate_flights(N_FLIGHTS, duration=12.0, rate=100.0, seed=3, every=EVERY)
    fe = KalmanFrontEnd()
    kw = dict(stride=3, seed=1, frame="heading")
    a = build_windows(sim, splits[0], fe, "vel+acc+levels", **kw)
    b = build_windows(grid, splits[0], fe, "vel+acc+levels", **kw)
    for f in ("x", "origin", "velocity", "target", "noise", "flight"):
        np.testing.assert_array_equal(getattr(b, f), getattr(a, f))


@pytest.mark.parametrize("frame", ["world", "heading"])
def test_windows_do_not_depend_on_the_chunk_size(sim, splits, frame):
    """The features are computed chunk by chunk into the outputs: chunk boundaries must not show."""
    fe = KalmanFrontEnd()
    kw = dict(stride=3, seed=2, frame=frame)
    whole = build_windows(sim, splits[0], fe, "vel+acc+levels", **kw)
    parts = build_windows(sim, splits[0], fe, "vel+acc+levels", chunk=37, **kw)
    assert len(whole) > 3 * 37 and whole.x.dtype == np.float32 and whole.x.flags.c_contiguous
    for f in ("x", "origin", "velocity", "target", "noise", "flight"):
        np.testing.assert_allclose(getattr(parts, f), getattr(whole, f), rtol=0, atol=1e-12)


def test_targets_are_noise_free(sim, splits):
    tr = splits[0][:4]
    fe = KalmanFrontEnd()
    kw = dict(stride=6, seed=6)
    clean = build_windows(sim, tr, fe, "vel", max_noise=0.3, zero_noise_share=1.0, **kw)
    noisy = build_windows(sim, tr, fe, "vel", max_noise=0.3, zero_noise_share=0.0, **kw)
    assert np.all(clean.noise == 0.0)
    assert np.all((noisy.noise >= 0.005 - 1e-12) & (noisy.noise <= 0.3 + 1e-12))
    np.testing.assert_array_equal(noisy.target, clean.target)  # the same truth: noise only on histories
    np.testing.assert_array_equal(noisy.flight, clean.flight)
    assert np.abs(noisy.x - clean.x).max() > 0.05  # ... which did get the noise
    assert np.abs(noisy.origin - clean.origin).max() > 1e-3


def test_noise_levels_mix(sim, splits):
    ws = build_windows(sim, splits[0], KalmanFrontEnd(), "vel", stride=3, seed=7)
    zero = ws.noise == 0
    assert 0.1 < zero.mean() < 0.4  # about a quarter noise-free
    assert np.all((ws.noise[~zero] >= 0.005 - 1e-12) & (ws.noise[~zero] <= 0.3 + 1e-12))


@pytest.mark.filterwarnings("ignore:divide by zero encountered in log:RuntimeWarning")
def test_zero_max_noise_means_noise_free(sim, splits):
    ws = build_windows(sim, splits[0][:2], KalmanFrontEnd(), "vel", stride=6, max_noise=0.0, seed=6)
    assert np.all(ws.noise == 0.0)


def test_windows_are_reproducible(sim, splits):
    fe = KalmanFrontEnd()
    a = build_windows(sim, splits[1], fe, "vel+acc", stride=5, seed=8)
    b = build_windows(sim, splits[1], fe, "vel+acc", stride=5, seed=8)
    c = build_windows(sim, splits[1], fe, "vel+acc", stride=5, seed=9)
    for name in ("x", "origin", "velocity", "target", "noise", "flight"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.x, c.x)


def test_stamp_errors_move_samples_along_the_track():
    """A sample logged d seconds off its stamp sits at p + v d + a d^2 / 2: along the velocity when a = 0."""
    rng = np.random.default_rng(11)
    F, S = 400, 200
    v = rng.normal(size=(F, S, 3)) * 5.0
    a = np.zeros((F, S, 3))
    none = stamp_errors(v, a, 0.0, np.random.default_rng(1))
    assert np.all(none == 0.0)
    g = stamp_errors(v, a, 0.5, np.random.default_rng(1), max_error=(0.03, 0.08), rate=(0.1, 0.4))
    d = np.einsum("fsk,fsk->fs", g, v) / np.einsum("fsk,fsk->fs", v, v)  # the time offset of each sample
    np.testing.assert_allclose(g, v * d[..., None], rtol=0, atol=1e-12)  # along the track, nothing across
    assert np.abs(d).max() <= 0.08 + 1e-12
    hit = (d != 0).any(axis=1)
    assert 0.4 < hit.mean() < 0.6  # about half the flights
    share = (d[hit] != 0).mean(axis=1)
    assert share.min() > 0.02 and share.max() < 0.6 and 0.15 < share.mean() < 0.35  # 10-40% of their samples
    acc = rng.normal(size=(F, S, 3))
    g2 = stamp_errors(v, acc, 0.5, np.random.default_rng(1))
    np.testing.assert_allclose(g2 - g, 0.5 * acc * (d * d)[..., None], rtol=0, atol=1e-12)


def test_stamp_errors_reach_the_inputs_only_and_leave_every_other_draw(sim, splits):
    fe = KalmanFrontEnd()
    kw = dict(stride=4, seed=12)
    base = build_windows(sim, splits[0], fe, "vel+acc+levels", **kw)
    zero = build_windows(sim, splits[0], fe, "vel+acc+levels", stamp_error_share=0.0, **kw)
    late = build_windows(sim, splits[0], fe, "vel+acc+levels", stamp_error_share=0.9, **kw)
    for name in ("x", "origin", "velocity", "target", "noise", "flight"):
        np.testing.assert_array_equal(getattr(zero, name), getattr(base, name))  # 0: the windows as without the option
    np.testing.assert_array_equal(late.target, base.target)  # the truth stays on time (world frame) ...
    np.testing.assert_array_equal(late.noise, base.noise)  # ... and the noise draws are the same
    assert np.abs(late.x - base.x).max() > 0.05  # the histories moved
    with pytest.raises(ValueError, match="stamp_error_share must be a share in"):
        build_windows(sim, splits[0][:1], fe, "vel", stamp_error_share=1.5)


def test_subset(windows):
    ws = windows[0]
    mask = ws.flight == ws.flight[0]
    sub = ws.subset(mask)
    assert len(sub) == int(mask.sum())
    np.testing.assert_array_equal(sub.target, ws.target[mask])
    assert set(sub.flight) == {ws.flight[0]}


def test_concat_windows_keeps_the_flights_of_each_set_apart(windows):
    a, b = windows[0], windows[1]
    both = concat_windows([a, b])
    assert len(both) == len(a) + len(b)
    np.testing.assert_array_equal(both.x[: len(a)], a.x)
    np.testing.assert_array_equal(both.target[len(a) :], b.target)
    first, second = set(both.flight[: len(a)]), set(both.flight[len(a) :])
    assert first == set(a.flight) and not first & second  # b's ids moved past a's
    assert len(second) == len(set(b.flight))
    assert both.baseline is None
    with_base = WindowSet(b.x, b.origin, b.velocity, b.target, b.noise, b.flight, np.zeros_like(b.target))
    with pytest.raises(ValueError, match="all carry baseline velocities or all not"):
        concat_windows([a, with_base])
    with pytest.raises(ValueError, match="at least one window set"):
        concat_windows([])


def test_simulation_step_must_divide_the_grid():
    sim = simulate_flights(1, duration=4.0, rate=15.0, seed=0)
    with pytest.raises(ValueError, match="must divide the 0.1 s grid the training windows are cut on"):
        build_windows(sim, np.array([0]), KalmanFrontEnd(), "vel")


# ---------------------------------------------------------------- loss
def test_position_loss_is_the_mean_per_window_rmse():
    rng = np.random.default_rng(10)
    disp = torch.as_tensor(rng.normal(size=(5, 10, 3)))
    tgt = torch.as_tensor(rng.normal(size=(5, 10, 3)))
    total, rmse = position_loss(disp, None, tgt, 0.05)
    e = (disp - tgt).numpy()
    ref = np.mean(np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1)))
    assert float(rmse) == pytest.approx(ref, rel=1e-6) and float(total) == float(rmse)
    lv = torch.zeros(5, 10, 2, requires_grad=True)
    total2, rmse2 = position_loss(disp, lv, tgt, 0.05)
    assert float(rmse2.detach()) == float(rmse) and float(total2.detach()) > float(rmse2.detach())
    # the NLL term does not pull on the mean: its gradient with respect to the displacement is the RMSE's
    d1 = disp.clone().requires_grad_(True)
    position_loss(d1, lv, tgt, 0.05)[0].backward()
    d2 = disp.clone().requires_grad_(True)
    position_loss(d2, None, tgt, 0.05)[0].backward()
    torch.testing.assert_close(d1.grad, d2.grad)
    assert lv.grad is not None and torch.count_nonzero(lv.grad) > 0


# ---------------------------------------------------------------- training
def test_training_smoke(trained, windows):
    ws, vs = windows
    hist = trained.info["history"]
    assert [h["epoch"] for h in hist] == [1, 2, 3, 4]
    assert hist[-1]["train_rmse"] < hist[0]["train_rmse"]  # the loss falls
    assert all(np.isfinite(h["val_rmse"]) for h in hist)
    assert trained.info["best_val_rmse"] == pytest.approx(min(h["val_rmse"] for h in hist))
    assert trained.info["train_windows"] == len(ws) and trained.info["val_windows"] == len(vs)
    assert trained.info["train_config"]["seed"] == 0
    assert np.isfinite(trained.variance_scale) and trained.variance_scale > 0
    assert np.isfinite(trained.output_scale) and trained.output_scale > 0
    # the returned model is the best on the validation set
    d, lv = predict_windows(trained, vs)
    e = d - (vs.target - vs.origin[:, None])
    val = np.mean(np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1)))
    assert val == pytest.approx(trained.info["best_val_rmse"], rel=1e-5)
    assert lv.shape == (len(vs), 10, 2)


def test_variance_scale_calibrates_the_95_percent_ellipsoid(trained, windows):
    vs = windows[1]
    assert calibrate_variance(trained, vs) == pytest.approx(trained.variance_scale, rel=1e-12)
    d, lv = predict_windows(trained, vs)
    e = d[:, -1] - (vs.target[:, -1] - vs.origin)
    v = np.exp(lv[:, -1]) * trained.variance_scale
    m = (e[:, 0] ** 2 + e[:, 1] ** 2) / v[:, 0] + e[:, 2] ** 2 / v[:, 1]
    inside = np.mean(m <= CHI2_3DOF_95 * (1 + 1e-9))
    assert abs(inside - 0.95) <= 1.0 / len(vs) + 1e-9


def test_training_is_reproducible(trained, windows):
    again = _train(windows, seed=0)
    a, b = trained.net.state_dict(), again.net.state_dict()
    assert set(a) == set(b)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert again.variance_scale == trained.variance_scale
    assert [h["train_rmse"] for h in again.info["history"]] == [h["train_rmse"] for h in trained.info["history"]]
    other = _train(windows, seed=1)
    assert not torch.equal(other.net.state_dict()["gru1.weight_ih_l0"], a["gru1.weight_ih_l0"])


def test_training_without_uncertainty_and_record(windows, tmp_path):
    import json

    ws, vs = windows
    cfg = ModelConfig(
        hidden_size=8, num_layers=2, features="vel+acc", uncertainty=False, residual=False, normalisation="max"
    )
    rec = tmp_path / "r.json"
    m = train(
        cfg,
        ws,
        vs,
        TrainConfig(epochs=2, batch_size=64, seed=0, threads=1),
        progress=False,
        record=rec,
        info={"note": "x"},
    )
    assert m.variance_scale == 1.0
    assert predict_windows(m, vs)[1] is None
    data = json.loads(rec.read_text())
    assert data["config"] == cfg.to_dict() and data["note"] == "x" and len(data["history"]) == 2


def test_training_smoke_of_the_raw_features_and_the_offset_head(sim, splits):
    """A model that reads the samples' residuals and corrects its start point trains: its loss falls and
    the offset head leaves zero."""
    tr, va, _ = splits
    fe = KalmanFrontEnd()
    ws = build_windows(sim, tr, fe, "raw", stride=3, seed=1, frame="heading")
    vs = build_windows(sim, va, fe, "raw", stride=3, seed=2, frame="heading")
    assert ws.x.shape[-1] == 14
    cfg = ModelConfig(hidden_size=16, num_layers=1, features="raw", frame="heading", offset=True)
    m = train(cfg, ws, vs, TrainConfig(epochs=3, batch_size=64, seed=0, threads=1), progress=False)
    hist = m.info["history"]
    assert hist[-1]["train_rmse"] < hist[0]["train_rmse"]
    assert torch.count_nonzero(m.net.offset_head.weight) > 0


class _Clock:
    """A stand-in for the training module's ``time``: each reading is ``step`` seconds after the last."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def time(self) -> float:
        self.now += self.step
        return self.now


def test_anneal_lowers_the_learning_rate_once(windows, monkeypatch):
    import sys

    train_module = sys.modules["hybridtraj.learned.train"]  # the attribute of hybridtraj.learned is train()
    ws, vs = windows
    # three clock readings per epoch (record, budget, anneal): an epoch is 30 s; the budget of 2 minutes
    # is four epochs, its first half two
    monkeypatch.setattr(train_module, "time", _Clock(10.0))
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc")
    tc = TrainConfig(epochs=50, batch_size=64, seed=0, threads=1, max_minutes=2.0, anneal_at=0.5, gamma=0.1)
    model = train(cfg, ws, vs, tc, progress=False)
    lrs = [h["lr"] for h in model.info["history"]]
    assert lrs[0] == pytest.approx(1e-3)
    assert lrs[-1] == pytest.approx(1e-4)  # dropped once, by gamma
    assert len(set(np.round(np.log10(lrs), 6))) == 2 and len(lrs) >= 4
    assert model.info["train_config"]["anneal_at"] == 0.5
    # without anneal_at the rate stays (StepLR's 50 epochs are far)
    monkeypatch.setattr(train_module, "time", _Clock(10.0))
    plain = train(cfg, ws, vs, TrainConfig(epochs=5, batch_size=64, seed=0, threads=1), progress=False)
    assert all(h["lr"] == pytest.approx(1e-3) for h in plain.info["history"])


def _weights(net):
    return np.concatenate([p.detach().numpy().ravel() for p in net.parameters()])


def test_a_timed_run_replays_from_its_record_epoch_for_epoch(windows, monkeypatch):
    """The shipped models were trained against a time budget; their record says how many epochs ran and
    after which the rate dropped, and those two, as epochs and anneal_epoch, give the same weights."""
    import sys

    train_module = sys.modules["hybridtraj.learned.train"]
    ws, vs = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", dropout=0.0)
    monkeypatch.setattr(train_module, "time", _Clock(10.0))  # an epoch is 30 s of a 2-minute budget
    timed = train(
        cfg,
        ws,
        vs,
        TrainConfig(epochs=50, batch_size=64, lr=3e-2, seed=0, threads=1, max_minutes=2.0, anneal_at=0.5),
        progress=False,
    )
    hist = timed.info["history"]
    k = timed.info["annealed_after_epoch"]
    assert k is not None and [h["lr"] for h in hist].index(hist[-1]["lr"]) == k  # the first epoch at the low rate
    assert 1 < k < len(hist)
    assert int(np.argmin([h["val_rmse"] for h in hist])) + 1 > k  # the weights kept were trained after the drop
    monkeypatch.setattr(train_module, "time", _Clock(1000.0))  # the replay keeps no time: any clock
    replay = train(
        cfg,
        ws,
        vs,
        TrainConfig(epochs=len(hist), batch_size=64, lr=3e-2, seed=0, threads=1, anneal_epoch=k),
        progress=False,
    )
    np.testing.assert_array_equal(_weights(replay.net), _weights(timed.net))
    assert [h["val_rmse"] for h in replay.info["history"]] == [h["val_rmse"] for h in hist]
    assert [h["lr"] for h in replay.info["history"]] == [h["lr"] for h in hist]
    assert replay.variance_scale == timed.variance_scale and replay.info["annealed_after_epoch"] == k
    # one epoch off, and the weights differ: the test can tell
    other = train(
        cfg,
        ws,
        vs,
        TrainConfig(epochs=len(hist), batch_size=64, lr=3e-2, seed=0, threads=1, anneal_epoch=k + 1),
        progress=False,
    )
    assert not np.array_equal(_weights(other.net), _weights(timed.net))


def test_ema_returns_the_averaged_weights(windows):
    ws, vs = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc")

    def fit(ema):
        tc = TrainConfig(epochs=2, batch_size=64, seed=0, threads=1, ema=ema)
        return _weights(train(cfg, ws, vs, tc, progress=False).net)

    torch.manual_seed(0)  # what training starts from: the same seed, the same first draws
    start = _weights(cfg.build())
    live = fit(None)
    moved = np.max(np.abs(live - start))
    assert moved > 2e-3  # training moved the weights
    # an average that forgets nothing stays at the start; one that keeps nothing is the live weights
    np.testing.assert_allclose(fit(1.0 - 1e-7), start, atol=moved / 100)
    np.testing.assert_allclose(fit(1e-7), live, atol=moved / 100)
    middle = fit(0.98)  # about 50 steps: neither
    assert np.max(np.abs(middle - live)) > moved / 20 and np.max(np.abs(middle - start)) > moved / 20


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(anneal_at=0.5), "anneal_at needs max_minutes"),
        (dict(anneal_at=1.0, max_minutes=5.0), r"anneal_at must be a fraction in \(0, 1\); got 1.0"),
        (dict(anneal_at=0.0, max_minutes=5.0), r"anneal_at must be a fraction in \(0, 1\); got 0.0"),
        (dict(anneal_epoch=0), "anneal_epoch must be a positive integer; got 0"),
        (dict(anneal_epoch=2, anneal_at=0.5, max_minutes=5.0), "anneal_epoch and anneal_at are two ways"),
        (dict(ema=1.0), r"ema must be a decay in \(0, 1\) or None; got 1.0"),
        (dict(ema=0.0), r"ema must be a decay in \(0, 1\) or None; got 0.0"),
        (dict(ema=True), r"ema must be a decay in \(0, 1\) or None; got True"),
        (dict(threads=0), "threads must be a positive integer; got 0"),
        (dict(threads=1.5), "threads must be a positive integer; got 1.5"),
    ],
)
def test_anneal_at_is_checked(kw, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kw)


def test_heading_frame_windows(sim, splits):
    """Each window turned about its origin so that its last velocity points along +x: same features up
    to the turn, same distances, same noise draws."""
    from hybridtraj.learned.features import from_heading, heading

    tr, _, _ = splits
    fe = KalmanFrontEnd()
    world = build_windows(sim, tr[:3], fe, "vel+acc+levels", stride=7, seed=5)
    head = build_windows(sim, tr[:3], fe, "vel+acc+levels", stride=7, seed=5, frame="heading")
    np.testing.assert_array_equal(head.origin, world.origin)
    np.testing.assert_array_equal(head.noise, world.noise)
    moving = np.hypot(world.velocity[:, 0], world.velocity[:, 1]) > 1e-3
    assert moving.mean() > 0.5
    np.testing.assert_allclose(head.velocity[moving, 1], 0.0, atol=1e-12)
    assert np.all(head.velocity[moving, 0] > 0)
    c, s = heading(world.velocity)
    np.testing.assert_allclose(from_heading(head.velocity, c, s), world.velocity, atol=1e-12)
    np.testing.assert_allclose(
        from_heading(head.target - head.origin[:, None], c, s), world.target - world.origin[:, None], atol=1e-9
    )
    for lo in (0, 3, 6):
        np.testing.assert_allclose(from_heading(head.x[..., lo : lo + 3], c, s), world.x[..., lo : lo + 3], atol=1e-4)
    np.testing.assert_array_equal(head.x[..., 9:], world.x[..., 9:])  # the levels do not turn
    with pytest.raises(ValueError, match="frame must be one of"):
        build_windows(sim, tr[:1], fe, "vel", frame="body")
    with pytest.raises(ValueError, match="frame must be one of"):
        ModelConfig(frame="body")


# ---------------------------------------------------------------- distillation
def _pushed_teacher(windows, push):
    """A tiny model whose forecast is cv plus a residual velocity of ``push`` m/s along x at every step:
    its output layer's weights zero, its bias ``push`` in units of the output scale."""
    ws, vs = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc")
    model = train(cfg, ws, vs, TrainConfig(epochs=1, batch_size=64, seed=0, threads=1), progress=False)
    with torch.no_grad():
        model.net.fc.weight.zero_()
        model.net.fc.bias.copy_(torch.tensor([push / model.output_scale, 0.0, 0.0]))
    return model


def test_teacher_displacements_average_the_teachers(windows):
    ws, _ = windows
    a, b = _pushed_teacher(windows, 1.0), _pushed_teacher(windows, 3.0)
    da, db = predict_windows(a, ws)[0], predict_windows(b, ws)[0]
    mean = teacher_displacements([a, b], ws)
    np.testing.assert_allclose(mean, (da + db) / 2, atol=1e-5)
    # the pushes differ by 2 m/s along x: 0.2 m after the first step of 0.1 s (trapezoidal: 0.1 m), 1.9 m at 1 s
    np.testing.assert_allclose(db[:, -1, 0] - da[:, -1, 0], 1.9, atol=1e-4)
    with pytest.raises(ValueError, match="teachers must hold at least one model; got none"):
        teacher_displacements([], ws)
    with pytest.raises(TypeError, match=r"teachers\[1\] must be a LearnedModel; got str"):
        teacher_displacements([a, "b.npz"], ws)


def test_distillation_pulls_the_student_towards_the_teachers(windows):
    """Trained towards a teacher 4 m/s off along x, a student's forecast moves with the weight: a test
    that fails if the soft targets are ignored (start, data and order are the same otherwise). Validation
    scores the truth, which would keep the least-moved epoch; here it scores the blended targets instead,
    so that the weights kept are the last (the targets' blend is what the test is about)."""
    from dataclasses import replace

    ws, vs = windows
    teacher = _pushed_teacher(windows, 4.0)
    cfg = ModelConfig(hidden_size=16, num_layers=1, features="vel+acc")

    def shift(w):
        goal = vs.origin[:, None] + (1 - w) * (vs.target - vs.origin[:, None]) + w * predict_windows(teacher, vs)[0]
        tc = TrainConfig(epochs=6, batch_size=64, lr=0.05, seed=0, threads=1, distill=w)
        m = train(cfg, ws, replace(vs, target=goal), tc, progress=False, teachers=[teacher] if w else None)
        d = predict_windows(m, ws)[0] - (ws.target - ws.origin[:, None])
        return float(np.mean(d[:, -1, 0]))

    plain, half, most = shift(0.0), shift(0.5), shift(0.9)
    assert abs(plain) < 0.3  # trained on the truth: no shift along x
    # the teacher is 3.8 m ahead at 1 s: the targets half-way, 1.9 m, and 90% of it, 3.4 m
    assert 1.0 < half < 2.8 and 2.2 < most < 4.4 and most > half + 0.7, (plain, half, most)


def test_distillation_variance_learns_errors_against_the_truth():
    target = torch.zeros(4, 10, 3)
    truth = torch.ones(4, 10, 3)
    disp = torch.full((4, 10, 3), 0.5)
    lv = torch.zeros(4, 10, 2)
    loss_truth, rmse = position_loss(disp, lv, target, 1.0, truth)
    loss_target, rmse2 = position_loss(disp, lv, target, 1.0)
    assert float(rmse) == pytest.approx(float(rmse2)) == pytest.approx(np.sqrt(0.75), rel=1e-6)
    # errors against the truth are the same size here (0.5 per axis); move the truth to tell them apart
    truth2 = torch.full((4, 10, 3), 2.5)
    loss2, _ = position_loss(disp, lv, target, 1.0, truth2)
    # nll at zero log-variance: 0.5 * (ex^2 + ey^2) + 0.5 * ez^2 = 0.5 * 3 e^2
    assert float(loss2 - rmse) == pytest.approx(0.5 * 3 * 4.0, rel=1e-6)
    assert float(loss_target - rmse) == pytest.approx(0.5 * 3 * 0.25, rel=1e-6)
    assert float(loss_truth - rmse) == pytest.approx(0.5 * 3 * 0.25, rel=1e-6)


def test_distillation_arguments_are_checked(windows):
    ws, vs = windows
    cfg = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc")
    teacher = _pushed_teacher(windows, 1.0)
    with pytest.raises(ValueError, match=r"distill=0.5 needs teachers; got None"):
        train(cfg, ws, vs, TrainConfig(epochs=1, threads=1, distill=0.5), progress=False)
    with pytest.raises(ValueError, match="teachers were given but distill is 0"):
        train(cfg, ws, vs, TrainConfig(epochs=1, threads=1), progress=False, teachers=[teacher])
    other = ModelConfig(hidden_size=8, num_layers=1, features="vel+acc", frame="heading")
    with pytest.raises(ValueError, match=r"teachers\[0\] reads features 'vel\+acc' in frame 'world'"):
        train(other, ws, vs, TrainConfig(epochs=1, threads=1, distill=0.5), progress=False, teachers=[teacher])
    for bad in (1.0, -0.1, True):
        with pytest.raises(ValueError, match=r"distill must be a weight in \[0, 1\); got"):
            TrainConfig(distill=bad)
