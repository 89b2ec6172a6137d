"""The coordinated-turn forecaster (``ct``): its closed form against an integrator, its turn rate, and its
forecasts on circles, lines, hovers and rotated histories."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import per_step_coverage
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from hybridtraj import Predictor
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.baselines.kinematic import DEFAULT_WEIGHTS
from hybridtraj.baselines.turn import MAX_TURN_RATE, MIN_TURN_SPEED, turn_extrapolate, turn_rate
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.exceptions import ValidationError


def _circle(radius: float, speed: float, n: int = 21, dt: float = 0.1, phase: float = 0.3, ahead: int = 10):
    """Times and positions of a level circle (counter-clockwise seen from above), history and future."""
    t = np.arange(n + ahead) * dt
    th = phase + speed / radius * t
    p = np.column_stack([radius * np.cos(th), radius * np.sin(th), np.full_like(t, 3.0)])
    return t[:n], p[:n], t[n:], p[n:]


def test_the_closed_form_matches_an_integrator_of_the_rotating_velocity():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(6, 3)) * 5
    omega = rng.normal(size=(6, 3))
    omega[0] = 0.0  # a straight line
    omega[1] = 1e-7 * omega[1]  # a turn so slow that the series is used
    tau = np.tile(np.linspace(0.1, 1.5, 15), (6, 1))
    disp, vel = turn_extrapolate(v, omega, tau)
    for b in range(6):

        def rhs(_t, y, w=omega[b]):
            return np.concatenate([y[3:], np.cross(w, y[3:])])

        sol = solve_ivp(rhs, (0.0, 1.5), np.concatenate([np.zeros(3), v[b]]), t_eval=tau[b], rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(disp[b], sol.y[:3].T, atol=1e-7)
        np.testing.assert_allclose(vel[b], sol.y[3:].T, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=-1), np.linalg.norm(v, axis=-1)[:, None] * np.ones((1, 15)))


def test_the_series_and_the_closed_form_agree_where_they_meet():
    v = np.array([[3.0, -1.0, 0.5]])
    tau = np.array([[1.0]])
    for th in (0.99e-4, 1.01e-4):  # either side of the switch to the series
        axis = np.array([[0.0, 0.6, 0.8]])
        d, _ = turn_extrapolate(v, axis * th, tau)
        rot = Rotation.from_rotvec(axis[0] * th)
        # the rotation's mean over the second, applied to v: the integral of R(s) v ds
        s = np.linspace(0.0, 1.0, 20001)
        ref = np.trapezoid(Rotation.from_rotvec(np.outer(s, axis[0] * th)).apply(v[0]), s, axis=0)
        np.testing.assert_allclose(d[0, 0], ref, atol=1e-9)
        assert rot.magnitude() == pytest.approx(th)


def test_the_turn_rate_of_a_circle_is_its_speed_over_its_radius_and_is_guarded():
    v = np.array([[5.0, 0.0, 0.0]])
    a = np.array([[0.0, 5.0, 0.0]])  # 5 m/s on a 5 m circle: 1 rad/s about +z
    np.testing.assert_allclose(turn_rate(v, a), [[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(turn_rate(v, a * 10), [[0.0, 0.0, MAX_TURN_RATE]])  # capped
    np.testing.assert_allclose(turn_rate(v * 0.9 * MIN_TURN_SPEED / 5.0, a), 0.0)  # a hover: no turn
    np.testing.assert_allclose(turn_rate(v, np.array([[3.0, 0.0, 0.0]])), 0.0)  # braking is no turn


@pytest.mark.parametrize("g", [0.5, 1.0, 1.5])
def test_ct_follows_a_circle_that_cv_and_ca_leave(g):
    speed = np.sqrt(g * 9.81 * 5.0)
    t, p, ft, fp = _circle(5.0, speed)
    fe = dict(noise_std=1e-3)
    err = {}
    for kind in ("cv", "ca", "ct"):
        f = KinematicForecaster(kind, KalmanFrontEnd(**fe)).predict(t[None], p[None], ft[None])
        err[kind] = float(np.sqrt(np.mean(np.sum((f.positions[0] - fp) ** 2, axis=-1))))
    assert err["ct"] < 0.1, err
    assert err["ct"] < 0.1 * min(err["cv"], err["ca"]), err


def test_ct_is_cv_on_a_straight_line_and_at_a_hover():
    t = np.arange(21) * 0.1
    ft = t[-1] + 0.1 * np.arange(1, 11)
    line = np.column_stack([4.0 * t, -2.0 * t, 1.0 + 0.5 * t])
    rng = np.random.default_rng(3)
    hover = np.array([1.0, 2.0, 3.0]) + rng.normal(scale=0.02, size=(21, 3))
    for p in (line, hover):
        cv = KinematicForecaster("cv").predict(t[None], p[None], ft[None])
        ct = KinematicForecaster("ct").predict(t[None], p[None], ft[None])
        np.testing.assert_allclose(ct.positions, cv.positions, atol=1e-6)


def test_ct_turns_with_a_rotated_history():
    rng = np.random.default_rng(7)
    t, p, ft, _ = _circle(8.0, 9.0)
    p = p + rng.normal(scale=0.05, size=p.shape)
    rot = Rotation.from_euler("zyx", [40.0, 25.0, -60.0], degrees=True)
    fc = KinematicForecaster("ct")
    a = fc.predict(t[None], p[None], ft[None])
    b = fc.predict(t[None], rot.apply(p)[None], ft[None])
    R = rot.as_matrix()
    np.testing.assert_allclose(b.positions[0], a.positions[0] @ R.T, atol=1e-6)
    np.testing.assert_allclose(b.position_cov[0], R @ a.position_cov[0] @ R.T, atol=1e-8)


def test_ct_needs_an_acceleration_and_is_a_built_in_method():
    with pytest.raises(ValidationError, match="kind 'ct' needs a constant-acceleration front end"):
        KinematicForecaster("ct", KalmanFrontEnd(model="cv"))
    with pytest.raises(ValidationError, match="'ct'"):
        KinematicForecaster("turn")
    t, p, ft, fp = _circle(5.0, 7.0)
    f = Predictor("ct").predict(t, p)
    assert f.method == "ct" and f.position_cov.shape == (10, 3, 3)
    assert np.sqrt(np.mean(np.sum((f.positions - fp) ** 2, axis=-1))) < 0.2
    assert np.all(np.linalg.eigvalsh(f.position_cov) > 0)
    assert KinematicForecaster("ct").weights == DEFAULT_WEIGHTS["ct"]


@pytest.mark.shared
def test_the_ellipsoid_holds_at_every_step_on_the_dev_flights(flights_dir):
    """``ct``'s 95% ellipsoid at each of the ten steps, family mean: 85-95% noise-free, 90-98% at 0.05 and 0.2 m
    (measured 87.3-91.4% / 94.5-97.1% / 91.2-94.5%); the weights fitted without truth jitter held 82-85% in the
    first steps and 81-88% at every step at 0.2 m."""
    files = sorted(flights_dir.glob("*.csv"))
    if not files:
        pytest.skip("no recorded flights")
    fc = Predictor("ct").forecaster
    for sigma, lo, hi in ((0.0, 0.85, 0.95), (0.05, 0.90, 0.98), (0.2, 0.90, 0.98)):
        per_step = per_step_coverage(fc, files, sigma)
        assert np.all((per_step >= lo) & (per_step <= hi)), (sigma, np.round(100 * per_step, 1))
