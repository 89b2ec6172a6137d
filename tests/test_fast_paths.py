"""The inference fast paths agree with the reference code they replace: the hand-written scalar filter
and the likelihood-only bank (hybridtraj.estimators), the NumPy network (hybridtraj.learned.numpy_rnn),
the vectorised interpolation of the learned forecaster, and the front-end passes a blend shares."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _helpers import tiny_learned_model

from hybridtraj import Predictor
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.blend import BlendedForecaster
from hybridtraj.estimators import KalmanFrontEnd, KinematicModel, kalman_filter
from hybridtraj.estimators import kalman as kalman_mod
from hybridtraj.estimators.kalman import kalman_loglik
from hybridtraj.estimators.robust import robust_initial_state
from hybridtraj.estimators.sharing import lookup, remember, shared_passes
from hybridtraj.estimators.smoother import rts_smooth
from hybridtraj.learned import LearnedForecaster, LearnedModel, default_model_path
from hybridtraj.learned.checkpoint import load_checkpoint
from hybridtraj.learned.forecaster import _interp_rows
from hybridtraj.learned.numpy_rnn import NumpyGRUNet

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _histories(B: int = 6, N: int = 25, seed: int = 0, outliers: bool = True):
    """B curved noisy histories of N irregular samples, some with an outlier."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 0.12, size=(B, N)), axis=1)
    v = rng.normal(scale=3.0, size=(B, 1, 3))
    a = rng.normal(scale=2.0, size=(B, 1, 3))
    p = rng.normal(scale=30.0, size=(B, 1, 3)) + v * t[..., None] + 0.5 * a * t[..., None] ** 2
    p = p + rng.normal(scale=0.03, size=p.shape)
    if outliers:
        p[::2, N // 2] += 4.0
    return t, p


def _model(seed: int = 0, **kw) -> LearnedModel:
    t, p = _histories(12, seed=seed + 50)
    return tiny_learned_model(t, p, seed, **kw)


# ---------------------------------------------------------------- filter
@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("B", [1, 5, 40])  # one track, a small batch (row by row), a large one (arrays)
@pytest.mark.parametrize("robust_start", [False, True])
def test_loglik_only_equals_full_filter(order, B, robust_start):
    t, p = _histories(B, 30, seed=B + order)
    r = np.full(B, 0.03**2)
    qs = np.geomspace(0.1, 100.0, B)
    init = robust_initial_state(t, p, np.sqrt(r), order) if robust_start else None
    kw = dict(q_scale=qs, gate=21.108, max_gap=1.0, min_outlier=0.5, initial=init)
    full = kalman_filter(t, p, KinematicModel(order, 2.0), r, **kw)
    ll = kalman_loglik(t, p, KinematicModel(order, 2.0), r, **kw)
    np.testing.assert_allclose(ll, full.loglik, rtol=1e-13, atol=0)


def _long_track():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.005, 0.02, 3000))
    t[1500:] += 2.0  # a gap: the filter restarts
    p = np.column_stack([np.sin(t), np.cos(0.5 * t), 0.1 * t**2]) + rng.normal(0, 0.02, (3000, 3))
    p[rng.integers(0, 3000, 30)] += 5.0
    p[2000:] += np.array([3.0, 0.0, 0.0])  # a persistent jump
    return t, p


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("robust_start, robust_restarts", [(False, False), (True, False), (True, True)])
def test_compiled_filter_equals_generic_on_a_long_track(order, robust_start, robust_restarts):
    """Both models run a compiled kernel; the generic code runs on Python floats for one track and on arrays
    for a batch: the same numbers, bit for bit (the log-likelihood of the arrays to a unit in the last place),
    through outliers, a manoeuvre, a jump, a gap (and, with robust restarts, an outlier just after the gap)."""
    t, p = _long_track()
    if robust_restarts:
        k = int(np.argmax(np.diff(t) > 1.0)) + 1  # the first sample after the gap
        p = p.copy()
        p[k, 1] += 6.0
    model = KinematicModel(order, 5.0)
    r = np.array([4e-4])
    init = robust_initial_state(t[None], p[None], np.sqrt(r), order) if robust_start else None
    kw = dict(gate=21.108, max_gap=1.0, min_outlier=0.2, initial=init, robust_restarts=robust_restarts)
    fast = kalman_filter(t[None], p[None], model, r, **kw)
    args = (model, r, None, None, 21.108, 3, 1.0, 0.2, (15.0, 15.0))
    scalar, _ = kalman_mod._run(t[None], p[None], *args, init, True, compiled=False, robust_restarts=robust_restarts)
    init2 = None if init is None else tuple(np.repeat(a, 2, axis=0) for a in init)
    args2 = (model, np.repeat(r, 2), None, None, 21.108, 3, 1.0, 0.2, (15.0, 15.0))
    arrays, _ = kalman_mod._run(
        np.stack([t, t]), np.stack([p, p]), *args2, init2, True, compiled=False, robust_restarts=robust_restarts
    )
    if robust_restarts:
        assert not fast.accepted[0, k] and fast.accepted[0, k + 1 : k + 5].all()
    for f in ("x_filt", "P_filt", "x_pred", "P_pred", "accepted", "reset", "loglik", "forced"):
        np.testing.assert_array_equal(getattr(fast, f)[0], getattr(scalar, f)[0], err_msg=f)
        if f != "loglik":  # (NumPy's log on an array may differ from math.log by a unit in the last place)
            np.testing.assert_array_equal(getattr(fast, f)[0], getattr(arrays, f)[1], err_msg=f)
    np.testing.assert_allclose(fast.loglik[0], arrays.loglik[1], rtol=1e-14, atol=0)
    assert (~fast.accepted).sum() > 10 and fast.reset.sum() == 2


def test_compiled_smoother_equals_recursive_doubling():
    """The compiled RTS recursion and the vectorised recursive doubling solve the same recursions."""
    t, p = _long_track()
    t2, p2 = _histories(7, 40, seed=3)
    for times, pos in ((t[None], p[None]), (t2, p2)):
        B = times.shape[0]
        obs = np.ones(times.shape, dtype=bool)
        obs[:, 5::7] = False  # prediction-only steps, as on a requested grid
        res = kalman_filter(times, pos, KinematicModel(3, 5.0), np.full(B, 4e-4), observed=obs, max_gap=1.0)
        xs, Ps = rts_smooth(res)
        xd, Pd = rts_smooth(res, compiled=False)
        np.testing.assert_allclose(xs, xd, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Ps, Pd, rtol=1e-7, atol=1e-12)
        np.testing.assert_array_equal(Ps, np.swapaxes(Ps, -1, -2))


# ---------------------------------------------------------------- network
@pytest.mark.parametrize("uncertainty", [True, False])
@pytest.mark.parametrize("num_layers", [1, 3])
def test_numpy_network_matches_torch(uncertainty, num_layers):
    model = _model(uncertainty=uncertainty, num_layers=num_layers)
    weights = {k: v.numpy() for k, v in model.net.state_dict().items()}
    net = NumpyGRUNet(weights, 10)
    x = np.random.default_rng(1).normal(size=(300, 21, 11)).astype(np.float32)  # blocks of rows, too
    with torch.no_grad():
        y, lv = model.net(torch.as_tensor(x))
    y2, lv2 = net(x)
    assert y2.dtype == np.float32 and y2.shape == (300, 10, 3)
    np.testing.assert_allclose(y2, y.numpy(), rtol=0, atol=1e-5)
    if uncertainty:
        np.testing.assert_allclose(lv2, lv.numpy(), rtol=0, atol=1e-5)
    else:
        assert lv2 is None


@pytest.mark.parametrize("num_layers", [1, 2])
def test_numpy_network_one_window_and_blocks_agree(num_layers):
    # one history runs the compiled matrix-vector products, more run in blocks of TILE through the BLAS:
    # the same network to float32 rounding, whatever the block a window falls in (full, partial, alone)
    from hybridtraj.learned.numpy_rnn import TILE

    model = _model(uncertainty=True, num_layers=num_layers)
    net = NumpyGRUNet({k: v.numpy() for k, v in model.net.state_dict().items()}, 10)
    x = np.random.default_rng(2).normal(size=(2 * TILE + 3, 21, 11)).astype(np.float32)
    y, lv = net(x)
    alone = [net(x[i : i + 1]) for i in (0, TILE - 1, TILE, 2 * TILE + 2)]
    for (ya, lva), i in zip(alone, (0, TILE - 1, TILE, 2 * TILE + 2), strict=True):
        np.testing.assert_allclose(ya[0], y[i], rtol=0, atol=2e-6)
        np.testing.assert_allclose(lva[0], lv[i], rtol=0, atol=2e-6)
    y2, _ = net(x[TILE - 5 : TILE + 5])  # other blocks around the same windows
    np.testing.assert_allclose(y2, y[TILE - 5 : TILE + 5], rtol=0, atol=2e-6)
    assert np.abs(y).max() > 0.1  # a network that computes something


def test_numpy_network_errors():
    with pytest.raises(ValueError, match="GRU encoder-decoder"):
        NumpyGRUNet({"fc.weight": np.zeros((3, 4))}, 10)
    w = {k: v.numpy() for k, v in _model(bidirectional=True).net.state_dict().items()}
    with pytest.raises(ValueError, match="unidirectional"):
        NumpyGRUNet(w, 10)


def test_interp_rows_is_np_interp():
    rng = np.random.default_rng(3)
    xp = 0.1 * np.arange(11)
    fp = rng.normal(size=(7, 11, 8))
    x = np.sort(rng.uniform(0, 1.0, (7, 12)), axis=1)
    x[:, -1] = 1.0  # the last grid point, exactly
    x[:, 0] = 0.3  # a grid point
    got = _interp_rows(x, xp, fp)
    want = np.stack([np.stack([np.interp(x[b], xp, fp[b, :, c]) for c in range(8)], -1) for b in range(7)])
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("baseline_model", [dict(), dict(uncertainty=False), dict(residual=False)])
def test_numpy_engine_matches_torch_engine(baseline_model):
    model = _model(seed=2, **baseline_model)
    t, p = _histories(9, 30, seed=7)
    fut = t[:, -1:] + np.array([0.05, 0.1, 0.35, 1.0, 1.6])  # between grid points, on them, beyond the end
    a = LearnedForecaster(model, engine="numpy").predict(t, p, fut)
    b = LearnedForecaster(model, engine="torch").predict(t, p, fut)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-5)
    np.testing.assert_allclose(a.velocities, b.velocities, rtol=0, atol=1e-5)
    np.testing.assert_allclose(a.position_cov, b.position_cov, rtol=1e-5, atol=1e-9)


def test_engine_choice_and_errors():
    assert LearnedForecaster(_model())._numpy is not None  # auto: NumPy for a GRU
    assert LearnedForecaster(_model(cell="lstm"))._numpy is None  # auto: torch for an LSTM
    assert LearnedForecaster(_model(), engine="torch")._numpy is None
    with pytest.raises(ValueError, match="engine 'numpy' runs unidirectional GRU"):
        LearnedForecaster(_model(cell="lstm"), engine="numpy")
    with pytest.raises(ValueError, match="engine must be one of"):
        LearnedForecaster(_model(), engine="onnx")


def test_lstm_model_still_forecasts_through_torch():
    model = _model(cell="lstm")
    t, p = _histories(3, 30, seed=8)
    f = LearnedForecaster(model).predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    assert np.isfinite(f.positions).all()


def test_shipped_model_numpy_path_matches_torch_path():
    path = default_model_path()
    if not path.is_file():
        pytest.skip("no shipped model in this installation")
    model = load_checkpoint(str(path))
    t, p = _histories(64, 25, seed=9)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    a = LearnedForecaster(model, engine="numpy").predict(t, p, fut)
    b = LearnedForecaster(model, engine="torch").predict(t, p, fut)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-5)  # metres
    np.testing.assert_allclose(a.position_cov, b.position_cov, rtol=1e-4, atol=1e-10)


# ---------------------------------------------------------------- shared front end
def test_sharing_keys_on_content_and_ends_with_the_block():
    fe, other = KalmanFrontEnd(), KalmanFrontEnd()
    a = np.arange(6.0).reshape(2, 3)
    remember(fe, "noise", (a,), "outside")  # no block: nothing is kept
    with shared_passes():
        assert lookup(fe, "noise", (a,)) is None
        remember(fe, "noise", (a,), "value")
        assert lookup(fe, "noise", (a.copy(),)) == "value"  # equal content, another array
        assert lookup(fe, "noise", (a + 1e-12,)) is None
        assert lookup(other, "noise", (a,)) is None  # another front end
        assert lookup(fe, "density", (a,)) is None
        with shared_passes():  # a nested block joins the outer one
            assert lookup(fe, "noise", (a,)) == "value"
    assert lookup(fe, "noise", (a,)) is None


def test_shared_front_end_gives_the_same_forecasts_once(monkeypatch):
    """The blend of the network and cv behind one front end runs the density bank once per forecast,
    and forecasts as the two separate passes do."""
    model = _model(seed=5)
    fe = KalmanFrontEnd()
    t, p = _histories(8, 30, seed=11)
    t, p = t - t[:, -1:], p - p[:, -1:]  # as the Predictor hands them over
    fut = 0.1 * np.arange(1, 11)[None].repeat(8, 0)
    net, cv = LearnedForecaster(model, fe), KinematicForecaster("cv", fe)
    separate = BlendedForecaster(net, cv, shared_frontend=False).predict(t, p, fut)
    calls = []
    bank = KalmanFrontEnd._bank_density
    monkeypatch.setattr(KalmanFrontEnd, "_bank_density", lambda self, *a: calls.append(1) or bank(self, *a))
    shared = BlendedForecaster(net, cv).predict(t, p, fut)
    assert len(calls) == 1
    np.testing.assert_allclose(shared.positions, separate.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(shared.velocities, separate.velocities, rtol=0, atol=1e-9)
    np.testing.assert_allclose(shared.position_cov, separate.position_cov, rtol=1e-9, atol=1e-12)


def test_filter_last_from_a_shared_smoothing_pass():
    fe = KalmanFrontEnd()
    t, p = _histories(5, 30, seed=12)
    grid = t[:, -1:] - 0.1 * np.arange(20, -1, -1)
    ref = fe.filter_last(t, p)
    with shared_passes():
        std = fe.noise_variance(t, p)
        q = fe.select_density(t, p, std)
        fe.smooth_at(t, p, grid, std, q)
        got = fe.filter_last(t, p)
    np.testing.assert_allclose(got.mean, ref.mean, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(got.cov, ref.cov, rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(got.process_density, ref.process_density)


def test_streaming_equals_predict_on_the_shipped_model():
    if not default_model_path().is_file():
        pytest.skip("no shipped model in this installation")
    pred = Predictor.load()
    t, p = _histories(1, 40, seed=13, outliers=False)
    for k in range(40):
        pred.update(float(t[0, k]), p[0, k])
    f = pred.forecast()
    g = pred.predict(t[0], p[0])
    np.testing.assert_array_equal(f.positions, g.positions)


# ---------------------------------------------------------------- forecast validation
def _slow_checks_pass(t, pos, vel, cov) -> bool:
    from hybridtraj._validation import check_covariance, check_finite, check_times
    from hybridtraj.exceptions import ValidationError

    try:
        check_times("times", t)
        check_finite("positions", pos)
        check_finite("velocities", vel)
        if cov is not None:
            check_covariance("position_cov", cov)
    except ValidationError:
        return False
    return True


def test_compiled_forecast_check_is_an_all_clear_of_the_detailed_checks():
    """forecast_ok is True exactly when the detailed checks pass, on valid forecasts and on each fault
    (placed away from the tolerances); a fault still raises the detailed message."""
    from hybridtraj._checks import forecast_ok
    from hybridtraj.types import Forecast

    rng = np.random.default_rng(11)
    faults = ["none", "nan_pos", "inf_vel", "nan_cov", "repeated_time", "decreasing_time", "asym", "negative"]
    for trial in range(40):
        B, H = int(rng.integers(1, 4)), int(rng.integers(1, 12))
        t = 100.0 + np.cumsum(rng.uniform(0.01, 0.2, (B, H)), axis=1)
        pos, vel = rng.normal(size=(B, H, 3)) * 50, rng.normal(size=(B, H, 3))
        L = rng.normal(size=(B, H, 3, 3))
        cov = L @ np.swapaxes(L, -1, -2) * 10.0 ** rng.uniform(-4, 3)
        fault = faults[trial % len(faults)]
        b, k = int(rng.integers(B)), int(rng.integers(H))
        if fault == "nan_pos":
            pos[b, k, 1] = np.nan
        elif fault == "inf_vel":
            vel[b, k, 2] = np.inf
        elif fault == "nan_cov":
            cov[b, k, 0, 0] = np.nan
        elif fault in ("repeated_time", "decreasing_time") and H > 1:
            k = max(k, 1)
            t[b, k] = t[b, k - 1] if fault == "repeated_time" else t[b, k - 1] - 0.5
        elif fault == "asym":
            cov[b, k, 0, 2] += 1e-3 * np.abs(cov).max() + 1e-3
        elif fault == "negative":
            cov[b, k] = -np.eye(3) * (1.0 + np.abs(cov[b, k]).max())
        flat = (t, pos.reshape(-1, 3), vel.reshape(-1, 3), cov.reshape(-1, 3, 3), True)
        expect = _slow_checks_pass(t, pos, vel, cov)
        assert forecast_ok(*flat) == expect, (fault, B, H)
        if expect:
            Forecast(t, pos, vel, cov, "m")
        else:
            with pytest.raises(ValueError, match="must be"):
                Forecast(t, pos, vel, cov, "m")
