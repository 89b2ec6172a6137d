"""The Kalman front end: smoothing whole tracks, filtering batches of histories, its parameters."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import StateEstimate, Track, ValidationError
from hybridtraj.estimators import KalmanFrontEnd, LastState

V_TRUE = np.array([2.0, -1.0, 0.5])
P0 = np.array([10.0, 20.0, 5.0])


def _line(t: np.ndarray) -> np.ndarray:
    return P0 + t[:, None] * V_TRUE


@pytest.mark.parametrize("model", ["ca", "cv"])
@pytest.mark.parametrize("density", ["auto", 1.0])
@pytest.mark.parametrize("irregular", [False, True])
def test_noise_free_line_velocity_is_exact(model, density, irregular):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.05, 0.15, 100)) if irregular else 0.1 * np.arange(100)
    p = _line(t)
    est = KalmanFrontEnd(model=model, process_density=density).smooth(Track(t, p))
    assert isinstance(est, StateEstimate) and len(est) == 100
    np.testing.assert_array_equal(est.times, t)
    np.testing.assert_allclose(est.position, p, rtol=0, atol=1e-6)
    # the prior (zero velocity, 15 m/s std) is felt only at the very first samples
    np.testing.assert_allclose(est.velocity, np.broadcast_to(V_TRUE, (100, 3)), rtol=0, atol=1e-3)
    np.testing.assert_allclose(est.velocity[5:], np.broadcast_to(V_TRUE, (95, 3)), rtol=0, atol=1e-5)
    np.testing.assert_allclose(est.acceleration[5:], 0.0, atol=1e-4)


def _noisy_line(seed: int, sigma: float = 0.05, duration: float = 20.0, rate: float = 20.0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    return t, _line(t) + rng.normal(0.0, sigma, (t.shape[0], 3))


@pytest.mark.parametrize("model", ["ca", "cv"])
def test_noisy_line_filtered_velocity_converges(model):
    """sigma 5 cm, 20 s at 20 Hz: with a low process density the end velocity is within a few cm/s."""
    fe = KalmanFrontEnd(model=model, process_density=1e-4)
    errs = []
    for seed in range(4):
        t, p = _noisy_line(seed)
        st = fe.filter_last(t[None], p[None])
        errs.append(np.abs(st.mean[0, :, 1] - V_TRUE).max())
        assert st.noise_std[0] == pytest.approx(0.05, rel=0.15)
        assert np.sqrt(st.cov[0, 1, 1]) < 0.02  # the filter knows it has converged
    assert max(errs) < 0.04, errs


@pytest.mark.parametrize("model", ["ca", "cv"])
def test_noisy_line_auto_density_is_consistent(model):
    """With "auto" the end velocity error stays within the filter's own 4-sigma bound."""
    fe = KalmanFrontEnd(model=model)
    for seed in range(4):
        t, p = _noisy_line(seed)
        st = fe.filter_last(t[None], p[None])
        sd = np.sqrt(st.cov[0, 1, 1])
        assert np.all(np.abs(st.mean[0, :, 1] - V_TRUE) < 4.0 * sd)
        assert sd < (0.3 if model == "ca" else 0.15)


@pytest.mark.parametrize("model", ["ca", "cv"])
def test_smoothed_beats_filtered_on_noisy_line(model):
    t, p = _noisy_line(5)
    est = KalmanFrontEnd(model=model, process_density=1e-3).smooth(Track(t, p))
    assert np.sqrt(np.mean((est.position - _line(t)) ** 2)) < 0.02  # well below the 5 cm noise
    assert np.abs(est.velocity[20:-20] - V_TRUE).max() < 0.05


def test_auto_density_grows_with_agility():
    rng = np.random.default_rng(6)
    t = 0.05 * np.arange(41)
    calm = _line(t) + rng.normal(0, 0.02, (41, 3))
    w = 3.0  # a 3 m circle at 3 rad/s: 27 m/s^2
    agile = np.column_stack([3 * np.cos(w * t), 3 * np.sin(w * t), np.zeros_like(t)]) + rng.normal(0, 0.02, (41, 3))
    fe = KalmanFrontEnd()
    st = fe.filter_last(np.stack([t, t]), np.stack([calm, agile]))
    grid_ca = 10.0 ** np.arange(0.0, 5.0) * fe.responsiveness
    assert np.all((st.process_density >= grid_ca[0] * (1 - 1e-12)) & (st.process_density <= grid_ca[-1] * (1 + 1e-12)))
    assert st.process_density[0] == pytest.approx(grid_ca[0])  # a straight line: the bank's lowest density
    assert st.process_density[1] > 30 * st.process_density[0]


def test_filter_last_shapes_and_fixed_parameters():
    rng = np.random.default_rng(7)
    B, N = 4, 30
    t = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    p = rng.normal(0, 1, (B, 1, 3)) + t[..., None] * rng.normal(0, 2, (B, 1, 3)) + rng.normal(0, 0.05, (B, N, 3))
    for model, n in (("ca", 3), ("cv", 2)):
        st = KalmanFrontEnd(model=model, process_density=2.5, noise_std=0.07).filter_last(t, p)
        assert isinstance(st, LastState)
        assert st.mean.shape == (B, 3, n) and st.cov.shape == (B, n, n)
        np.testing.assert_array_equal(st.time, t[:, -1])
        np.testing.assert_array_equal(st.noise_std, np.full(B, 0.07))
        np.testing.assert_array_equal(st.process_density, np.full(B, 2.5))
    st = KalmanFrontEnd(noise_std=0.0).filter_last(t, p)
    np.testing.assert_array_equal(st.noise_std, np.full(B, 1e-6))  # zero noise is clamped, not divided by


def test_filter_last_batch_equals_rows():
    rng = np.random.default_rng(8)
    B, N = 3, 25
    t = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    p = np.sin(t[..., None] * np.array([1.0, 0.5, 0.2])) * 4 + rng.normal(0, 0.05, (B, N, 3))
    fe = KalmanFrontEnd()
    st = fe.filter_last(t, p)
    for b in range(B):
        one = fe.filter_last(t[b : b + 1], p[b : b + 1])
        np.testing.assert_array_equal(one.mean[0], st.mean[b])
        np.testing.assert_array_equal(one.cov[0], st.cov[b])
        np.testing.assert_array_equal(one.process_density[0], st.process_density[b])


@pytest.mark.parametrize("model", ["ca", "cv"])
@pytest.mark.parametrize("density", ["auto", 0.5])
def test_smooth_on_grid(model, density, assert_sym_psd):
    rng = np.random.default_rng(9)
    t = np.cumsum(rng.uniform(0.05, 0.15, 60))
    p = _line(t) + 0.5 * np.sin(t)[:, None] + rng.normal(0, 0.03, (60, 3))
    tr = Track(t, p)
    fe = KalmanFrontEnd(model=model, process_density=density)
    grid = np.linspace(t[0], t[-1], 97)
    est = fe.smooth(tr, times=grid)
    assert len(est) == 97
    np.testing.assert_array_equal(est.times, grid)
    for a in (est.position, est.velocity, est.acceleration, est.covariance):
        assert np.all(np.isfinite(a))
    assert_sym_psd(est.covariance)
    if model == "cv":
        np.testing.assert_array_equal(est.acceleration, 0.0)
        np.testing.assert_array_equal(est.acceleration_cov, 0.0)
    # the grid at the samples' own times gives the samples' smoothed states
    at_samples = fe.smooth(tr, times=t)
    plain = fe.smooth(tr)
    np.testing.assert_allclose(at_samples.position, plain.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(at_samples.velocity, plain.velocity, rtol=0, atol=1e-8)
    np.testing.assert_allclose(at_samples.covariance, plain.covariance, rtol=1e-6, atol=1e-12)


def test_smooth_grid_between_samples_on_a_line():
    t = np.cumsum(np.random.default_rng(10).uniform(0.05, 0.15, 50))
    tr = Track(t, _line(t))
    grid = 0.5 * (t[1:] + t[:-1])  # midpoints
    est = KalmanFrontEnd(process_density=1.0).smooth(tr, times=grid)
    np.testing.assert_allclose(est.position, _line(grid), rtol=0, atol=1e-6)
    np.testing.assert_allclose(est.velocity[5:], np.broadcast_to(V_TRUE, (44, 3)), rtol=0, atol=1e-5)


def test_covariance_layout():
    t = 0.1 * np.arange(30)
    est = KalmanFrontEnd(process_density=1.0, noise_std=0.05).smooth(Track(t, _line(t)))
    c = est.covariance[10]
    for i in range(3):
        for j in range(3):
            block = c[3 * i : 3 * i + 3, 3 * j : 3 * j + 3]
            np.testing.assert_array_equal(block, block[0, 0] * np.eye(3))  # isotropic, axes independent
    assert 0 < est.position_cov[10, 0, 0] < 0.05**2


@pytest.mark.parametrize(
    "grid, match",
    [
        ([-0.1, 1.0], r"times must lie within the track, \[0.0, 2.9"),
        ([1.0, 3.5], r"times must lie within the track"),
        ([1.0, 0.5], "times must be strictly increasing"),
        ([[1.0, 2.0]], r"times must have shape \(N,\)"),
        ([1.0, np.nan], "times must be finite"),
    ],
)
def test_smooth_grid_errors(grid, match):
    t = 0.1 * np.arange(30)
    with pytest.raises(ValidationError, match=match):
        KalmanFrontEnd().smooth(Track(t, _line(t)), times=np.array(grid))


def test_smooth_grid_type_errors():
    t = 0.1 * np.arange(30)
    with pytest.raises(TypeError, match="times must be an array of real numbers; got str"):
        KalmanFrontEnd().smooth(Track(t, _line(t)), times="0.5")


def test_smooth_grid_inside_a_gap():
    t = np.concatenate([np.arange(0.0, 5.0, 0.1), np.arange(8.0, 13.0, 0.1)])
    tr = Track(t, _line(t))
    est = KalmanFrontEnd(noise_std=0.01, process_density=10.0, max_gap=1.0).smooth(tr, times=np.array([6.0, 9.0]))
    # 1.1 s after the last sample before the gap: a prediction (or a wide estimate), not the origin
    assert np.linalg.norm(est.position[0] - _line(np.array([6.0]))[0]) < 5.0


def test_smooth_needs_five_samples_to_estimate_noise():
    t = 0.1 * np.arange(3)
    tr = Track(t, _line(t))
    with pytest.raises(ValidationError, match="estimating the measurement noise needs at least 5 samples; got 3"):
        KalmanFrontEnd().smooth(tr)
    est = KalmanFrontEnd(noise_std=0.01, process_density=1.0).smooth(tr)  # fine when told the noise
    assert np.all(np.isfinite(est.position))


def test_smooth_rejects_non_track():
    with pytest.raises(TypeError, match="track must be a hybridtraj.Track; got ndarray"):
        KalmanFrontEnd().smooth(np.zeros((10, 3)))


def test_repr_and_properties():
    fe = KalmanFrontEnd(model="cv", gate_probability=None)
    assert fe.order == 2 and fe.gate is None
    assert KalmanFrontEnd().order == 3 and KalmanFrontEnd().gate == pytest.approx(21.108)
    assert "model='cv'" in repr(fe) and "gate_probability=None" in repr(fe)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(model="kf"), ValidationError, "model must be one of 'ca', 'cv'; got str 'kf'"),
        (dict(model=None), ValidationError, "model must be one of 'ca', 'cv'; got None"),
        (dict(process_density="fixed"), ValidationError, "process_density must be one of 'auto'; got str 'fixed'"),
        (dict(process_density=0.0), ValidationError, "process_density must be a positive finite number; got 0.0"),
        (dict(process_density=-1), ValidationError, "process_density must be a positive finite number"),
        (dict(process_density=None), TypeError, "process_density must be a real number; got None"),
        (dict(process_density=True), TypeError, "process_density must be a real number; got bool"),
        (dict(responsiveness=0), ValidationError, "responsiveness must be a positive finite number"),
        (dict(noise_std=-0.1), ValidationError, "noise_std must be a non-negative finite number; got -0.1"),
        (dict(noise_std="0.1"), TypeError, "noise_std must be a real number; got str"),
        (dict(noise_floor=0.0), ValidationError, "noise_floor must be a positive finite number"),
        (
            dict(gate_probability=0.95),
            ValidationError,
            r"gate_probability must be None or one of \[0.99, 0.999, 0.9999, 0.99999\]; got float 0.95",
        ),
        (dict(min_outlier=-1.0), ValidationError, "min_outlier must be a non-negative finite number"),
        (dict(max_gap=0.0), ValidationError, "max_gap must be a positive number; got 0.0"),
        (dict(max_gap=np.nan), ValidationError, "max_gap must be a positive number; got nan"),
    ],
)
def test_invalid_parameters(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        KalmanFrontEnd(**kwargs)


def test_gate_disabled_follows_outlier():
    rng = np.random.default_rng(11)
    t = 0.1 * np.arange(40)
    p = _line(t) + rng.normal(0, 0.02, (40, 3))
    p[-1] += np.array([5.0, 0.0, 0.0])  # the last sample is an outlier
    gated = KalmanFrontEnd(process_density=1.0).filter_last(t[None], p[None])
    open_ = KalmanFrontEnd(process_density=1.0, gate_probability=None).filter_last(t[None], p[None])
    assert abs(gated.mean[0, 0, 0] - _line(t)[-1, 0]) < 0.1
    assert abs(open_.mean[0, 0, 0] - _line(t)[-1, 0]) > 2.0


def test_smooth_at_batch_equals_smooth_on_grid():
    rng = np.random.default_rng(12)
    B = 3
    t = np.cumsum(rng.uniform(0.05, 0.15, (B, 30)), axis=1)
    p = 3 * np.sin(t[..., None] * np.array([1.0, 0.5, 0.2])) + rng.normal(0, 0.03, (B, 30, 3))
    g = np.sort(rng.uniform(t[:, :1], t[:, -1:], (B, 7)), axis=1)
    fe = KalmanFrontEnd(noise_std=0.03, process_density=5.0)
    mean, cov = fe.smooth_at(t, p, g)
    assert mean.shape == (B, 7, 3, 3) and cov.shape == (B, 7, 3, 3)
    for b in range(B):
        e = fe.smooth(Track(t[b], p[b]), times=g[b])
        np.testing.assert_allclose(mean[b, :, :, 0], e.position, rtol=0, atol=1e-10)
        np.testing.assert_allclose(mean[b, :, :, 1], e.velocity, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov[b, :, 0, 0], e.position_cov[:, 0, 0], rtol=1e-9, atol=1e-15)


def test_smooth_at_before_first_sample_propagates_back():
    t = 1.0 + 0.1 * np.arange(30)
    fe = KalmanFrontEnd(noise_std=0.001, process_density=1.0)
    mean, _ = fe.smooth_at(t[None], _line(t)[None], np.array([[0.5, 1.5]]))
    np.testing.assert_allclose(mean[0, :, :, 0], _line(np.array([0.5, 1.5])), rtol=0, atol=1e-3)


def test_smooth_at_grid_inside_a_gap():
    t = np.concatenate([np.arange(0.0, 5.0, 0.1), np.arange(8.0, 13.0, 0.1)])
    fe = KalmanFrontEnd(noise_std=0.01, process_density=10.0, max_gap=1.0)
    mean, _ = fe.smooth_at(t[None], _line(t)[None], np.array([[6.0, 9.0]]))
    assert np.linalg.norm(mean[0, 0, :, 0] - _line(np.array([6.0]))[0]) < 5.0


def test_gate_probability_is_checked_by_value_and_when_changed():
    assert KalmanFrontEnd(gate_probability=np.float32(0.9999)).gate == KalmanFrontEnd().gate  # float32 rounding
    for bad in ([0.99], 0.95, True, "0.99"):
        with pytest.raises(ValidationError, match="gate_probability must be None or one of"):
            KalmanFrontEnd(gate_probability=bad)
    fe = KalmanFrontEnd()
    fe.gate_probability = 0.95  # set after construction: named at use (was a bare KeyError)
    with pytest.raises(ValidationError, match="gate_probability"):
        fe.filter_last(np.arange(21)[None] * 0.1, np.zeros((1, 21, 3)))


def test_smooth_takes_a_grid_that_ends_at_the_last_sample_to_rounding():
    """Stamps accumulated by a logger end at 4.899999999999999 s; np.linspace(0, 4.9, 50) names the same
    instants. smooth_at took it, smooth refused it."""
    t = np.cumsum(np.full(50, 0.1)) - 0.1
    assert t[-1] < 4.9
    p = np.column_stack([t, 0 * t, 0 * t]) + np.random.default_rng(0).normal(scale=0.05, size=(50, 3))
    fe = KalmanFrontEnd()
    grid = np.linspace(0.0, 4.9, 50)
    est = fe.smooth(Track(t, p), times=grid)
    np.testing.assert_array_equal(est.times, grid)
    np.testing.assert_allclose(est.position, fe.smooth(Track(t, p)).position, atol=1e-9)
    with pytest.raises(ValidationError, match="times must lie within the track"):
        fe.smooth(Track(t, p), times=grid + 1e-3)


def test_a_pause_in_a_track_leaves_its_density_windows_at_2_s():
    """Two 20 s flights at 100 Hz, 30 minutes apart: the windows came from the mean rate, 5 samples (40 ms),
    and the density fell from 8e3 to 7.7 (velocity NEES 8.3)."""
    rng = np.random.default_rng(0)
    flight = np.arange(0, 20, 0.01)
    t = np.r_[flight, flight + 1820.0]
    tf = np.r_[flight, flight + 20]
    p = np.column_stack([3 * np.cos(4 * tf), 3 * np.sin(4 * tf), 0 * tf]) + rng.normal(scale=0.02, size=(t.size, 3))
    fe = KalmanFrontEnd()
    std = fe.noise_variance(t[None], p[None])
    q_pause = fe._track_density(t, p, std)[0]
    q_none = fe._track_density(np.r_[flight, flight + 20], p, std)[0]
    assert 0.5 < q_pause / q_none < 2.0


def test_positions_that_overflow_the_noise_estimate_are_named():
    t = np.arange(21) * 0.1
    with pytest.raises(ValidationError, match="positions must stay within about 1e150 m"):
        KalmanFrontEnd().noise_variance(t[None], (np.arange(21)[:, None] * np.ones(3) * 1e300)[None])


def test_density_bank_vertex_finds_the_parabola_maximum_and_keeps_off_the_edges():
    """The bank's search in log10 q: the vertex of a concave parabola through the best three, and the inner
    grid point next to an edge where the likelihood still rises there (no vertex inside the bank)."""
    from hybridtraj.estimators.density import BANK_LOG10, parabola_vertex

    grid = BANK_LOG10[3]
    peaks = np.array([0.7, 2.3, 3.9])
    ll = -((grid[None, :] - peaks[:, None]) ** 2)
    np.testing.assert_allclose(parabola_vertex(ll, grid), peaks, atol=1e-12)
    rising = np.vstack([grid * 5.0, -grid * 5.0])  # best at the top / bottom edge, straight lines (no bend)
    np.testing.assert_array_equal(parabola_vertex(rising, grid), [grid[-2], grid[1]])
