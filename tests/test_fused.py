"""The fused forecaster (hybridtraj.learned.fused) against the modular blend it compiles."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import tiny_learned_model

from hybridtraj import Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.blend import BlendedForecaster
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster, LearnedModel, default_model_path
from hybridtraj.learned.checkpoint import load_checkpoint
from hybridtraj.learned.forecaster import MIN_SPAN, settled_span
from hybridtraj.learned.fused import FusedForecaster, fusable

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _histories(B: int, seed: int):
    """B noisy curved histories with irregular timing, lengths 5..40 samples (some shorter than the 2 s
    the network sees, so grid points fall before the first sample), outliers, and a gap in a few."""
    rng = np.random.default_rng(seed)
    out = []
    for b in range(B):
        N = int(rng.integers(5, 41))
        t = 1e3 * b + np.cumsum(rng.uniform(0.03, 0.15, N))
        if b % 5 == 4 and N > 12:
            t[N // 2 :] += 1.5  # longer than max_gap: the filter restarts
        v, a = rng.normal(0, 4, 3), rng.normal(0, 3, 3)
        tt = t - t[0]
        p = rng.normal(0, 100, 3) + v * tt[:, None] + 0.5 * a * tt[:, None] ** 2
        p = p + rng.normal(0, [0.0, 0.01, 0.05, 0.2][b % 4], p.shape)
        if b % 3 == 0:
            p[int(rng.integers(0, N)), int(rng.integers(0, 3))] += 6.0
        out.append((t, p))
    return out


def _model(seed: int = 0, **kw) -> LearnedModel:
    h = _histories(12, seed + 50)
    t = np.stack([x[0][-5:] for x in h])
    p = np.stack([x[1][-5:] for x in h])
    return tiny_learned_model(t, p, seed, **kw)


def _pair(model: LearnedModel, fe: KalmanFrontEnd, anchor: bool = False) -> tuple[Predictor, Predictor]:
    net = LearnedForecaster(model, fe, name="m-net")
    modular = BlendedForecaster(net, KinematicForecaster("cv", fe), name="m", anchor=anchor)
    return Predictor(forecaster=modular), Predictor(forecaster=FusedForecaster(model, fe, name="m", anchor=anchor))


def _assert_same(a, b, atol: float = 2e-5) -> None:
    """Equal to the float32 rounding of the network (which runs with differently ordered sums)."""
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=atol)  # metres
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=0, atol=5 * atol)
    # the blend's disagreement term w (1 - w) d d^T carries the positions' rounding into the covariance
    scale = np.abs(a.position_cov).max(axis=(-2, -1), keepdims=True)  # (m^2): |d| is about its square root
    bound = np.broadcast_to(20 * atol * np.sqrt(scale) + 1e-6 * scale, a.position_cov.shape)
    np.testing.assert_array_less(np.abs(b.position_cov - a.position_cov), bound)
    np.testing.assert_array_equal(b.times, a.times)


def test_shipped_model_is_fused_and_equals_the_modular_blend():
    pred = Predictor.load()
    assert isinstance(pred.forecaster, FusedForecaster) and pred.method == "default"
    model = load_checkpoint(default_model_path())
    modular, fused = _pair(model, KalmanFrontEnd())
    at_cases = [None, lambda t: t[-1] + np.array([0.05, 0.1, 0.37, 1.0, 1.6, 3.0])]  # between, on, past the grid
    for i, (t, p) in enumerate(_histories(40, 1)):
        at = at_cases[i % 2]
        at = None if at is None else at(t)
        a, b = modular.predict(t, p, at), fused.predict(t, p, at)
        assert np.abs(a.positions - p[-1]).max() > 0.01  # a real forecast, not a vacuous comparison
        _assert_same(a, b)


def test_a_wild_sample_of_a_short_history_is_left_out_of_the_noise_as_in_the_modular_blend():
    """The fused front end's noise estimate leaves one wild sample of a short history out as the modular
    front end does (hybridtraj.estimators.noise), so the two forecasts agree and neither follows it."""
    model = load_checkpoint(default_model_path())
    modular, fused = _pair(model, KalmanFrontEnd(), anchor=True)
    rng = np.random.default_rng(12)
    for n in (6, 9, 12, 16):
        t = 0.1 * np.arange(n) + 100.0
        tt = t - t[0]
        p = np.column_stack([6.0 * tt, 2.0 * np.sin(tt), 1.0 + 0.5 * tt]) + rng.normal(0, 0.02, (n, 3))
        at = t[-1] + 0.1 * np.arange(1, 11)
        ref = modular.predict(np.delete(t, n // 2), np.delete(p, n // 2, axis=0), at)
        w = p.copy()
        w[n // 2] += [0.0, 100.0, 0.0]
        a, b = modular.predict(t, w, at), fused.predict(t, w, at)
        _assert_same(a, b)
        assert np.abs(b.positions - ref.positions).max() < 0.3, n


def test_two_wild_samples_of_a_short_history_are_left_out_of_the_noise_as_in_the_modular_blend():
    """The same for a pair of wild samples in 8-15 samples: the fused front end calls the same kernel."""
    model = load_checkpoint(default_model_path())
    modular, fused = _pair(model, KalmanFrontEnd(), anchor=True)
    rng = np.random.default_rng(13)
    for n in (8, 11, 15):
        t = 0.1 * np.arange(n) + 100.0
        tt = t - t[0]
        p = np.column_stack([6.0 * tt, 2.0 * np.sin(tt), 1.0 + 0.5 * tt]) + rng.normal(0, 0.02, (n, 3))
        at = t[-1] + 0.1 * np.arange(1, 11)
        pair = [n // 3, 2 * n // 3]
        ref = modular.predict(np.delete(t, pair), np.delete(p, pair, axis=0), at)
        w = p.copy()
        w[pair[0]] += [0.0, 100.0, 0.0]
        w[pair[1]] += [-80.0, 0.0, 30.0]
        a, b = modular.predict(t, w, at), fused.predict(t, w, at)
        _assert_same(a, b)
        assert np.abs(b.positions - ref.positions).max() < 0.3, n


def test_samples_on_the_grid_share_its_rows():
    """On the protocol's 0.1 s grid every sample sits on a grid point, and the fused front end runs one
    merged row for the two (_fused_front._COINCIDE): the forecast is the modular blend's (which keeps a row for
    each), and that of the same samples moved off the grid by a few nanoseconds (a row for each again)."""
    model = load_checkpoint(default_model_path())
    modular, fused = _pair(model, KalmanFrontEnd())
    rng = np.random.default_rng(11)
    B = 40
    N = rng.integers(5, 31, B)  # some shorter than the 2 s the network sees: grid points before the first
    for b in range(B):
        t = 17.3 + 0.1 * np.arange(N[b])
        v, a = rng.normal(0, 4, 3), rng.normal(0, 3, 3)
        tt = t - t[0]
        p = v * tt[:, None] + 0.5 * a * tt[:, None] ** 2 + rng.normal(0, [0.0, 0.05, 0.2][b % 3], (N[b], 3))
        if b % 4 == 0:
            p[int(rng.integers(0, N[b])), 0] += 6.0  # an outlier the gate rejects
        grid = fused.predict(t, p)
        assert np.abs(grid.positions - p[-1]).max() > 0.01  # a real forecast
        _assert_same(modular.predict(t, p), grid)
        off = t.copy()
        off[:-1] += 3e-9  # past _COINCIDE: every sample but the last gets a row of its own
        moved = fused.predict(off, p, grid.times)
        np.testing.assert_allclose(moved.positions, grid.positions, rtol=0, atol=1e-5)  # float32 network
        scale = np.abs(grid.position_cov).max()  # the float32 heads' rounding, on the largest entry
        np.testing.assert_allclose(moved.position_cov, grid.position_cov, rtol=0, atol=1e-5 * scale)


@pytest.mark.parametrize(
    "kw",
    [
        {"features": "vel"},
        {"features": "pos", "normalisation": "max"},
        {"features": "vel+acc", "num_layers": 1},
        {"features": "vel+acc+levels", "num_layers": 3, "residual": False},
        {"features": "vel+acc+levels", "normalisation": "max"},
        {"features": "vel+acc+levels", "frame": "heading"},
        {"features": "vel", "frame": "heading", "residual": False},
        {"features": "pos", "frame": "heading", "normalisation": "max"},
    ],
)
def test_fused_equals_modular_for_each_supported_configuration(kw):
    model = _model(3, **kw)
    for fe in (KalmanFrontEnd(), KalmanFrontEnd(gate_probability=None, max_gap=0.5, min_outlier=0.3)):
        modular, fused = _pair(model, fe)
        for t, p in _histories(12, 2):  # random networks with large outputs: 1e-4 m
            _assert_same(modular.predict(t, p), fused.predict(t, p), atol=1e-4)


@pytest.mark.parametrize(
    "kw",
    [
        {"features": "vel+acc+levels", "frame": "heading"},
        {"features": "vel+acc", "num_layers": 1},
        {"features": "pos", "frame": "heading", "normalisation": "max"},
        {"features": "vel", "residual": False},
    ],
)
def test_fused_mirror_equals_the_mirror_average_of_the_fused_blend(kw):
    from hybridtraj.blend import MirrorAveragedForecaster

    model = _model(4, **kw)
    fe = KalmanFrontEnd()
    wrapped = MirrorAveragedForecaster(FusedForecaster(model, fe, name="m"), ("y",), name="m")
    fused = FusedForecaster(model, fe, name="m", mirror=True)
    plain = FusedForecaster(model, fe, name="m")
    hist = _histories(70, 5)  # one by one, and as a threaded batch of equal lengths
    for t, p in hist[:12]:
        fut = t[-1:] + np.array([0.1, 0.5, 1.0, 1.7])
        a, b = wrapped.predict(t[None], p[None], fut[None]), fused.predict(t[None], p[None], fut[None])
        _assert_same(a, b, atol=1e-4)
        change = np.abs(b.positions - plain.predict(t[None], p[None], fut[None]).positions).max()
        if settled_span(t[None], fe.max_gap)[0] >= MIN_SPAN:
            assert change > 1e-6
        else:  # too short since the last restart for the network: constant velocity, which the mirror keeps
            assert change < 1e-9
    t = np.stack([np.cumsum(np.full(21, 0.1)) + 10.0 * b for b in range(70)])
    p = np.stack(
        [x[1][:5].mean(0) + np.cumsum(np.random.default_rng(b).normal(0, 0.3, (21, 3)), 0) for b, x in enumerate(hist)]
    )
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    _assert_same(wrapped.predict(t, p, fut), fused.predict(t, p, fut), atol=1e-4)


@pytest.mark.parametrize("mirror", [False, True])
def test_fused_anchored_equals_the_modular_anchored_blend(mirror):
    from hybridtraj.blend import MirrorAveragedForecaster

    model = _model(6, features="vel+acc+levels", frame="heading")
    fe = KalmanFrontEnd()
    modular = BlendedForecaster(
        LearnedForecaster(model, fe, name="m-net"), KinematicForecaster("cv", fe), name="m", anchor=True
    )
    if mirror:
        modular = MirrorAveragedForecaster(modular, ("y",), name="m")
    fused = FusedForecaster(model, fe, name="m", mirror=mirror, anchor=True)
    net = LearnedForecaster(model, fe, name="n")
    blended = FusedForecaster(model, fe, name="m", mirror=mirror)
    assert "anchor=True" in repr(fused)
    for t, p in _histories(12, 7):
        a, b = Predictor(forecaster=modular).predict(t, p), Predictor(forecaster=fused).predict(t, p)
        _assert_same(a, b, atol=1e-4)
        if not mirror:  # the network's own mean, not the blend's
            np.testing.assert_allclose(b.positions, Predictor(forecaster=net).predict(t, p).positions, atol=1e-4)
            change = np.abs(b.positions - Predictor(forecaster=blended).predict(t, p).positions).max()
            # (too short since the last restart for the network: constant velocity, anchored or not)
            assert change > 1e-6 if settled_span(t[None], fe.max_gap)[0] >= MIN_SPAN else change < 1e-9


def test_anchor_option_of_the_shipped_model():
    pred = Predictor.load()  # anchored by default
    assert isinstance(pred.forecaster, FusedForecaster) and pred.forecaster.anchor
    assert Predictor.load(anchor=True).forecaster.anchor and not Predictor.load(anchor=False).forecaster.anchor
    assert Predictor.load(mirror=True).forecaster.anchor
    alone = Predictor.load(fallback=None)
    modular = _pair(load_checkpoint(default_model_path()), KalmanFrontEnd(), anchor=True)[0]
    for t, p in _histories(6, 8):
        f, g = pred.predict(t, p), alone.predict(t, p)
        _assert_same(modular.predict(t, p), f)
        np.testing.assert_allclose(f.positions, g.positions, rtol=0, atol=2e-5)  # the network's mean
        # the moment about the network's mean covers at least the network's own uncertainty share
        assert np.all(np.trace(f.position_cov, axis1=-2, axis2=-1) > 0)
    ens = Predictor.load(ensemble=True, anchor=True)
    assert all(m.anchor for m in ens.forecaster.members)
    with pytest.raises(ValidationError, match="anchor=True .* needs fallback='cv'"):
        Predictor.load(anchor=True, fallback=None)
    with pytest.raises(ValidationError, match="anchor must be True, False or None; got"):
        Predictor.load(anchor="yes")


def test_mirror_option_of_the_shipped_model():
    pred = Predictor.load(mirror=True)
    assert isinstance(pred.forecaster, FusedForecaster) and pred.forecaster.mirror and pred.method == "default+mirror"
    assert "mirror=True" in repr(pred.forecaster)
    model = load_checkpoint(default_model_path())
    from hybridtraj.blend import MirrorAveragedForecaster

    modular = _pair(model, KalmanFrontEnd(), anchor=True)[0].forecaster  # the shipped default is anchored
    wrapped = Predictor(forecaster=MirrorAveragedForecaster(modular))
    for t, p in _histories(10, 6):
        _assert_same(wrapped.predict(t, p), pred.predict(t, p))


def test_fused_batch_threads_and_stream_agree():
    model = load_checkpoint(default_model_path())
    modular, fused = _pair(model, KalmanFrontEnd())
    rng = np.random.default_rng(7)
    B = 150  # past the parallel threshold
    t = np.cumsum(rng.uniform(0.05, 0.12, (B, 21)), axis=1)
    p = np.cumsum(rng.normal(0, 0.3, (B, 21, 3)), axis=1)
    a, b = modular.predict_batch(t, p), fused.predict_batch(t, p)
    _assert_same(a, b)
    one = fused.predict(t[3], p[3])
    # a row of a threaded batch is the history alone, to the float32 rounding of the network (a batch runs its
    # windows in lockstep through the BLAS, one history alone through the compiled matrix-vector products)
    np.testing.assert_allclose(one.positions, b[3].positions, rtol=0, atol=1e-5)
    fused.reset()
    for k in range(21):
        fused.update(float(t[5, k]), p[5, k])
    streamed = fused.forecast()
    np.testing.assert_array_equal(streamed.position_cov, fused.predict(t[5], p[5]).position_cov)  # = alone
    np.testing.assert_allclose(streamed.position_cov, b[5].position_cov, rtol=1e-5, atol=1e-12)


def test_what_is_not_fused():
    model = _model(0)
    assert fusable(model, KalmanFrontEnd())
    assert not fusable(model, KalmanFrontEnd(noise_std=0.05))
    assert not fusable(model, KalmanFrontEnd(model="cv"))
    assert not fusable(model, KalmanFrontEnd(process_density=10.0))
    lstm = _model(0, cell="lstm")
    assert not fusable(lstm, KalmanFrontEnd())
    bank = _model(0, features="bank", frame="heading")  # three smoothers: the kernel runs one
    assert not fusable(bank, KalmanFrontEnd())
    assert not fusable(_model(0, features="raw"), KalmanFrontEnd())  # the samples' residuals: modular
    assert not fusable(_model(0, offset=True), KalmanFrontEnd())  # the start-offset head: torch
    with pytest.raises(ValueError, match="FusedForecaster computes a unidirectional GRU"):
        FusedForecaster(lstm)
    with pytest.raises(TypeError, match="model must be a LearnedModel"):
        FusedForecaster(object())  # type: ignore[arg-type]


def test_threads_may_forecast_batches_at_once():
    """Batches forecast from several Python threads at once (each splitting its own batch over the cores)
    all get their own, correct forecasts."""
    import threading

    pred = Predictor.load()
    rng = np.random.default_rng(9)
    t = np.cumsum(rng.uniform(0.05, 0.12, (100, 21)), axis=1)  # past both parallel thresholds
    p = np.cumsum(rng.normal(0, 0.3, (100, 21, 3)), axis=1)
    expect = pred.predict_batch(t, p).positions
    out: list = [None] * 4
    errors: list = []

    def work(i: int) -> None:
        try:
            out[i] = pred.predict_batch(t + 10.0 * i, p).positions
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors
    for i in range(4):
        np.testing.assert_allclose(out[i], expect, rtol=0, atol=1e-9)


def test_a_forked_child_forecasts_after_the_parent_ran_batches():
    """No thread pool outlives a call, so a process forked after batch forecasts forecasts too."""
    import multiprocessing as mp

    pred = Predictor.load()
    rng = np.random.default_rng(10)
    t = np.cumsum(rng.uniform(0.05, 0.12, (100, 21)), axis=1)
    p = np.cumsum(rng.normal(0, 0.3, (100, 21, 3)), axis=1)
    expect = pred.predict_batch(t, p).positions
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    child = ctx.Process(target=lambda: q.put(pred.predict_batch(t, p).positions))
    child.start()
    got = q.get(timeout=120)
    child.join(timeout=60)
    assert child.exitcode == 0
    np.testing.assert_array_equal(got, expect)


def test_direct_calls_are_checked_before_the_kernel_reads_them():
    fused = FusedForecaster(load_checkpoint(default_model_path()))
    t = np.cumsum(np.full((2, 4), 0.1), axis=1)
    p = np.zeros((2, 4, 3))
    with pytest.raises(ValueError, match="at least 5 samples"):
        fused.predict(t, p, t[:, -1:] + 0.1)
    t6, p6 = np.cumsum(np.full((2, 6), 0.1), axis=1), np.zeros((2, 6, 3))
    with pytest.raises(ValueError, match="must agree"):
        fused.predict(t6, p6, np.ones((3, 10)))
    with pytest.raises(ValueError, match="must agree"):
        fused.predict(t6, p6[:1], np.ones((2, 10)))


def test_batch_rows_are_integers_and_a_wrong_answer_is_refused():
    from hybridtraj.types import Forecast

    pred = Predictor("cv")
    t = np.cumsum(np.full((3, 10), 0.1), axis=1)
    f = pred.predict_batch(t, np.zeros((3, 10, 3)))
    assert f[1].times.shape == (10,)
    for bad in (slice(0, 2), (0, 1), 1.0, True):
        with pytest.raises(TypeError, match="indexed by an integer"):
            f[bad]  # type: ignore[index]

    class Short:
        name, min_samples = "short", 2

        def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
            B = times.shape[0]
            return Forecast(future_times[:, :5], np.zeros((B, 5, 3)), np.zeros((B, 5, 3)), None, "short")

    with pytest.raises(
        ValueError,
        match=r"forecaster 'short' answered at other times than it was asked: asked for "
        r"\(1, 10\) times .* got \(1, 5\)",
    ):
        Predictor(forecaster=Short()).predict(t[0], np.zeros((10, 3)))


def _yawed(p: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return p @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


@pytest.mark.parametrize("features", ["vel+acc+levels", "vel"])
def test_a_heading_frame_model_turns_with_the_flight(features):
    """Yawing a history about the vertical through its last sample yaws the forecast with it: exactly (to
    float32 rounding) for a heading-frame model, in both paths; a world-frame model does not (the test can
    fail)."""
    heading_model = _model(4, features=features, frame="heading")
    world_model = _model(4, features=features)
    fe = KalmanFrontEnd()
    worst_world = 0.0
    for t, p in _histories(10, 5):
        for angle in (0.7, -2.4):
            q = p[-1] + _yawed(p - p[-1], angle)
            for model, path in ((heading_model, 0), (heading_model, 1), (world_model, 0)):
                pred = _pair(model, fe)[path]
                a, b = pred.predict(t, p), pred.predict(t, q)
                turned = p[-1] + _yawed(a.positions - p[-1], angle)
                if model is world_model:
                    worst_world = max(worst_world, float(np.abs(turned - b.positions).max()))
                    continue
                np.testing.assert_allclose(b.positions, turned, rtol=0, atol=2e-4)
                np.testing.assert_allclose(b.velocities, _yawed(a.velocities, angle), rtol=0, atol=1e-3)
                # the blend's covariance turns as well: R C R^T
                c, s_ = np.cos(angle), np.sin(angle)
                R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
                scale = np.abs(a.position_cov).max()
                np.testing.assert_allclose(b.position_cov, R @ a.position_cov @ R.T, rtol=0, atol=1e-3 * scale)
    assert worst_world > 1e-2  # the world-frame network sees the yaw


def test_ensemble_of_checkpoints_averages_its_members(tmp_path):
    from hybridtraj.blend import EnsembleForecaster
    from hybridtraj.learned import save_checkpoint

    paths = [str(save_checkpoint(_model(s), tmp_path / f"m{s}.npz")) for s in (0, 1, 2)]
    ens = Predictor.load(paths)
    assert isinstance(ens.forecaster, EnsembleForecaster) and ens.method == "learned-ensemble"
    assert all(isinstance(m, FusedForecaster) for m in ens.forecaster.members)
    singles = [Predictor.load(p) for p in paths]
    spread_seen = 0.0
    for t, p in _histories(12, 4):
        f = ens.predict(t, p)
        parts = [s.predict(t, p) for s in singles]
        mean = np.mean([g.positions for g in parts], axis=0)
        np.testing.assert_allclose(f.positions, mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f.velocities, np.mean([g.velocities for g in parts], axis=0), rtol=0, atol=1e-9)
        dev = [g.positions - mean for g in parts]
        expect = np.mean([g.position_cov for g in parts], axis=0) + np.mean(
            [d[:, :, None] * d[:, None, :] for d in dev], axis=0
        )
        np.testing.assert_allclose(f.position_cov, expect, rtol=1e-9, atol=1e-12)
        spread_seen = max(spread_seen, float(np.abs(dev).max()))
    assert spread_seen > 1e-3  # the members differ: the mixture is not trivially one of them
    # the forecaster called directly (in the frame of the last sample, as the Predictor calls it); a stream
    t, p = _histories(1, 9)[0]
    fut = 0.1 * np.arange(1, 11)[None]
    tr, pr = (t - t[-1])[None], (p - p[-1])[None]
    a = ens.forecaster.predict(tr, pr, fut)
    fs = [m.predict(tr, pr, fut) for m in ens.forecaster.members]
    np.testing.assert_allclose(a.positions, np.mean([g.positions for g in fs], axis=0), rtol=0, atol=1e-12)
    for k in range(t.shape[0]):
        ens.update(float(t[k]), p[k])
    np.testing.assert_allclose(ens.forecast().positions, ens.predict(t, p).positions, rtol=0, atol=1e-9)
    mirrored = Predictor.load(paths[:2], mirror=True)
    assert mirrored.method == "learned-ensemble+mirror" and all(m.mirror for m in mirrored.forecaster.members)
    alone = Predictor.load(paths[:2], fallback=None)  # the networks alone: not fused, the checked path
    assert not any(isinstance(m, FusedForecaster) for m in alone.forecaster.members)
    assert np.all(np.isfinite(alone.predict(t, p).position_cov))


def test_ensemble_load_errors(tmp_path):
    from hybridtraj import ValidationError
    from hybridtraj.learned import save_checkpoint

    path = str(save_checkpoint(_model(0), tmp_path / "m.npz"))
    with pytest.raises(ValidationError, match="at least two paths; got 1"):
        Predictor.load([path])
    with pytest.raises(ValidationError, match="ensemble=True loads the shipped ensemble and takes no path"):
        Predictor.load(path, ensemble=True)
    with pytest.raises(ValidationError, match="ensemble must be True or False; got"):
        Predictor.load(ensemble=1)
    from hybridtraj.exceptions import ModelNotAvailableError

    with pytest.raises(ModelNotAvailableError, match="path must name an existing checkpoint file"):
        Predictor.load([path, str(tmp_path / "missing.npz")])


def test_the_shipped_ensemble():
    from hybridtraj._paths import ensemble_model_paths
    from hybridtraj.blend import EnsembleForecaster

    paths = ensemble_model_paths()
    assert len(paths) >= 2 and paths[0].name == "default.npz"
    assert all(p.name.startswith("ensemble-") for p in paths[1:])
    ens = Predictor.load(ensemble=True)
    assert isinstance(ens.forecaster, EnsembleForecaster) and ens.method == "ensemble"
    assert Predictor("ensemble").method == "ensemble"
    assert len(ens.forecaster.members) == len(paths)
    for p in paths[1:]:  # each member: trained by the project's pipeline, on simulated flights only
        info = load_checkpoint(p).info
        assert info["data"]["source"] == "hybridtraj.synth.simulate_flights" and info["data"]["flights"] >= 5000
    mine = Predictor.load([str(p) for p in paths])
    for t, p in _histories(6, 11):
        a, b = ens.predict(t, p), mine.predict(t, p)
        np.testing.assert_array_equal(a.positions, b.positions)
        assert np.all(np.linalg.eigvalsh(a.position_cov) > 0)
    assert Predictor.load(ensemble=True, mirror=True).method == "ensemble+mirror"


def test_no_shipped_ensemble_is_a_clear_error(monkeypatch):
    import hybridtraj._paths as paths
    from hybridtraj.exceptions import ModelNotAvailableError

    monkeypatch.setattr(paths, "ensemble_model_paths", lambda: [paths.default_model_path()])
    with pytest.raises(ModelNotAvailableError, match="ships no ensemble members beside the default model"):
        Predictor.load(ensemble=True)


@pytest.mark.parametrize("anchor", [False, True])
def test_fused_floors_the_variance_beyond_the_training_noise_as_the_modular_path(anchor, monkeypatch):
    """At 1-3 m of noise (the networks trained on 0.3 m at most) both paths floor each step's variance at the
    front end's state propagated without process noise, and agree; without the floor they agreed too, lower."""
    import hybridtraj.learned.forecaster as lf

    model = load_checkpoint(default_model_path())
    rng = np.random.default_rng(4)
    hist = [(t, p + rng.normal(0, [1.0, 3.0][i % 2], p.shape)) for i, (t, p) in enumerate(_histories(16, 3))]
    modular, fused = _pair(model, KalmanFrontEnd(), anchor=anchor)
    floored = []
    for t, p in hist:
        a, b = modular.predict(t, p), fused.predict(t, p)
        _assert_same(a, b, atol=1e-4)
        floored.append(b.position_cov)
    monkeypatch.setattr(lf, "trained_noise", lambda m: float("inf"))
    modular, fused = _pair(model, KalmanFrontEnd(), anchor=anchor)
    raised = 0
    for (t, p), c in zip(hist, floored, strict=True):
        a, b = modular.predict(t, p), fused.predict(t, p)
        _assert_same(a, b, atol=1e-4)
        assert np.all(np.trace(c, axis1=-2, axis2=-1) >= np.trace(b.position_cov, axis1=-2, axis2=-1) * (1 - 1e-9))
        raised += np.trace(c[0]) > 1.2 * np.trace(b.position_cov[0])  # where the head was the surer
    assert raised >= 4


def test_a_grid_point_at_a_forced_acceptance_reads_the_state_after_it(monkeypatch):
    """A 1 m step in a 10 Hz history: the front end accepts the third sample after it by force, and the
    smoother starts over there, so the states just before and at that sample differ by metres. The fused
    merge gives a grid point within 1e-9 s of a sample the sample's state; smooth_at's sort put it before or
    after the sample as its rounding fell (the modular default 0.75 m from the fused one 1 s ahead, before the
    jump fallback made both cv's)."""
    import hybridtraj.estimators.frontend as frontend_module
    from hybridtraj.estimators._frontend_inputs import snap_to_samples

    t = np.arange(21) * 0.1
    rng = np.random.default_rng(0)
    p = np.column_stack([3 * np.sin(t / 2), t, 1 + 0.3 * t]) + rng.normal(0, 0.03, (21, 3))
    p[14:, 0] += 1.0
    fe = KalmanFrontEnd()
    exact, _, forced_at = fe.smooth_at_forced(t[None], p[None], t[None])
    assert forced_at[0] == t[17]
    early = np.nextafter(t, -np.inf)[None]  # each grid time a rounding before its sample
    np.testing.assert_allclose(fe.smooth_at(t[None], p[None], early)[0], exact, rtol=0, atol=1e-9)
    monkeypatch.setattr(frontend_module, "snap_to_samples", lambda times, g: g)  # as before
    before = fe.smooth_at(t[None], p[None], early)[0]
    assert np.abs(before[0, 17, 0, 0] - exact[0, 17, 0, 0]) > 1.0  # the coasting state, metres off
    snapped = snap_to_samples(t[None], np.array([[0.3 - 1e-12, 0.35, 0.7 + 2e-9, 2.0]]))
    np.testing.assert_array_equal(snapped, [[t[3], 0.35, 0.7 + 2e-9, t[20]]])


def test_a_front_end_setting_changed_after_building_takes_effect():
    """The kernel took the front end's settings as numbers when built: a max_gap changed later was ignored,
    while the Predictor (which reads it from the front end) and the modular path followed it."""
    model = load_checkpoint(default_model_path())
    t = np.r_[np.arange(10) * 0.1, 1.6 + np.arange(12) * 0.1]  # a 0.7 s gap: a restart under max_gap 0.5
    p = np.column_stack([3 * t, np.sin(t), 10 + 0.1 * t]) + np.random.default_rng(1).normal(0, 0.02, (t.size, 3))
    pred = Predictor.load()
    before = pred.predict(t, p)
    pred.forecaster.frontend.max_gap = 0.5
    after = pred.predict(t, p)
    assert pred.max_gap == 0.5 and pred.forecaster._fe[4] == 0.5
    fresh = Predictor.load(max_gap=0.5).predict(t, p)
    np.testing.assert_array_equal(after.positions, fresh.positions)
    assert np.abs(after.positions - before.positions).max() > 1e-3
    modular, _ = _pair(model, KalmanFrontEnd(max_gap=0.5), anchor=True)
    _assert_same(modular.predict(t, p), after, atol=1e-4)
    pred.forecaster.frontend.noise_std = 0.05
    with pytest.raises(ValidationError, match=r"front end of 'default' was changed to one the fused pass does not"):
        pred.predict(t, p)
