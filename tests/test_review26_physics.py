"""Review of hybridtraj.physics (session 26): the simulator's fast rate loops, the manoeuvre variance of long
time constants, the controller with a single vehicle's parameters, the quadrotor forecaster's empty batch."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj.physics import G, QuadrotorParams, design_gains
from hybridtraj.physics.control import control_inputs
from hybridtraj.physics.dynamics import hover_state
from hybridtraj.physics.rollout import manoeuvre_variance
from hybridtraj.physics.simulator import fly


def _sine_reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rp = np.zeros((1, len(t), 3))
    rp[..., 2] = 5.0
    rp[..., 0] = np.sin(t)
    rv = np.zeros_like(rp)
    rv[..., 0] = np.cos(t)
    ra = np.zeros_like(rp)
    ra[..., 0] = -np.sin(t)
    return rp, rv, ra


@pytest.mark.parametrize("tau", [1e-3, 3e-3])
def test_fly_substeps_a_rate_loop_faster_than_its_step(tau):
    """A rate loop of a few ms (the parameters allow 1 ms) was integrated with one RK4 step of 10 ms, beyond
    RK4's stability (about 2.8 tau): the states grew to 1e300 and NaN, without a word. Now the control and
    RK4 step stays within two time constants, as the rollout's does."""
    t = 0.01 * np.arange(101)
    ref = _sine_reference(t)
    prm = QuadrotorParams(rate_time_constant=tau).broadcast(1)
    g = design_gains(prm)
    with np.errstate(all="ignore"):  # the old code overflowed
        fl = fly(t, ref, prm, g)
    assert np.all(np.isfinite(fl.positions)) and np.all(np.isfinite(fl.rates))
    assert np.max(np.abs(fl.positions - ref[0])) < 0.01
    n = int(np.ceil(0.01 / (2 * tau) - 1e-9))
    np.testing.assert_array_equal(fl.positions, fly(t, ref, prm, g, substeps=n).positions)


def test_fly_keeps_one_step_per_sample_for_a_typical_rate_loop():
    """The default vehicles (rate loops of 20-80 ms) still fly at 100 Hz, one step per 0.01 s sample."""
    t = 0.01 * np.arange(51)
    ref = _sine_reference(t)
    prm = QuadrotorParams(rate_time_constant=0.02).broadcast(1)
    g = design_gains(prm)
    np.testing.assert_array_equal(fly(t, ref, prm, g).positions, fly(t, ref, prm, g, substeps=1).positions)


@pytest.mark.parametrize("time_constant", [3.0, 30.0, 3000.0])
def test_manoeuvre_variance_is_accurate_and_positive_for_small_alpha_tau(time_constant):
    """The closed form cancels to (alpha tau)^5 / 10: below alpha tau ~ 1e-3 it gave noise, often negative
    (-1e-3 m^2 a second ahead with a time constant of 3000 s)."""
    tau = np.array([1e-3, 1e-2, 0.1, 1.0, 2.0])
    std = 1.5
    x = tau / time_constant
    q = 2 * std**2 / time_constant
    # the series to x^7: relative error below x^3 ~ 1e-9 here
    approx = q * time_constant**5 / 2 * (x**5 / 10 - x**6 / 18 + 5 * x**7 / 252)
    got = manoeuvre_variance(tau, std, time_constant)
    assert np.all(got > 0)
    small = x < 1e-3
    np.testing.assert_allclose(got[small], approx[small], rtol=1e-9)


def test_manoeuvre_variance_is_unchanged_where_the_closed_form_holds():
    """The default time constant (0.3 s) at the forecast's horizons: the closed form, as it was."""
    tau = np.array([0.1, 0.5, 1.0, 2.0])
    al = 1 / 0.3
    x = al * tau
    closed = (2 * al * 4.0) / (2 * al**5) * (1 - np.exp(-2 * x) + 2 * x + 2 * x**3 / 3 - 2 * x**2 - 4 * x * np.exp(-x))
    np.testing.assert_array_equal(manoeuvre_variance(tau, 2.0, 0.3), closed)
    # and the series meets it at the switch without a step
    edge = 0.1 * 0.3
    lo, hi = manoeuvre_variance(np.array([edge * (1 - 1e-9), edge * (1 + 1e-9)]), 2.0, 0.3)
    np.testing.assert_allclose(lo, hi, rtol=1e-7)
    assert np.shape(manoeuvre_variance(0.5, 1.0, 0.3)) == ()


def test_control_inputs_take_a_single_vehicles_parameters():
    """design_gains(one vehicle) gives gains of shape (1,); control_inputs with those and the same
    parameters stopped on an IndexError (the rate limit was indexed as a batch)."""
    prm = QuadrotorParams()
    g = design_gains(prm)
    x = hover_state(np.zeros((1, 3)))
    z = np.zeros((1, 3))
    u = control_inputs(x, np.ones((1, 3)), z, z, g, prm)
    np.testing.assert_array_equal(u, control_inputs(x, np.ones((1, 3)), z, z, g, prm.broadcast(1)))
    assert u[0, 0] > G and np.all(np.abs(u[0, 1:]) <= prm.max_rate)


def test_quadrotor_forecaster_answers_an_empty_batch():
    """An empty batch stopped in the rollout's horizon (max of an empty array, a ValueError) where the kinematic
    forecasters return an empty forecast."""
    from hybridtraj.physics.forecaster import QuadrotorForecaster

    f = QuadrotorForecaster().predict(np.zeros((0, 21)), np.zeros((0, 21, 3)), np.zeros((0, 5)))
    assert f.positions.shape == (0, 5, 3) and f.velocities.shape == (0, 5, 3)
    assert f.position_cov is not None and f.position_cov.shape == (0, 5, 3, 3)


def test_quadrotor_forecaster_with_a_long_manoeuvre_time_gives_a_covariance():
    """manoeuvre_time=3000 s (nearly constant acceleration) made the forecast's covariance negative definite
    (Forecast refused it: 'an eigenvalue of -2.35') through the manoeuvre variance's cancellation."""
    from hybridtraj.physics.forecaster import QuadrotorForecaster

    t = 0.1 * np.arange(21)
    p = np.column_stack([2 * t, 0 * t, 10 + 0 * t])
    fc = QuadrotorForecaster(manoeuvre_time=3000.0, fit_time=0.3, manoeuvre_std=50.0)
    f = fc.predict(t[None], p[None], t[None, -1:] + np.array([0.001, 0.01, 0.1, 0.5, 1.0]))
    assert f.position_cov is not None and np.linalg.eigvalsh(f.position_cov).min() > 0
