"""Just after the front end (re)starts, the learned forecasters forecast constant velocity: the network reads
a grid of states from before the gap and a velocity the filter does not know yet, and its variance head knows
nothing of it (each test fails on the code before the fallback)."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import tiny_learned_model

from hybridtraj import Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned import LearnedForecaster
from hybridtraj.learned.forecaster import MIN_SPAN, settled_span

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _truth(t: np.ndarray) -> np.ndarray:
    return np.column_stack([18 * np.cos(0.3 * t), 18 * np.sin(0.3 * t), 10 + 0.2 * np.sin(t)])


def _gappy_stream(duration: float, rate: float = 10.0, seed: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A circle sampled at ``rate`` with a 1.5 s dropout every 6 s (longer than the front end's max_gap),
    3 cm of noise; returns times, positions and the seconds since the last gap (inf before the first)."""
    ts, t = [], 0.0
    while t < duration:
        ts.append(t)
        t += 1.0 / rate
        if len(ts) % int(6 * rate) == 0:
            t += 1.5
    times = np.array(ts)
    since = np.full(times.shape, np.inf)
    for g in np.flatnonzero(np.diff(times) > 1.0) + 1:
        after = times >= times[g]
        since[after] = times[after] - times[g]
    pos = _truth(times) + np.random.default_rng(seed).normal(0, 0.03, (len(times), 3))
    return times, pos, since


def test_settled_span_counts_from_the_last_restart():
    t = np.array([[0.0, 0.1, 0.2, 1.5, 1.6, 1.7], [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], [0.0, 2.0, 4.0, 4.1, 4.2, 6.0]])
    np.testing.assert_allclose(settled_span(t, 1.0), [0.2, 0.5, 0.0])
    np.testing.assert_allclose(settled_span(t, 3.0), [1.7, 0.5, 6.0])


def test_the_shipped_model_forecasts_constant_velocity_just_after_a_gap():
    times, pos, since = _gappy_stream(30.0)
    default, cv, mirror = Predictor("default"), Predictor("cv"), Predictor("default+mirror")
    checked = {"fallback": 0, "network": 0}
    for i in range(len(times)):
        for pr in (default, cv, mirror):
            pr.update(times[i], pos[i])
        if i < 30 or since[i] > 1.0:
            continue
        f, g, m = default.forecast(), cv.forecast(), mirror.forecast()
        if since[i] < MIN_SPAN - 1e-9:  # the network abstains: cv's forecast, mean and covariance
            checked["fallback"] += 1
            for h in (f, m):
                np.testing.assert_allclose(h.positions, g.positions, rtol=0, atol=1e-9)
                np.testing.assert_allclose(h.position_cov, g.position_cov, rtol=1e-9, atol=1e-12)
        else:
            checked["network"] += 1
            assert np.abs(f.positions - g.positions).max() > 1e-3
    assert checked["fallback"] >= 10 and checked["network"] >= 5


def test_the_ellipsoid_holds_the_truth_after_gaps():
    """Without the fallback, the default's 95% ellipsoid at 1 s misses the truth at 18-38% of the first
    samples after a gap (the default before 2026-12-15: 94-97%; cv 0%): benchmarks/restart_fallback.py."""
    times, pos, since = _gappy_stream(80.0)
    pr = Predictor("default")
    outside = []
    for i in range(len(times)):
        pr.update(times[i], pos[i])
        if i >= 30 and since[i] < 0.35:  # the first four samples after each gap
            f = pr.forecast()
            e = f.positions[-1] - _truth(f.times[-1:])[0]
            outside.append(e @ np.linalg.solve(f.position_cov[-1], e) > 7.815)
    assert len(outside) >= 30
    assert np.mean(outside) <= 0.05


@pytest.mark.parametrize("engine", ["numpy", "torch"])
def test_the_modular_forecaster_takes_its_restart_fallback(engine):
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.05, 0.12, (4, 30)), axis=1)
    t[0, 25:] += 2.0  # restarts 5 samples before the end
    t[1, 28:] += 2.0  # 2 samples before
    p = rng.normal(0, 1, (4, 1, 3)) + 3.0 * t[..., None] + rng.normal(0, 0.02, (4, 30, 3))
    t3, p3 = t[2:3, -5:], p[2:3, -5:]  # and a short history (0.2-0.5 s)
    model = tiny_learned_model(t, p, 3)
    fe = KalmanFrontEnd()
    custom = KinematicForecaster("cv", fe, weights=(2.0, 0.5, 1.0, 0.5))
    net = LearnedForecaster(model, fe, engine=engine)
    own = LearnedForecaster(model, fe, engine=engine, restart_fallback=custom)
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    f = net.predict(t, p, fut)
    cv = KinematicForecaster("cv", fe).predict(t - t[:, -1:], p - p[:, -1:], fut - t[:, -1:])
    short = settled_span(t, fe.max_gap) < MIN_SPAN
    assert short.tolist() == [t[0, -1] - t[0, 25] < MIN_SPAN, True, False, False]
    rows = np.flatnonzero(short)
    np.testing.assert_allclose(f.positions[rows], cv.positions[rows] + p[rows, -1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.position_cov[rows], cv.position_cov[rows], rtol=1e-12)
    assert np.abs(f.positions[~short] - (cv.positions[~short] + p[~short, -1:])).max() > 1e-3
    g = own.predict(t, p, fut)
    np.testing.assert_allclose(g.positions, f.positions, rtol=0, atol=1e-9)  # the same means (weights: variances)
    assert not np.allclose(g.position_cov[rows], f.position_cov[rows])
    np.testing.assert_allclose(g.position_cov[~short], f.position_cov[~short])
    fs = net.predict(t3, p3, t3[:, -1:] + 0.1 * np.arange(1, 11))
    cs = KinematicForecaster("cv", fe).predict(t3, p3, t3[:, -1:] + 0.1 * np.arange(1, 11))
    np.testing.assert_allclose(fs.positions, cs.positions, rtol=0, atol=1e-9)
    with pytest.raises(TypeError, match="restart_fallback must be a KinematicForecaster or None; got str"):
        LearnedForecaster(model, fe, restart_fallback="cv")  # type: ignore[arg-type]


def test_the_span_is_measured_in_the_front_ends_frame():
    """A step of exactly max_gap at absolute times can round the other way than in the last sample's frame,
    where the front end filters; the fallback must follow the front end (the fused pass does)."""
    from hybridtraj.learned import LearnedForecaster, default_model_path
    from hybridtraj.learned.checkpoint import load_checkpoint
    from hybridtraj.learned.fused import FusedForecaster

    t = 0.1 * np.arange(40)[[0, 1, 2, 3, 4, 14, 15]]
    assert np.diff(t)[4] <= 1.0 < np.diff(t - t[-1])[4]  # no restart at absolute times, one relative
    p = np.c_[2.0 * t, np.sin(t), 0 * t][None]
    fut = t[-1] + 0.1 * np.arange(1, 11)[None]
    fe = KalmanFrontEnd()
    model = load_checkpoint(default_model_path())
    net = LearnedForecaster(model, fe)
    f = net.predict(t[None], p, fut)
    g = net.predict(t[None] - t[-1], p, fut - t[-1])
    np.testing.assert_allclose(f.positions, g.positions, atol=1e-9)  # before: 0.86 m apart
    cv = KinematicForecaster("cv", fe).predict(t[None] - t[-1], p - p[:, -1:], fut - t[-1])
    np.testing.assert_allclose(f.positions, cv.positions + p[:, -1:], atol=1e-9)  # cv's: 0.1 s since it
    fused = FusedForecaster(model, fe, anchor=True).predict(t[None], p, fut)
    np.testing.assert_allclose(fused.positions, f.positions, atol=1e-6)


def test_a_history_too_short_for_the_network_is_refused():
    """Under MIN_SPAN every learned forecast would be cv's: a Predictor says so instead of doing it silently."""
    with pytest.raises(ValidationError, match=r"history must cover the 0.6 s that default needs"):
        Predictor("default", history=0.5)
    with pytest.raises(ValidationError, match=r"history must cover the 0.6 s"):
        Predictor(forecaster=Predictor("default+mirror").forecaster, history=0.4)
    assert Predictor("default", history=0.6).history == 0.6


def test_a_jump_within_the_networks_two_seconds_falls_back_to_constant_velocity():
    """A persistent jump (a relocalisation) that the gate had to accept by force: the smoother starts over
    there, and the states before it are the rejected samples' coasting predictions, metres off. The network
    read them: 1 s ahead the default's error was 1.6 times cv's (0.99 against 0.63 m over 400 such histories,
    benchmarks/front_end_jumps.py); it now gives cv's forecast while the jump is within its 2 s."""
    from hybridtraj.learned.features import window_features

    rng = np.random.default_rng(5)
    t = np.arange(21) * 0.1
    ft = t[-1] + 0.1 * np.arange(1, 11)
    default, cv = Predictor("default"), Predictor("cv")
    model = Predictor.load().forecaster.primary.model
    modular = LearnedForecaster(model, KalmanFrontEnd())
    errs, forced = {"default": [], "cv": []}, 0
    for _ in range(30):
        v, a = rng.normal(0, 3, 3), rng.normal(0, 1, 3)
        tt = np.r_[t, ft]
        truth = np.outer(tt, v) + 0.5 * np.outer(tt**2, a) + [0.0, 0.0, 10.0]
        d = rng.normal(size=3)
        d *= rng.uniform(1.5, 5.0) / np.linalg.norm(d)
        p = truth[:21] + rng.normal(0, 0.03, (21, 3))
        p[int(rng.integers(8, 19)) :] += d
        f, g = default.predict(t, p), cv.predict(t, p)
        for name, h in (("default", f), ("cv", g)):
            errs[name].append(np.sqrt(np.mean(np.sum((h.positions - (truth[21:] + d)) ** 2, axis=1))))
        at = window_features(KalmanFrontEnd(), (t - t[-1])[None], (p - p[-1])[None], "vel+acc+levels").forced_at[0]
        if at > -2.0:  # forced within the grid: cv's forecast, mean and covariance, in both paths
            forced += 1
            m = modular.predict(t[None], p[None], ft[None])
            for h in (f, m):
                np.testing.assert_allclose(np.reshape(h.positions, (10, 3)), g.positions, rtol=0, atol=1e-9)
            np.testing.assert_allclose(f.position_cov, g.position_cov, rtol=1e-9, atol=1e-12)
    assert forced >= 20
    assert np.mean(errs["default"]) <= 1.02 * np.mean(errs["cv"])
