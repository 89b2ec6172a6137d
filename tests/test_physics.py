"""The quadrotor model, controller, simulator and moving-horizon fit (hybridtraj.physics)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from hybridtraj import ValidationError
from hybridtraj.physics import G, QuadrotorParams, random_params
from hybridtraj.physics.control import (
    MIN_COLLECTIVE,
    ControllerGains,
    control_inputs,
    design_gains,
    random_gains,
    saturate_thrust,
)
from hybridtraj.physics.dynamics import hover_state, quat_multiply, rk4_step, rotation, state_derivative, tilt_of
from hybridtraj.physics.model import NU, NX, QuadrotorModel
from hybridtraj.physics.rollout import manoeuvre_variance, rollout
from hybridtraj.physics.simulator import fly, initial_states
from hybridtraj.synth import references, simulate_flights

PRM = QuadrotorParams()


def _random_state(rng: np.random.Generator) -> np.ndarray:
    x = np.concatenate([rng.normal(0, 5, 3), rng.normal(0, 3, 3), rng.normal(size=4), rng.normal(0, 1, 3)])
    x[6:10] /= np.linalg.norm(x[6:10])
    return x


# ---------------------------------------------------------------- parameters
def test_params_validate_ranges_and_shapes():
    with pytest.raises(ValidationError, match=r"thrust_to_weight must lie in \[1.05, 10\]; got 0.5"):
        QuadrotorParams(thrust_to_weight=0.5)
    with pytest.raises(ValidationError, match="drag_xy must be finite"):
        QuadrotorParams(drag_xy=float("nan"))
    with pytest.raises(
        ValidationError, match=r"drag_xy must have the batch shape \(2,\) of the other parameters; got \(3,\)"
    ):
        QuadrotorParams(drag_xy=np.full(3, 0.1), mass=np.ones(2))
    with pytest.raises(TypeError, match="max_rate must be an array of real numbers; got None"):
        QuadrotorParams(max_rate=None)  # type: ignore[arg-type]
    b = random_params(np.random.default_rng(0), 5)
    assert b.batch == 5 and QuadrotorParams().batch is None
    assert b.select(2).batch is None and b.select(2).mass == b.mass[2]
    assert QuadrotorParams().broadcast(4).max_tilt.shape == (4,)


# ---------------------------------------------------------------- dynamics
def test_hover_thrust_gives_no_acceleration():
    x = hover_state(np.array([1.0, 2.0, 3.0]))
    xd = state_derivative(x, np.array([G, 0.0, 0.0, 0.0]), PRM)
    np.testing.assert_allclose(xd, 0.0, atol=1e-12)
    # and it stays put over many steps
    for _ in range(500):
        x = rk4_step(x, np.array([G, 0.0, 0.0, 0.0]), 0.01, PRM)
    np.testing.assert_allclose(x[:3], [1.0, 2.0, 3.0], atol=1e-9)


def test_free_fall_falls_at_g():
    prm = QuadrotorParams(drag_xy=0.0, drag_z=0.0)
    x = hover_state(np.zeros(3))
    for _ in range(100):
        x = rk4_step(x, np.zeros(4), 0.01, prm)
    np.testing.assert_allclose(x[2], -0.5 * G * 1.0**2, rtol=1e-9)
    np.testing.assert_allclose(x[5], -G, rtol=1e-9)


def test_drag_brakes_towards_terminal_velocity():
    prm = QuadrotorParams(drag_xy=0.3, drag_z=0.1)
    x = hover_state(np.zeros(3), velocity=np.array([5.0, 0.0, 0.0]))
    xd = state_derivative(x, np.array([G, 0, 0, 0]), prm)
    np.testing.assert_allclose(xd[3:6], [-1.5, 0.0, 0.0], atol=1e-12)


def test_rate_loop_is_first_order():
    x = hover_state(np.zeros(3))
    u = np.array([G, 1.0, 0.0, 0.0])
    t = 0.0
    for _ in range(40):
        x = rk4_step(x, u, 0.001, PRM)
        t += 0.001
    np.testing.assert_allclose(x[10], 1.0 - np.exp(-t / PRM.rate_time_constant), rtol=1e-6)


def test_rotation_and_quaternion_product():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = rotation(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), (5, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotation(quat_multiply(q[:1], q[1:2])), R[:1] @ R[1:2], atol=1e-12)


def test_casadi_matches_numpy_dynamics():
    rng = np.random.default_rng(2)
    m = QuadrotorModel(PRM)
    step = m.step_function(0.02)
    for _ in range(5):
        x = _random_state(rng)
        u = np.concatenate([[rng.uniform(2, 20)], rng.normal(0, 2, 3)])
        np.testing.assert_allclose(np.asarray(m.dynamics(x, u)).ravel(), state_derivative(x, u, PRM), atol=1e-10)
        xn = np.asarray(step(x, u)).ravel()
        xn[6:10] /= np.linalg.norm(xn[6:10])
        np.testing.assert_allclose(xn, rk4_step(x, u, 0.02, PRM), atol=1e-10)


def test_casadi_jacobians_match_finite_differences():
    rng = np.random.default_rng(3)
    m = QuadrotorModel(PRM)
    x = _random_state(rng)
    u = np.array([12.0, 0.5, -0.3, 0.2])
    A, B = m.linearize(x, u)
    assert A.shape == (NX, NX) and B.shape == (NX, NU)
    eps = 1e-6
    f0 = state_derivative(x, u, PRM)
    for j in range(NX):
        dx = np.zeros(NX)
        dx[j] = eps
        fd = (state_derivative(x + dx, u, PRM) - state_derivative(x - dx, u, PRM)) / (2 * eps)
        np.testing.assert_allclose(A[:, j], fd, atol=1e-6)
    for j in range(NU):
        du = np.zeros(NU)
        du[j] = eps
        fd = (state_derivative(x, u + du, PRM) - state_derivative(x, u - du, PRM)) / (2 * eps)
        np.testing.assert_allclose(B[:, j], fd, atol=1e-6)
    assert np.all(np.isfinite(f0))


def test_model_rejects_a_batch():
    with pytest.raises(ValidationError, match="one vehicle"):
        QuadrotorModel(random_params(np.random.default_rng(0), 3))
    with pytest.raises(TypeError, match="params must be a QuadrotorParams"):
        QuadrotorModel({"mass": 1.0})  # type: ignore[arg-type]


# ---------------------------------------------------------------- linearisation and control design
def test_hover_linearisation_is_a_chain_of_integrators_with_drag():
    sys = QuadrotorModel(PRM).hover_system()
    A, B = sys.A, sys.B
    assert A.shape == (12, 12) and B.shape == (12, 4)
    np.testing.assert_allclose(A[3, 7], G)  # pitch tilts the thrust towards +x
    np.testing.assert_allclose(A[4, 6], -G)  # roll towards -y
    np.testing.assert_allclose(A[3, 3], -PRM.drag_xy)
    np.testing.assert_allclose(B[5, 0], 1.0)  # the collective accelerates upwards


def test_closed_loop_at_hover_is_stable():
    """The cascade, linearised at hover by finite differences through the controller, has stable poles."""
    import control

    prm = PRM.broadcast(1)
    gains = design_gains(prm)
    x0 = hover_state(np.zeros((1, 3)))

    def closed(x):
        u = control_inputs(x[None], np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), gains, prm)
        return state_derivative(x[None], u, prm)[0]

    eps = 1e-6
    A = np.zeros((NX, NX))
    for j in range(NX):
        d = np.zeros(NX)
        d[j] = eps
        A[:, j] = (closed(x0[0] + d) - closed(x0[0] - d)) / (2 * eps)
    # drop the quaternion's scalar part (second order at hover)
    keep = [i for i in range(NX) if i != 6]
    poles = control.ss(A[np.ix_(keep, keep)], np.zeros((12, 1)), np.eye(12), np.zeros((12, 1))).poles()
    assert np.all(poles.real < 1e-9), poles


def test_design_gains_give_the_asked_bandwidth_without_drag():
    prm = QuadrotorParams(drag_xy=0.0)
    g = design_gains(prm, bandwidth=2.0, damping=0.9)
    kp_total = g.position[0] * g.velocity[0]
    np.testing.assert_allclose(kp_total, 4.0, rtol=1e-6)  # wn^2
    np.testing.assert_allclose(g.velocity[0], 2 * 0.9 * 2.0, rtol=1e-6)  # 2 zeta wn
    with pytest.raises(ValidationError, match="damping must lie in"):
        design_gains(prm, damping=0.5)
    with pytest.raises(ValidationError, match="damping must lie in"):
        design_gains(prm, damping=float("nan"))
    with pytest.raises(ValidationError, match="bandwidth must be positive"):
        design_gains(prm, bandwidth=-1.0)
    with pytest.raises(ValidationError, match=r"bandwidth must be a number or an array of shape \(1,\)"):
        design_gains(prm, bandwidth=np.ones(3))


@pytest.mark.parametrize("drag", [0.2, 0.4])
def test_design_gains_give_the_asked_damping_with_drag(drag):
    """The controller feeds the drag forward, so the loop it closes is a double integrator: the gains must
    not count on the drag's damping (designed on the drag-damped plant, 0.75 came out 0.686 at 0.2 / s)."""
    prm = QuadrotorParams(drag_xy=drag)
    g = design_gains(prm, bandwidth=1.5, damping=0.75)
    kp, kv = g.position[0] * g.velocity[0], g.velocity[0]
    np.testing.assert_allclose([kp, kv], [1.5**2, 2 * 0.75 * 1.5], rtol=1e-6)
    # flown: a 0.2 m step of the position reference, answered as by the same vehicle without drag (the drag
    # is fed forward), with the overshoot of a loop damped at 0.75 (2.8%) plus the attitude loop's lag
    t = np.arange(801) * 0.005
    step = np.zeros((1, len(t), 3))
    step[0, 1:, 0] = 0.2
    z = np.zeros_like(step)
    x = {}
    for d in (0.0, drag):
        q = QuadrotorParams(drag_xy=d, drag_z=0.0).broadcast(1)
        x[d] = fly(t, (step, z, z), q, design_gains(q, bandwidth=1.5, damping=0.75)).positions[0, :, 0]
    assert np.max(np.abs(x[drag] - x[0.0])) < 0.004  # 2% of the step
    overshoot = x[drag].max() / 0.2 - 1
    assert 0.01 < overshoot < 0.05


def test_saturation_limits_tilt_and_collective():
    prm = QuadrotorParams(thrust_to_weight=2.0, max_tilt=np.deg2rad(30.0)).broadcast(3)
    f = np.array([[100.0, 0.0, G], [0.0, 0.0, 100.0], [0.0, 0.0, -5.0]])
    s = saturate_thrust(f, prm)
    tilt = np.arctan2(np.linalg.norm(s[:, :2], axis=1), s[:, 2])
    assert np.all(tilt <= np.deg2rad(30.0) + 1e-9)
    assert np.all(np.linalg.norm(s, axis=1) <= 2.0 * G + 1e-9)
    assert np.all(s[:, 2] >= MIN_COLLECTIVE - 1e-12)


def test_controller_tracks_a_step_within_its_limits():
    prm = QuadrotorParams(thrust_to_weight=2.0, max_tilt=np.deg2rad(35.0), max_rate=5.0).broadcast(1)
    gains = design_gains(prm, bandwidth=2.0)
    t = np.arange(1001) * 0.01
    rp = np.zeros((1, t.size, 3))
    rp[0, t >= 1.0] = [5.0, -3.0, 2.0]  # a 6.2 m step at t = 1 s
    zero = np.zeros_like(rp)
    res = fly(t, (rp, zero, zero), prm, gains)
    err = np.linalg.norm(res.positions[0] - rp[0], axis=1)
    assert err[t >= 8.0].max() < 0.05  # settled
    assert err[t >= 1.0].max() <= np.linalg.norm([5.0, -3.0, 2.0]) * 1.1  # overshoot under 10%
    assert np.all(tilt_of(res.attitudes[0]) <= np.deg2rad(35.0) + 0.05)  # the attitude lags the limit by little
    assert np.all(np.abs(res.inputs[0, :, 1:]) <= 5.0 + 1e-9)
    assert np.all(res.inputs[0, :, 0] <= 2.0 * G + 1e-9)


def test_simulator_is_vectorised_and_starts_on_the_reference():
    rng = np.random.default_rng(4)
    t = np.arange(301) * 0.01
    ref = references.circles(t, rng, 3)
    prm = random_params(rng, 3)
    gains = random_gains(rng, prm)
    res = fly(t, ref, prm, gains)
    np.testing.assert_allclose(res.positions[:, 0], ref[0][:, 0])
    # starting tilted for the reference's acceleration: no transient beyond a few cm
    assert np.abs(res.positions - ref[0]).max() < 0.3
    one = fly(
        t,
        tuple(r[1:2] for r in ref),
        prm.select(np.array([1])),
        ControllerGains(*(v[1:2] for v in gains.__dict__.values())),
    )
    np.testing.assert_allclose(one.positions[0], res.positions[1], atol=1e-12)
    with pytest.raises(ValidationError, match="t must have shape"):
        fly(t[:-1], ref, prm, gains)


def test_initial_states_give_the_asked_acceleration():
    prm = PRM.broadcast(2)
    a = np.array([[2.0, -1.0, 0.5], [0.0, 0.0, 0.0]])
    v = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    x = initial_states(np.zeros((2, 3)), v, a, prm)
    R = rotation(x[:, 6:10])
    f = R[:, :, 2] * np.linalg.norm(a + [0, 0, G] + 0.2 * v, axis=1)[:, None]
    np.testing.assert_allclose(f - [0, 0, G] - 0.2 * v, a, atol=0.05)  # body-frame drag differs a little


def test_simulate_flights_with_the_quadrotor():
    sim = simulate_flights(5, duration=10.0, rate=100.0, seed=3)
    assert sim.vehicle == "quadrotor" and isinstance(sim.params, QuadrotorParams)
    assert np.all(np.isfinite(sim.positions))
    # kinematics are consistent: velocity is the derivative of position
    dv = np.gradient(sim.positions, sim.times, axis=1)
    assert np.abs(dv[:, 5:-5] - sim.velocities[:, 5:-5]).max() < 0.05
    again = simulate_flights(5, duration=10.0, rate=100.0, seed=3)
    np.testing.assert_array_equal(again.positions, sim.positions)
    ideal = simulate_flights(5, duration=10.0, rate=100.0, seed=3, flown=False)
    assert 0.0 < np.abs(ideal.positions - sim.positions).max() < 20.0
    with pytest.raises(ValidationError, match="vehicle must be one of"):
        simulate_flights(2, vehicle="glider")


# ---------------------------------------------------------------- rollout
def test_rollout_without_acceleration_flies_straight():
    prm = QuadrotorParams(drag_xy=0.2)
    p = np.zeros((2, 3))
    v = np.array([[4.0, -2.0, 0.5], [0.0, 0.0, 0.0]])
    T, P, V = rollout(p, v, np.zeros((2, 3)), prm, duration=1.0, dt=0.05, manoeuvre_time=0.5)
    assert T.shape == (21,) and P.shape == (2, 21, 3)
    np.testing.assert_allclose(P[:, -1], v * 1.0, atol=2e-3)  # the thrust holds the speed against drag


def test_rollout_manoeuvre_relaxes():
    prm = QuadrotorParams()
    a = np.array([[3.0, 0.0, 0.0]])
    T, P, _ = rollout(np.zeros((1, 3)), np.zeros((1, 3)), a, prm, duration=1.0, dt=0.01, manoeuvre_time=0.3)
    ca_ = 0.5 * 3.0 * T**2
    damped = 3.0 * 0.3**2 * (T / 0.3 - 1 + np.exp(-T / 0.3))
    assert np.all(P[0, 1:, 0] < ca_[1:])  # less than constant acceleration
    # the attitude loop lags the command, so the vehicle relaxes a little later than commanded
    assert damped[-1] < P[0, -1, 0] < damped[-1] + 0.5 * (ca_[-1] - damped[-1])


def test_manoeuvre_variance_small_time_limit():
    tau = np.array([1e-2, 2e-2])
    s, T = 2.0, 0.5
    q = 2 * s * s / T
    np.testing.assert_allclose(manoeuvre_variance(tau, s, T), q * tau**5 / 20, rtol=0.05)
    assert manoeuvre_variance(np.array([0.0]), s, T)[0] == pytest.approx(0.0, abs=1e-15)


# ---------------------------------------------------------------- moving-horizon fit
def _mhe_flight(mhe, inputs, x0, sigma, rng):
    """Positions at the knots of the MHE's window from its own model (rate loop ideal) and the inputs."""
    from hybridtraj.physics.model import QuadrotorModel

    h = mhe.window / mhe.intervals
    f = mhe.model.rate_dynamics
    xs = [x0]
    x = x0
    for u in inputs:
        uu = np.array([u[0], u[1], u[2], 0.0])
        x = np.asarray(QuadrotorModel.rk4(f, x, uu, h)).ravel()
        xs.append(x)
    xs = np.array(xs)
    t = 100.0 + h * np.arange(mhe.intervals + 1)
    return t, xs, xs[:, :3] + rng.normal(0.0, sigma, (len(xs), 3))


def test_mhe_recovers_the_state_and_inputs_it_generated():
    from hybridtraj.physics.mhe import MovingHorizonEstimator, bin_measurements

    rng = np.random.default_rng(7)
    mhe = MovingHorizonEstimator(QuadrotorParams(), manoeuvre_std=3.0, manoeuvre_time=1.0)
    x0 = np.zeros(10)
    x0[3:6] = [3.0, -1.0, 0.5]
    x0[6:10] = [np.cos(0.1), np.sin(0.1), 0.0, 0.0]  # 11 degrees of roll
    inputs = np.column_stack([np.full(10, 11.0), np.linspace(0.5, -0.5, 10), np.full(10, 0.3)])
    t, xs, y = _mhe_flight(mhe, inputs, x0, 0.002, rng)
    yb, d, w = bin_measurements(t, y - y[-1], t[-1], mhe.window, mhe.intervals)
    assert np.all(w == 1) and np.allclose(d, 0.0, atol=1e-9)
    z0 = mhe.initial_guess(np.zeros((11, 3)), np.zeros((11, 3)), np.zeros((11, 3)))
    sol, cov = mhe.fit(yb, d, w, 0.002, z0)
    assert sol.success
    np.testing.assert_allclose(sol.states[:, :3], xs[:, :3] - y[-1], atol=0.01)
    np.testing.assert_allclose(sol.states[-1, 3:6], xs[-1, 3:6], atol=0.05)
    np.testing.assert_allclose(sol.inputs[:, 0], inputs[:, 0], atol=0.6)  # collective (m/s^2)
    from hybridtraj.physics.dynamics import rotation

    bz_fit = rotation(sol.states[:, 6:10])[:, :, 2]
    bz_true = rotation(xs[:, 6:10])[:, :, 2]
    err = np.degrees(np.arccos(np.clip(np.sum(bz_fit * bz_true, axis=1), -1, 1)))  # the thrust's direction
    assert err[2:9].max() < 3.0 and err.max() < 5.0  # the prior shrinks a little; the ends are seen from one side
    assert cov.shape == (9, 9) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_mhe_takes_lists_and_the_forecaster_refuses_a_cv_front_end():
    """A list y reached y.shape (AttributeError), as d, w and z0 did not; a cv front end's density (m^2/s^3)
    was read as a jerk density (m^2/s^5), shrinking the forecast's std by 2.6x on a gentle track."""
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.physics import QuadrotorForecaster
    from hybridtraj.physics.mhe import MovingHorizonEstimator, bin_measurements

    rng = np.random.default_rng(8)
    mhe = MovingHorizonEstimator(QuadrotorParams(), manoeuvre_std=3.0, manoeuvre_time=1.0)
    x0 = np.zeros(10)
    x0[6] = 1.0
    t, _, y = _mhe_flight(mhe, np.column_stack([np.full(10, G), np.zeros(10), np.zeros(10)]), x0, 0.01, rng)
    yb, d, w = bin_measurements(t, y - y[-1], t[-1], mhe.window, mhe.intervals)
    z0 = mhe.initial_guess(np.zeros((11, 3)), np.zeros((11, 3)), np.zeros((11, 3)))
    a, _ = mhe.fit(yb, d, w, 0.01, z0)
    b, _ = mhe.fit(yb.tolist(), d.tolist(), w.tolist(), 0.01, z0.tolist())
    np.testing.assert_array_equal(a.states, b.states)
    with pytest.raises(ValidationError, match="y must have shape"):
        mhe.fit(yb[:-1].tolist(), d, w, 0.01, z0)
    with pytest.raises(ValidationError, match=r"frontend must be a constant-acceleration front end.*model='cv'"):
        QuadrotorForecaster(frontend=KalmanFrontEnd("cv"))
    swapped = QuadrotorForecaster()
    swapped.frontend = KalmanFrontEnd("cv")  # after construction: held at the forecast, before any fit
    with pytest.raises(ValidationError, match=r"frontend must be a constant-acceleration front end.*model='cv'"):
        swapped.predict(t[None, -41::2], y[None, -41::2, :3], t[None, -1:] + 0.5)


def test_mhe_respects_the_limits():
    from hybridtraj.physics.mhe import MovingHorizonEstimator, bin_measurements

    prm = QuadrotorParams(max_tilt=np.deg2rad(20.0), thrust_to_weight=1.5, max_rate=2.0)
    mhe = MovingHorizonEstimator(prm)
    # a history far beyond what the vehicle can do: 15 m/s^2 sideways
    t = 0.1 * np.arange(11)
    y = np.column_stack([7.5 * t**2, np.zeros(11), np.zeros(11)])
    yb, d, w = bin_measurements(t, y - y[-1], t[-1], 1.0, 10)
    z0 = mhe.initial_guess(np.zeros((11, 3)), np.zeros((11, 3)), np.zeros((11, 3)))
    sol, _ = mhe.fit(yb, d, w, 0.05, z0)
    assert np.all(tilt_of(sol.states[:, 6:10]) <= np.deg2rad(20.0) + 1e-4)
    assert np.all(sol.inputs[:, 0] <= 1.5 * G + 1e-6) and np.all(np.abs(sol.inputs[:, 1:]) <= 2.0 + 1e-6)


def test_bin_measurements_median_and_offsets():
    from hybridtraj.physics.mhe import bin_measurements

    t = np.array([0.0, 0.04, 0.1, 0.5, 0.52, 0.54, 1.0])
    p = np.zeros((7, 3))
    p[3:6, 0] = [1.0, 50.0, 2.0]  # a wild sample in the middle bin: the median ignores it
    y, d, n = bin_measurements(t, p, 1.0, 1.0, 10)
    assert n.tolist() == [2, 1, 0, 0, 0, 3, 0, 0, 0, 0, 1]
    assert y[5, 0] == 2.0
    np.testing.assert_allclose(d[5], 0.02, atol=1e-12)


def test_quadrotor_forecaster_warm_start_matches_a_cold_fit():
    from hybridtraj.physics.forecaster import QuadrotorForecaster

    sim = simulate_flights(1, duration=8.0, rate=100.0, seed=11, kinds=("circle",))
    tr = sim.track(0, noise_std=0.02, rng=np.random.default_rng(0))
    idx = np.arange(0, 800, 10)
    t, p = tr.times[idx], tr.positions[idx]
    warm = QuadrotorForecaster()
    cold = QuadrotorForecaster()
    for end in range(30, 40):
        h_t, h_p = t[end - 21 : end][None], p[end - 21 : end][None]
        fut = h_t[:, -1:] + 0.1 * np.arange(1, 11)
        fw = warm.predict(h_t, h_p, fut)
        cold.reset()
        fc = cold.predict(h_t, h_p, fut)
        np.testing.assert_allclose(fw.positions, fc.positions, atol=2e-3)
    assert warm._last is not None
    warm.reset()
    assert warm._last is None


def test_a_low_output_rate_keeps_the_autopilot_rate():
    """At 10 Hz output the controller and integrator still step at 100 Hz: same flight as at 100 Hz."""
    slow = simulate_flights(4, duration=10.0, rate=10.0, seed=2)
    fast = simulate_flights(4, duration=10.0, rate=100.0, seed=2)
    assert np.all(np.isfinite(slow.positions))
    np.testing.assert_allclose(slow.positions, fast.positions[:, ::10], atol=0.05)


def test_a_fit_that_does_not_converge_falls_back_on_the_front_end():
    from hybridtraj.physics.forecaster import QuadrotorForecaster

    sim = simulate_flights(1, duration=6.0, rate=100.0, seed=4, kinds=("tour",))
    tr = sim.track(0, noise_std=0.05, rng=np.random.default_rng(1))
    t, p = tr.times[::10][-21:][None], tr.positions[::10][-21:][None]
    fc = QuadrotorForecaster()
    assert fc.mhe.last_stats is None  # (before the first fit: it was an AttributeError)
    fc.mhe.max_iter = 1  # not enough for IPOPT: the fit reports failure
    fc.mhe._build()
    # said, once per forecaster (a stream would say it at every sample): it was told only by the solutions
    with pytest.warns(RuntimeWarning, match=r"IPOPT stopped without converging \(Maximum_Iterations_Exceeded"):
        fitted = fc.fit(t, p)
    assert fitted.solutions == [None]
    assert fc.mhe.last_stats == {"status": "Maximum_Iterations_Exceeded", "iterations": 1}
    st = fc.frontend.smooth_at(t - t[:, -1:], p - p[:, -1:], np.zeros((1, 1)))[0]
    np.testing.assert_allclose(fitted.state[0, 1], st[0, -1, :, 1], atol=1e-9)  # the smoothed velocity
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not a second time
        f = fc.predict(t, p, t[:, -1:] + 0.1 * np.arange(1, 11))
    assert np.all(np.isfinite(f.positions)) and np.all(np.isfinite(f.position_cov))


def test_a_longer_fit_prior_follows_a_sustained_turn():
    """The fit's own prior time (fit_time) lets the acceleration at the window's end follow a circle that
    the default 0.3 s prior shrinks to a third of the truth's; the rollout's relaxation is unchanged."""
    from hybridtraj.physics.forecaster import QuadrotorForecaster

    sim = simulate_flights(5, duration=14.0, rate=100.0, seed=0)
    i = list(sim.kinds).index("circle")
    tr = sim.track(i)
    v = np.gradient(tr.positions, tr.times, axis=0)
    a = np.gradient(v, tr.times, axis=0)
    j = 1100
    hist = np.arange(j - 200, j + 1, 10)
    t, p = tr.times[hist][None], tr.positions[hist][None]
    true = np.linalg.norm(a[j])
    assert true > 2.0  # a fast turn
    default, longer = QuadrotorForecaster(), QuadrotorForecaster(fit_time=3.0)
    assert longer.fit_time == 3.0 and longer.manoeuvre_time == default.manoeuvre_time == default.fit_time
    assert longer.mhe.manoeuvre_time == 3.0 and default.mhe.manoeuvre_time == default.manoeuvre_time
    a_default = np.linalg.norm(default.fit(t, p).state[0, 2])
    a_longer = np.linalg.norm(longer.fit(t, p).state[0, 2])
    assert a_default < 0.5 * true  # the limitation the README states
    assert abs(a_longer - true) < 0.15 * true
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    truth = np.stack([np.interp(fut[0], tr.times, tr.positions[:, k]) for k in range(3)], axis=1)
    err = {
        name: float(np.sqrt(np.mean(np.sum((fc.predict(t, p, fut).positions[0] - truth) ** 2, axis=1))))
        for name, fc in (("default", default), ("longer", longer))
    }
    assert err["longer"] < err["default"]
    with pytest.raises(ValidationError, match="fit_time"):
        QuadrotorForecaster(fit_time=0.0)


def test_rollout_of_a_fast_rate_loop_substeps_and_gives_each_vehicle_its_gains():
    """One RK4 step per dt diverged for rate loops faster than dt / 2.5 (NaN at tau = 0.015 s, dt = 0.05 s);
    and a batch gave every vehicle the gains of the first."""
    fast = QuadrotorParams(rate_time_constant=0.015)
    p0, v0, a0 = np.zeros((1, 3)), np.array([[3.0, 0.0, 0.0]]), np.array([[0.0, 2.0, 0.0]])
    _, P, _ = rollout(p0, v0, a0, fast, duration=1.0, dt=0.05, manoeuvre_time=0.3)
    _, Pf, _ = rollout(p0, v0, a0, fast, duration=1.0, dt=0.005, manoeuvre_time=0.3)
    assert np.all(np.isfinite(P))
    np.testing.assert_allclose(P[0], Pf[0, ::10], atol=0.01)
    both = QuadrotorParams(rate_time_constant=np.array([0.08, 0.02]))
    _, Pb, _ = rollout(np.zeros((2, 3)), np.repeat(v0, 2, 0), np.repeat(a0, 2, 0), both, duration=1.0, dt=0.02,
                       manoeuvre_time=0.3)  # fmt: skip
    _, Pa, _ = rollout(p0, v0, a0, QuadrotorParams(rate_time_constant=0.02), duration=1.0, dt=0.02, manoeuvre_time=0.3)
    np.testing.assert_allclose(Pb[1], Pa[0], atol=1e-9)  # as flown alone
    with pytest.raises(ValidationError, match=r"must each have shape \(F, 3\)"):
        rollout(np.zeros(3), np.zeros(3), np.zeros(3), fast, duration=1.0, dt=0.05, manoeuvre_time=0.3)
    with pytest.raises(ValidationError, match="dt"):
        rollout(p0, v0, a0, fast, duration=1.0, dt=0.0, manoeuvre_time=0.3)
    with pytest.raises(ValidationError, match="manoeuvre_time"):
        rollout(p0, v0, a0, fast, duration=1.0, dt=0.05, manoeuvre_time=0.0)
    with pytest.raises(ValidationError, match="time_constant"):
        manoeuvre_variance(np.ones(2), 1.0, 0.0)


def test_a_sample_on_the_first_bins_edge_is_binned_as_knot_index_says():
    """A sample within knot_index's margin before the window's first bin belongs to knot 0 (it was dropped
    from the bins, and counted as before the window, so it was in neither the fit nor the arrival cost)."""
    from hybridtraj.physics.mhe import bin_measurements, knot_index

    t = np.arange(-2.0, 0.001, 0.05)
    t[19] = -1.05 - 1e-6
    p = np.c_[t, 0 * t, 0 * t]
    assert knot_index(t[19:20], -1.0, 0.1)[0] == 0
    _, _, n = bin_measurements(t, p, 0.0, 1.0, 10)
    assert n.sum() == np.sum(knot_index(t, -1.0, 0.1) >= 0) == 22
    with pytest.raises(ValidationError, match="intervals"):
        bin_measurements(t, p, 0.0, 1.0, 0)


def test_the_mhe_fit_names_bad_arguments():
    from hybridtraj.physics.mhe import MovingHorizonEstimator

    mhe = MovingHorizonEstimator(intervals=7, window=0.7)
    y, d, w, z0 = np.zeros((8, 3)), np.zeros(8), np.ones(8), np.zeros(mhe.nz)
    with pytest.raises(ValidationError, match=r"z0 \(29,\)"):
        mhe.fit(y, d, w, 0.05, np.zeros(5))
    with pytest.raises(ValidationError, match="arrival's covariance must be symmetric positive definite"):
        mhe.fit(y, d, w, 0.05, z0, (np.zeros(6), -np.eye(6)))
    with pytest.raises(ValidationError, match="arrival must be a mean"):
        mhe.fit(y, d, w, 0.05, z0, (np.zeros(3), np.eye(6)))
    with pytest.raises(ValidationError, match="sigma"):
        mhe.fit(y, d, w, 0.0, z0)


def test_the_fits_shooting_keeps_unit_quaternions_at_high_rates():
    """RK4 does not keep a quaternion's norm: at 15 rad/s it lost 1% over the window, and the rotation's
    formula (and the tilt bound) assume a unit quaternion, so the thrust came out 2% short."""
    from hybridtraj.physics.forecaster import NOMINAL
    from hybridtraj.physics.mhe import MovingHorizonEstimator

    mhe = MovingHorizonEstimator(NOMINAL, window=1.0, intervals=10)
    z = np.zeros(mhe.nz)
    for k in range(mhe.intervals):
        z[8 + 3 * k : 11 + 3 * k] = [G, 14.0 * (-1) ** k, 9.0]  # hard rolling and pitching
    states, _ = mhe._knots(z)
    norms = np.linalg.norm(np.asarray(states)[:, 6:10], axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-12)


def test_fly_refuses_times_it_would_integrate_wrongly_and_bad_references():
    """A non-uniform t was integrated at its first step (a 3 m/s reference ended at x = 0.09 m after 2 s);
    a NaN reference flew NaN states, a velocity of another shape raised a bare IndexError."""
    prm = QuadrotorParams().broadcast(1)
    gains = design_gains(prm, bandwidth=2.0)
    t = np.array([0.0, 0.01, 0.5, 2.0])
    rp = np.zeros((1, 4, 3))
    rv = np.zeros_like(rp)
    with pytest.raises(ValidationError, match="t must be uniform and increasing"):
        fly(t, (rp, rv, rv), prm, gains)
    t = np.arange(4) * 0.01
    with pytest.raises(ValidationError, match="reference must be positions, velocities and accelerations of one"):
        fly(t, (rp, rv[:, :2], rv), prm, gains)
    bad = rp.copy()
    bad[0, 2, 1] = np.nan
    with pytest.raises(ValidationError, match="reference positions must be finite"):
        fly(t, (bad, rv, rv), prm, gains)
    fly(t + 1.7e9, (rp, rv, rv), prm, gains)  # uniform to rounding at Unix times: accepted


def test_the_mhe_fit_refuses_non_finite_data_negative_weights_and_an_asymmetric_prior():
    """A NaN in y, d, z0 or the arrival made IPOPT give up quietly (success False, no word of why); a negative
    weight gave success True beside a NaN covariance; an asymmetric arrival covariance was read by its lower
    triangle only and accepted."""
    from hybridtraj.physics.mhe import MovingHorizonEstimator

    mhe = MovingHorizonEstimator(intervals=7, window=0.7)
    y, d, w, z0 = np.zeros((8, 3)), np.zeros(8), np.ones(8), np.zeros(mhe.nz)
    z0[8::3] = G
    for name, arg in (("y", 0), ("d", 1), ("z0", 4)):
        args = [y, d, w, 0.05, z0]
        bad = np.array(args[arg], dtype=float)
        bad.flat[1] = np.nan
        args[arg] = bad
        with pytest.raises(ValidationError, match=rf"^{name} must be finite; got nan"):
            mhe.fit(*args)
    with pytest.raises(ValidationError, match=r"w must hold non-negative weights \(sample counts\); got -1 at index 2"):
        mhe.fit(y, d, np.r_[1.0, 1.0, -1.0, np.ones(5)], 0.05, z0)
    with pytest.raises(ValidationError, match="arrival's mean must be finite"):
        mhe.fit(y, d, w, 0.05, z0, (np.full(6, np.nan), np.eye(6)))
    P = np.eye(6)
    P[0, 1] = 5.0
    with pytest.raises(ValidationError, match="arrival's covariance must be symmetric positive definite; got an asym"):
        mhe.fit(y, d, w, 0.05, z0, (np.zeros(6), P))
    sol, cov = mhe.fit(y, d, w, 0.05, z0, (np.zeros(6), np.eye(6)))  # a valid prior still fits
    assert sol.success and np.all(np.isfinite(cov))


def test_bin_measurements_names_a_bad_window_and_mismatched_samples():
    """A window of 0 divided by zero (RuntimeWarning, garbage bins), a negative one binned silently, and
    positions of another length raised a bare IndexError."""
    from hybridtraj.physics.mhe import bin_measurements

    t = np.linspace(-1.0, 0.0, 11)
    p = np.c_[t, t, t]
    for window in (0.0, -1.0):
        with pytest.raises(ValidationError, match="window must be a positive finite number"):
            bin_measurements(t, p, 0.0, window, 10)
    with pytest.raises(
        ValidationError, match=r"times must have shape \(N,\) and positions \(N, 3\).*\(11,\) and \(5, 3\)"
    ):
        bin_measurements(t, p[:5], 0.0, 1.0, 10)
    with pytest.raises(ValidationError, match="positions must be finite"):
        bin_measurements(t, np.where(t[:, None] > -0.05, np.nan, p), 0.0, 1.0, 10)


def test_the_outlier_gate_keeps_the_samples_of_a_precise_irregular_history(monkeypatch):
    """With a small noise told (1 mm, motion capture) and no model mismatch, the gate (6 sigma) measured each
    sample against the nearest knot's smoothed state at constant velocity: half an interval from a knot, an
    8 m/s^2 manoeuvre put every sample more than 6 mm off, and 26 of 40 good samples were dropped as outliers."""
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.physics import forecaster as fmod
    from hybridtraj.physics.mhe import knot_index

    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0.0, 2.0, 40))
    t[0], t[-1] = 0.0, 2.0
    a, v = np.array([8.0, -3.0, 1.0]), np.array([2.0, 1.0, 0.0])
    p = v * t[:, None] + 0.5 * a * t[:, None] ** 2 + rng.normal(0.0, 0.001, (40, 3))
    seen = []
    binned = fmod.bin_measurements
    monkeypatch.setattr(fmod, "bin_measurements", lambda tt, *rest: seen.append(tt.copy()) or binned(tt, *rest))
    fc = fmod.QuadrotorForecaster(model_mismatch=0.0, frontend=KalmanFrontEnd(model="ca", noise_std=0.001))
    fitted = fc.fit(t[None], p[None])
    in_window = np.sum(knot_index(t - t[-1], -fc.mhe.window, fc.mhe.window / fc.mhe.intervals) >= 0)
    kept = np.sum(knot_index(seen[0], -fc.mhe.window, fc.mhe.window / fc.mhe.intervals) >= 0)
    assert kept == in_window  # every sample of the window reaches the fit
    assert fitted.solutions[0] is not None
    # a real outlier is still left out
    p[-3] += [0.5, 0.0, 0.0]
    seen.clear()
    fc.reset()
    with warnings.catch_warnings():  # (without it and the last sample, too few of this draw's bins hold samples)
        warnings.simplefilter("ignore", UserWarning)
        fc.fit(t[None], p[None])
    assert not np.any(np.isclose(seen[0], t[-3] - t[-1], rtol=0.0, atol=1e-12))


def test_the_quadrotor_forecaster_and_model_name_bad_arguments():
    """A str front end was taken (AttributeError at the first forecast); substeps=0 divided by zero, a
    negative or NaN dt built a step function quietly; a state of the wrong size reached CasADi's own error."""
    from hybridtraj.physics import QuadrotorForecaster

    with pytest.raises(TypeError, match="frontend must be a KalmanFrontEnd or None; got str"):
        QuadrotorForecaster(frontend="ca")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="intervals must be an integer; got float"):
        QuadrotorForecaster(intervals=10.0)  # type: ignore[arg-type]
    m = QuadrotorModel()
    with pytest.raises(ValidationError, match="substeps must be an integer >= 1; got 0"):
        m.step_function(0.1, 0)
    with pytest.raises(TypeError, match="substeps must be an integer"):
        m.step_function(0.1, 2.5)  # type: ignore[arg-type]
    for dt in (-0.1, float("nan")):
        with pytest.raises(ValidationError, match="dt must be a positive finite number"):
            m.step_function(dt)
    with pytest.raises(ValidationError, match=r"x must have shape \(13,\) .* got \(12,\) and \(4,\)"):
        m.linearize(np.zeros(12), np.zeros(4))
    with pytest.raises(ValidationError, match=r"position must be 3 finite coordinates"):
        QuadrotorModel.hover_point([1.0, 2.0])
    x, u = QuadrotorModel.hover_point([1.0, 2.0, 3.0])
    np.testing.assert_allclose(np.asarray(m.step_function(0.1, 2)(x, u)).ravel(), x, atol=1e-12)  # hover holds


def test_design_gains_params_and_manoeuvre_variance_name_bad_arguments():
    """design_gains(None) raised AttributeError, a str attitude_damping a bare '<=' TypeError; max_tilt given
    in degrees was refused with no unit in the message; a negative tau gave a negative variance."""
    with pytest.raises(TypeError, match="params must be a QuadrotorParams; got NoneType"):
        design_gains(None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="attitude_damping must be a real number; got str"):
        design_gains(PRM, attitude_damping="0.8")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match=r"max_tilt must lie in \[0.0872665, 1.48353\] rad; got 40 rad \(an angle "
                       r"in degrees\? give np.deg2rad\(40\) = 0.698132 rad\)"):  # fmt: skip
        QuadrotorParams(max_tilt=40)
    with pytest.raises(ValidationError, match=r"mass must lie in \[0.001, 1000\] kg; got -1 kg$"):
        QuadrotorParams(mass=-1.0)
    with pytest.raises(ValidationError, match=r"tau must hold non-negative, finite times ahead \(s\); got -0.5"):
        manoeuvre_variance(np.array([-0.5, 0.5]), 1.0, 0.3)
    with pytest.raises(ValidationError, match="std must be a non-negative finite number"):
        manoeuvre_variance(np.array([0.5]), -1.0, 0.3)


def test_a_noise_free_stream_told_no_noise_and_no_mismatch_is_fitted_at_every_sample():
    """Told noise_std=0 (the front end's 1 um) and model_mismatch=0, the fit's cost was scaled by 1e12 and
    IPOPT stopped at its iteration limit on 17 of 59 warm-started fits of this stream (each forecast then fell
    back to the front end's state), 2 of the 10 here: the fit now weighs no position at less than
    FIT_SIGMA_FLOOR."""
    from hybridtraj.estimators.frontend import KalmanFrontEnd
    from hybridtraj.physics.forecaster import FIT_SIGMA_FLOOR, QuadrotorForecaster

    assert FIT_SIGMA_FLOOR == 1e-3
    T = np.arange(31) * 0.1
    P = np.c_[3 * np.cos(T), 3 * np.sin(T), 0 * T]
    fc = QuadrotorForecaster(frontend=KalmanFrontEnd(noise_std=0.0), model_mismatch=0.0)
    statuses = []
    for i in range(21, 31):
        t, p = T[i - 21 : i], P[i - 21 : i]
        fit = fc.fit(t[None], p[None])
        statuses.append(fc.mhe.last_stats["status"])
        assert fit.solutions[0] is not None, (i, fc.mhe.last_stats)
    assert set(statuses) <= {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


def test_quadrotor_params_refuse_an_empty_batch_and_a_bad_count():
    """An empty batch was accepted, and then read as a single vehicle: select(0) said "params hold 0 vehicles;
    1 were asked for"; broadcast(-1) failed inside NumPy ("all elements of broadcast shape must be
    non-negative"); random_params(rng, 0) made the empty batch."""
    with pytest.raises(ValidationError, match="mass must hold at least one vehicle; got an empty array"):
        QuadrotorParams(mass=np.array([]))
    with pytest.raises(ValidationError, match="F must be"):
        QuadrotorParams().broadcast(-1)
    with pytest.raises(ValidationError, match="F must be"):
        QuadrotorParams().broadcast(0)
    with pytest.raises(ValidationError, match="F must be"):
        random_params(np.random.default_rng(0), 0)
    with pytest.raises(TypeError, match=r"rng must be a numpy.random.Generator .*; got int"):
        random_params(0, 3)  # type: ignore[arg-type]
    assert QuadrotorParams().broadcast(3).batch == 3
    assert random_params(np.random.default_rng(0), 2).select(1).batch is None
