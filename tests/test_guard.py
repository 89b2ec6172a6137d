"""The training envelope's guard (hybridtraj.guard): the sustained acceleration, the widening of the covariance
beyond the envelope, the fused pass against the modular guard, and the loader's option."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import tiny_learned_model
from scipy.stats import chi2

from hybridtraj import Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.blend import BlendedForecaster, MirrorAveragedForecaster
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.guard import (
    ACCELERATION_ENVELOPE,
    ENVELOPE_STEPS,
    SPEED_ENVELOPE,
    EnvelopeGuard,
    envelope_bounds,
    envelope_statistics,
    guard_weight,
    mix_coefficient,
    sustained_acceleration,
    sustained_speed,
)
from hybridtraj.learned import LearnedForecaster, default_model_path
from hybridtraj.learned.checkpoint import load_checkpoint
from hybridtraj.learned.fused import FusedForecaster

pytestmark = pytest.mark.usefixtures("torch_one_thread")

T = 0.1 * np.arange(21) - 2.0  # 2 s at 10 Hz, ending at t = 0
FUT = 0.1 * np.arange(1, 11)


def _circle(g_load: float, radius: float, phase: float, t: np.ndarray = T) -> np.ndarray:
    w = np.sqrt(g_load * 9.81 / radius)
    a = w * t + phase
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(t, 10.0)], axis=-1)


def _circles(B: int, seed: int, noise: float = 0.05, loads=(0.5, 3.5), radii=(1.0, 8.0)):
    """B noisy histories of level circles at loads and radii drawn log-uniform in the ranges, with their truth
    at FUT."""
    rng = np.random.default_rng(seed)
    g = np.exp(rng.uniform(*np.log(loads), B))
    r = np.exp(rng.uniform(*np.log(radii), B))
    ph = rng.uniform(0, 2 * np.pi, B)
    p = np.stack([_circle(g[b], r[b], ph[b]) for b in range(B)]) + rng.normal(0.0, noise, (B, T.size, 3))
    truth = np.stack([_circle(g[b], r[b], ph[b], FUT) for b in range(B)])
    return np.broadcast_to(T, (B, T.size)).copy(), p, np.broadcast_to(FUT, (B, FUT.size)).copy(), truth


LOW, HIGH = ACCELERATION_ENVELOPE


def _fast(B: int, seed: int, noise: float = 0.05, speeds=(15.0, 50.0)):
    """B noisy histories of lines and 1 g level arcs (alternately) at speeds drawn uniform in the range."""
    rng = np.random.default_rng(seed)
    out_p, out_truth = [], []
    for b in range(B):
        v = rng.uniform(*speeds)
        if b % 2:
            r = v**2 / 9.81
            ph = rng.uniform(0, 2 * np.pi)
            traj = [_circle(1.0, r, ph, s) for s in (T, FUT)]
        else:
            u = np.array([np.cos(ph := rng.uniform(0, 2 * np.pi)), np.sin(ph), 0.1])
            traj = [v * s[:, None] * u for s in (T, FUT)]
        out_p.append(traj[0] + rng.normal(0.0, noise, (T.size, 3)))
        out_truth.append(traj[1])
    return (
        np.broadcast_to(T, (B, T.size)).copy(),
        np.stack(out_p),
        np.broadcast_to(FUT, (B, FUT.size)).copy(),
        np.stack(out_truth),
    )


def test_the_sustained_acceleration_of_a_turn_a_line_and_a_jolt():
    fe = KalmanFrontEnd()
    t = np.broadcast_to(T, (1, T.size)).copy()
    for g_load, radius in ((1.0, 5.0), (2.0, 5.0), (3.0, 2.0)):
        s = sustained_acceleration(fe, t, _circle(g_load, radius, 0.3)[None])
        assert s[0] == pytest.approx(g_load * 9.81, rel=0.03)  # the centripetal acceleration
    line = np.stack([12.0 * T, -3.0 * T, np.zeros_like(T)], axis=-1)
    assert sustained_acceleration(fe, t, line[None])[0] < 0.05
    jolt = line.copy()
    jolt[15] += [0.0, 0.4, 0.0]  # one sample 0.4 m off: a brief acceleration, not a sustained one
    smoothed = fe.smooth_at(t, jolt[None], t)[0][0, :, :, 2]
    assert np.linalg.norm(smoothed, axis=-1).max() > HIGH  # the jolt itself reads as more than 2 g
    assert sustained_acceleration(fe, t, jolt[None])[0] < LOW / 2
    assert sustained_speed(fe, t, line[None])[0] == pytest.approx(np.hypot(12.0, 3.0), rel=1e-3)
    assert sustained_speed(fe, t, _circle(2.0, 5.0, 0.3)[None])[0] == pytest.approx(np.sqrt(2 * 9.81 * 5), rel=0.03)
    # a front end without an acceleration state has none
    assert sustained_acceleration(KalmanFrontEnd(model="cv"), t, _circle(3.0, 2.0, 0.3)[None])[0] == 0.0


def test_the_weight_rises_linearly_between_the_bounds():
    s = np.array([0.0, LOW, 0.5 * (LOW + HIGH), HIGH, 1e3])
    np.testing.assert_allclose(guard_weight(s), [0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(guard_weight([3.0], (2.0, 6.0)), [0.25])
    np.testing.assert_allclose(guard_weight([30.0], SPEED_ENVELOPE), [0.5])


def test_the_mixtures_second_moment_about_the_reported_mean():
    """c d d^T of mix_coefficient is the second moment of the two-component mixture about p1 + g_mean d."""
    rng = np.random.default_rng(4)
    d = rng.normal(size=3)
    for g, gm in ((0.3, 0.0), (0.3, 0.3), (1.0, 1.0), (0.7, 0.2), (0.0, 0.0)):
        p = gm * d  # p1 = 0
        second = (1 - g) * np.outer(p, p) + g * np.outer(d - p, d - p)
        np.testing.assert_allclose(mix_coefficient(g, gm) * np.outer(d, d), second, atol=1e-15)


def _modular(model, fe: KalmanFrontEnd, mirror: bool = False):
    blend = BlendedForecaster(LearnedForecaster(model, fe, name="m-net"), KinematicForecaster("cv", fe), anchor=True)
    return MirrorAveragedForecaster(blend, ("y",), name="m") if mirror else blend


def test_the_guard_keeps_the_mean_and_covers_sustained_tight_turns():
    """On 5 m circles at 3 g, beyond the training flights, the shipped network's ellipsoid misses the truth;
    guarded, it holds it, with the same mean; on slow circles the guard changes nothing."""
    fe = KalmanFrontEnd()
    model = load_checkpoint(default_model_path())
    inner = _modular(model, fe)
    guarded = EnvelopeGuard(inner, fe)
    q = chi2.ppf(0.95, 3)
    for loads, changed in (((3.0, 3.0), True), ((0.3, 1.0), False)):
        t, p, fut, truth = _circles(40, 3, loads=loads, radii=(5.0, 5.0))
        a, b = inner.predict(t, p, fut), guarded.predict(t, p, fut)
        np.testing.assert_array_equal(b.positions, a.positions)
        np.testing.assert_array_equal(b.velocities, a.velocities)
        e = truth[:, -1] - b.positions[:, -1]
        inside_a = np.einsum("bi,bij,bi->b", e, np.linalg.inv(a.position_cov[:, -1]), e) <= q
        inside_b = np.einsum("bi,bij,bi->b", e, np.linalg.inv(b.position_cov[:, -1]), e) <= q
        if changed:
            assert inside_a.mean() < 0.2 and inside_b.mean() >= 0.9
            # the mixture's second moment: C - (1 - g) C1 = g (C_ct + d d^T) is positive semi-definite
            g = guard_weight(sustained_acceleration(fe, t, p))[:, None, None, None]
            assert sustained_speed(fe, t, p).max() < SPEED_ENVELOPE[0]  # the mean is the network's
            assert g.min() > 0.5
            assert np.linalg.eigvalsh(b.position_cov - (1 - g) * a.position_cov).min() > -1e-9
            assert np.all(
                np.trace(b.position_cov[:, -1], axis1=-2, axis2=-1)
                > np.trace(a.position_cov[:, -1], axis1=-2, axis2=-1)
            )
        else:
            np.testing.assert_array_equal(b.position_cov, a.position_cov)
            assert inside_b.all()


@pytest.mark.parametrize("mirror", [False, True])
def test_the_fused_guard_equals_the_modular_guard(mirror):
    fe = KalmanFrontEnd()
    t, p, fut, _ = _circles(48, 5, noise=0.03)
    model = tiny_learned_model(t[:12], p[:12], 7, frame="heading")
    tf, pf, ff, _ = _fast(24, 6, noise=0.03, speeds=(15.0, 45.0))
    t, p, fut = np.concatenate([t, tf]), np.concatenate([p, pf]), np.concatenate([fut, ff])
    modular = EnvelopeGuard(_modular(model, fe, mirror), fe)
    fused = FusedForecaster(model, fe, name="m", mirror=mirror, anchor=True, guard=True)
    unguarded = FusedForecaster(model, fe, name="m", mirror=mirror, anchor=True)
    assert "guard=True" in repr(fused) and "guard" not in repr(unguarded)
    g, gm = modular.weights(t, p)
    assert (g == 0).sum() >= 5 and ((g > 0) & (g < 1)).sum() >= 5 and (g == 1).sum() >= 5  # every branch
    assert ((gm > 0) & (gm < 1)).sum() >= 3 and (gm == 1).sum() >= 3  # of the speed's too
    a, b, c = modular.predict(t, p, fut), fused.predict(t, p, fut), unguarded.predict(t, p, fut)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-4)
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=0, atol=5e-4)
    scale = np.abs(a.position_cov).max(axis=(-2, -1), keepdims=True)
    bound = np.broadcast_to(1e-3 * np.sqrt(scale) + 1e-5 * scale, a.position_cov.shape)
    np.testing.assert_array_less(np.abs(b.position_cov - a.position_cov), bound)
    np.testing.assert_array_equal(b.positions[gm == 0], c.positions[gm == 0])  # the mean moves with speed only
    assert np.abs(b.positions - c.positions).max(axis=(1, 2))[gm > 0].min() > 1e-6
    moved = np.abs(b.position_cov - c.position_cov).max(axis=(1, 2, 3)) > 0
    np.testing.assert_array_equal(moved, g > 0)
    custom = FusedForecaster(model, fe, name="m", mirror=mirror, anchor=True, guard=True, acceleration=(2.0, 4.0))
    slow = EnvelopeGuard(_modular(model, fe, mirror), fe, acceleration=(2.0, 4.0))
    low = guard_weight(sustained_acceleration(fe, t, p)) == 0  # the histories the default bounds leave alone
    assert (slow.weights(t, p)[0][low] > 0).sum() >= 5  # where the custom ones act
    d, e = slow.predict(t[low], p[low], fut[low]), custom.predict(t[low], p[low], fut[low])
    np.testing.assert_array_less(np.abs(e.position_cov - d.position_cov), 1e-3 * np.sqrt(np.abs(d.position_cov).max()))
    with pytest.raises(ValidationError, match="speed must be a .low, high. pair with high > low"):
        FusedForecaster(model, fe, guard=True, speed=(30.0, 20.0))
    for i in (0, int(np.argmax(g))):  # one history alone runs the matrix-vector kernel: the same answer
        one = fused.predict(t[i : i + 1], p[i : i + 1], fut[i : i + 1])
        np.testing.assert_allclose(one.position_cov[0], b.position_cov[i], rtol=1e-5, atol=1e-9)


def test_the_loaders_guard_option():
    assert Predictor.load().forecaster.guard  # on by default
    assert Predictor.load(mirror=True).forecaster.guard
    assert not Predictor.load(guard=False).forecaster.guard
    alone = Predictor.load(fallback=None).forecaster
    assert isinstance(alone, LearnedForecaster)  # the network alone: no guard unless asked
    guarded_alone = Predictor.load(fallback=None, guard=True).forecaster
    assert isinstance(guarded_alone, EnvelopeGuard) and isinstance(guarded_alone.forecaster, LearnedForecaster)
    assert all(m.guard for m in Predictor.load(ensemble=True).forecaster.members)
    t, p, fut, _ = _circles(6, 9, loads=(2.5, 3.5), radii=(4.0, 6.0))
    on, off = Predictor.load(), Predictor.load(guard=False)
    for b in range(6):  # a stream's forecast, one history at a time
        f, g = on.predict(t[b], p[b]), off.predict(t[b], p[b])
        np.testing.assert_array_equal(f.positions, g.positions)
        assert np.trace(f.position_cov[-1]) > 2 * np.trace(g.position_cov[-1])
    with pytest.raises(ValidationError, match="guard must be True, False or None; got"):
        Predictor.load(guard="yes")


def test_guard_errors():
    fe = KalmanFrontEnd()
    inner = KinematicForecaster("cv", fe)
    with pytest.raises(TypeError, match="forecaster must follow the Forecaster protocol; got str"):
        EnvelopeGuard("default")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="frontend must be a KalmanFrontEnd or None"):
        EnvelopeGuard(inner, frontend="ca")  # type: ignore[arg-type]
    with pytest.raises(
        ValidationError, match=r"acceleration must be a \(low, high\) pair with high > low; got \(18.0, 12.0\)"
    ):
        EnvelopeGuard(inner, fe, acceleration=(18.0, 12.0))
    with pytest.raises(ValidationError, match=r"speed\[0\] must be a positive finite number; got -1"):
        EnvelopeGuard(inner, fe, speed=(-1, 5))
    with pytest.raises(ValidationError, match="speed must be a .low, high. pair of positive numbers; got"):
        EnvelopeGuard(inner, fe, speed=30.0)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="model='ca'"):
        EnvelopeGuard(inner, KalmanFrontEnd(model="cv"))  # the turn needs the acceleration
    guard = EnvelopeGuard(inner, fe, acceleration=(2.0, 4.0), name="g")
    assert guard.name == "g" and guard.min_samples == inner.min_samples and "acceleration=(2.0, 4.0)" in repr(guard)


def test_a_checkpoint_the_fused_pass_cannot_run_is_guarded_around_its_blend(tmp_path):
    from hybridtraj.learned import save_checkpoint

    t, p, fut, _ = _circles(12, 11, loads=(2.5, 3.5), radii=(3.0, 6.0))
    path = save_checkpoint(tiny_learned_model(t[:8], p[:8], 2, cell="lstm"), tmp_path / "lstm.npz")
    pred = Predictor.load(path, mirror=True)
    fc = pred.forecaster
    assert isinstance(fc, EnvelopeGuard) and isinstance(fc.forecaster, MirrorAveragedForecaster)
    assert fc.name == "learned+mirror" and pred.method == "learned+mirror"
    plain = Predictor.load(path, mirror=True, guard=False).forecaster
    a, b = fc.predict(t, p, fut), plain.predict(t, p, fut)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.all(
        np.trace(a.position_cov[:, -1], axis1=-2, axis2=-1) > np.trace(b.position_cov[:, -1], axis1=-2, axis2=-1)
    )
    for ti, pi in zip(T, p[0], strict=True):  # a stream through the guard
        pred.update(float(ti), pi)
    streamed = pred.forecast()
    np.testing.assert_allclose(streamed.position_cov, a.position_cov[0], rtol=1e-5, atol=1e-9)  # (float32 network)


def test_beyond_the_training_speeds_the_turn_carries_the_forecast():
    """At 40-60 m/s, beyond the training flights' 20 m/s, the guarded default forecasts as ct does, and far
    better than the network alone on lines and 1 g arcs; within the envelope the mean is the network's."""
    t, p, fut, truth = _fast(20, 12, speeds=(40.0, 60.0))
    on, off = Predictor.load().forecaster, Predictor.load(guard=False).forecaster
    ct = KinematicForecaster("ct", KalmanFrontEnd())
    a, b, c = on.predict(t, p, fut), off.predict(t, p, fut), ct.predict(t, p, fut)
    np.testing.assert_allclose(a.positions, c.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.position_cov, c.position_cov, rtol=1e-9, atol=1e-12)

    def rmse(f):
        return np.sqrt(np.sum((f.positions - truth) ** 2, axis=-1).mean(axis=-1)).mean()

    assert rmse(a) < 0.5 * rmse(b)
    t, p, fut, _ = _fast(10, 13, speeds=(5.0, 20.0))
    np.testing.assert_array_equal(on.predict(t, p, fut).positions, off.predict(t, p, fut).positions)


def test_the_envelope_statistics_of_training_windows():
    """Per window the smallest speed and acceleration over its last second, then their upper quantiles."""
    rng = np.random.default_rng(8)
    W = 2000
    x = np.zeros((W, 21, 11))
    speed, acc = rng.uniform(0, 20, W), rng.uniform(0, 10, W)
    x[:, :, 0] = speed[:, None]
    x[:, :, 4] = acc[:, None]
    x[:, -ENVELOPE_STEPS, 0] = 0.5 * speed  # the slowest point of the last second counts
    x[:, 0, 4] = 99.0  # before the last second: does not
    noise = np.where(np.arange(W) % 4 == 0, 0.0, 0.05)
    env = envelope_statistics(x, noise, "vel+acc+levels")
    assert env["windows"] == W and env["noise_free_windows"] == W // 4
    assert env["speed"]["max"] == pytest.approx(0.5 * speed.max(), abs=1e-3)
    assert env["acceleration"]["max"] == pytest.approx(acc.max(), abs=1e-3)
    assert env["acceleration"]["p99.9"] == pytest.approx(np.quantile(acc, 0.999), abs=1e-3)
    assert env["acceleration_noise_free"]["max"] == pytest.approx(acc[::4].max(), abs=1e-3)
    assert "acceleration" not in envelope_statistics(x[..., :3], noise, "vel")
    assert envelope_statistics(x[..., :3], noise, "pos") == {}


def _envelope(acc_p999=None, speed_max=None, speed_noise_free_max=None) -> dict:
    env: dict = {"windows": 100, "noise_free_windows": 25}
    if acc_p999 is not None:
        env["acceleration"] = {"p99.9": acc_p999, "p99.99": 2 * acc_p999, "max": 3 * acc_p999}
    if speed_max is not None:
        env["speed"] = {"p99.9": 0.9 * speed_max, "p99.99": 0.95 * speed_max, "max": speed_max}
    if speed_noise_free_max is not None:
        env["speed_noise_free"] = {"p99.9": 0.9 * speed_noise_free_max, "max": speed_noise_free_max}
    return {"data": {"envelope": env}}


def test_the_bounds_a_models_own_training_windows_give():
    """The rules that gave the package's bounds from the shipped recipe's windows give them back from its
    statistics (99.9th percentile of the sustained acceleration 11.5 m/s^2, fastest noise-free window 19.3
    m/s), and other bounds for other windows; what a record lacks is the package's."""
    assert envelope_bounds(_envelope(11.5, 26.7, 19.3)) == (ACCELERATION_ENVELOPE, SPEED_ENVELOPE)
    assert envelope_bounds(_envelope(22.4, 50.0, 40.0)) == ((23.0, 34.5), (50.0, 75.0))
    assert envelope_bounds(_envelope(3.0, 6.1)) == ((4.0, 6.0), (8.0, 12.0))  # no noise-free window: all of them
    assert envelope_bounds(_envelope(speed_max=10.0)) == (ACCELERATION_ENVELOPE, (12.0, 18.0))  # "vel" features
    assert envelope_bounds(_envelope(speed_max=0.3)) == (ACCELERATION_ENVELOPE, (1.0, 1.5))  # hovering only
    for info in ({}, {"data": {}}, {"data": {"envelope": {}}}, {"data": [1]}, {"data": {"envelope": 3}}, None):
        assert envelope_bounds(info) == (ACCELERATION_ENVELOPE, SPEED_ENVELOPE)
    for env, name in (
        (_envelope(acc_p999="12"), r'\["acceleration"\]\["p99.9"\] must be a positive finite number .*got str'),
        (_envelope(speed_max=-4.0), r'\["speed"\]\["max"\] must be a positive finite number .*got float -4.0'),
        ({"data": {"envelope": {"speed_noise_free": [1, 2]}}}, r'\["speed_noise_free"\]\["max"\] .* got None'),
    ):
        with pytest.raises(ValidationError, match=name):
            envelope_bounds(env)


@pytest.mark.parametrize("fallback", ["cv", None])
def test_a_checkpoint_that_records_its_envelope_is_guarded_by_it(tmp_path, fallback):
    """The shipped models carry no statistics of their windows and keep the package's bounds; a checkpoint
    trained since (its ``info["data"]["envelope"]``) is guarded by its own: with bounds past 3 g the guard
    leaves the network's ellipsoid alone on 2.5-3.5 g circles, which the package's bounds widen."""
    from hybridtraj.learned import CheckpointError, save_checkpoint

    shipped = Predictor.load(fallback=fallback, guard=True).forecaster
    assert (shipped.acceleration, shipped.speed) == (ACCELERATION_ENVELOPE, SPEED_ENVELOPE)
    model = load_checkpoint(default_model_path())
    model.info["data"]["envelope"] = _envelope(39.2, 60.0, 50.0)["data"]["envelope"]
    path = save_checkpoint(model, tmp_path / "turns.npz")
    own = Predictor.load(path, fallback=fallback, guard=True).forecaster
    assert own.acceleration == (40.0, 60.0) and own.speed == (62.0, 93.0)
    assert isinstance(own, FusedForecaster if fallback else EnvelopeGuard)
    t, p, fut, _ = _circles(6, 9, loads=(2.5, 3.5), radii=(4.0, 6.0))
    unguarded = Predictor.load(path, fallback=fallback, guard=False).forecaster.predict(t, p, fut)
    a, b = own.predict(t, p, fut), shipped.predict(t, p, fut)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.position_cov, unguarded.position_cov)
    assert np.all(
        np.trace(b.position_cov[:, -1], axis1=-2, axis2=-1) > 2 * np.trace(a.position_cov[:, -1], axis1=-2, axis2=-1)
    )
    model.info["data"]["envelope"]["acceleration"]["p99.9"] = float("nan")
    bad = save_checkpoint(model, tmp_path / "bad.npz")
    with pytest.raises(
        CheckpointError, match=r'bad.npz: info\["data"\]\["envelope"\]\["acceleration"\]\["p99.9"\] must'
    ):
        Predictor.load(bad, fallback=fallback)
