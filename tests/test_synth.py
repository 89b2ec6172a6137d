"""Simulated flights: references, the multirotor model and its limits, measurement models."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Track, ValidationError
from hybridtraj.synth import (
    ALL_KINDS,
    KINDS,
    VehicleParams,
    add_noise,
    add_outliers,
    agiles,
    circles,
    dashes,
    drop_samples,
    fly,
    infinities,
    jitter_times,
    lines,
    races,
    random_params,
    simulate_flights,
    sticks,
    sweeps,
    tours,
)
from hybridtraj.synth.vehicle import G


@pytest.fixture(scope="module")
def sim():
    return simulate_flights(8, duration=20.0, rate=100.0, seed=1, vehicle="pointmass")


def _thrust(sim, i: int) -> np.ndarray:
    """Specific thrust u_k from the recorded a_k = u_k - g e_z - c_d v_(k-1) (v before the step)."""
    V = sim.velocities[i]
    v_prev = np.vstack([V[:1], V[:-1]])
    return sim.accelerations[i] + np.array([0.0, 0.0, G]) + sim.params.drag[i] * v_prev


# ---------------------------------------------------------------- simulate_flights
def test_shapes_and_kinds(sim):
    S = 2001
    assert len(sim) == 8 and sim.times.shape == (S,)
    np.testing.assert_allclose(sim.times, np.arange(S) / 100.0)
    for a in (sim.positions, sim.velocities, sim.accelerations):
        assert a.shape == (8, S, 3) and np.all(np.isfinite(a))
    assert list(sim.kinds) == [KINDS[i % len(KINDS)] for i in range(8)]  # round-robin
    for f in VehicleParams.__dataclass_fields__:
        assert getattr(sim.params, f).shape == (8,)


def test_repeated_kinds_weight_the_mix_and_draw_once():
    # ("agile", "circle", "agile"): two shares of agile shapes, one of circles, round-robin
    sim = simulate_flights(6, duration=4.0, rate=50.0, kinds=("agile", "circle", "agile"), flown=False, seed=5)
    assert list(sim.kinds) == ["agile", "circle", "agile"] * 2
    # the references of each kind are drawn once, kinds in order of first appearance, after the vehicle's
    rng = np.random.default_rng(5)
    random_params(rng, 6)
    t = np.arange(201) / 50.0
    ag, ci = agiles(t, rng, 4), circles(t, rng, 2)
    a_idx, c_idx = [0, 2, 3, 5], [1, 4]
    np.testing.assert_array_equal(sim.positions[a_idx], ag[0])
    np.testing.assert_array_equal(sim.velocities[c_idx], ci[1])
    np.testing.assert_array_equal(sim.accelerations[c_idx], ci[2])


def test_reproducible_from_seed(sim):
    again = simulate_flights(8, duration=20.0, rate=100.0, seed=1, vehicle="pointmass")
    other = simulate_flights(8, duration=20.0, rate=100.0, seed=2, vehicle="pointmass")
    np.testing.assert_array_equal(again.positions, sim.positions)
    np.testing.assert_array_equal(again.params.kp, sim.params.kp)
    assert not np.allclose(other.positions, sim.positions)


def test_kinematics_are_consistent(sim):
    """Semi-implicit Euler: v_k = v_(k-1) + a_k dt and p_k = p_(k-1) + v_k dt."""
    dt = 0.01
    np.testing.assert_allclose(np.diff(sim.velocities, axis=1), sim.accelerations[:, 1:] * dt, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.diff(sim.positions, axis=1), sim.velocities[:, 1:] * dt, rtol=0, atol=1e-9)


def test_params_in_documented_ranges(sim):
    p = sim.params
    assert np.all((1.6 <= p.thrust_to_weight) & (p.thrust_to_weight <= 3.5))
    assert np.all((np.deg2rad(25) <= p.max_tilt) & (p.max_tilt <= np.deg2rad(55)))
    assert np.all((0.04 <= p.tau) & (p.tau <= 0.2)) and np.all((0.05 <= p.drag) & (p.drag <= 0.4))
    wn = np.sqrt(p.kp)
    assert np.all((1.5 <= wn) & (wn <= 4.0))
    zeta = p.kd / (2 * wn)
    assert np.all((0.6 <= zeta) & (zeta <= 1.0))


def _limits_ok(u: np.ndarray, tw: float, tilt_max: float, rtol: float = 1e-9) -> np.ndarray:
    tilt = np.arctan2(np.linalg.norm(u[:, :2], axis=1), u[:, 2])
    return (
        (np.linalg.norm(u, axis=1) <= tw * G * (1 + rtol))
        & (tilt <= tilt_max * (1 + rtol))
        & (u[:, 2] >= 0.2 * G * (1 - rtol))
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_vehicle_respects_thrust_and_tilt_limits(seed):
    """After the first second (see the xfail below for the start) the thrust obeys every limit."""
    s = simulate_flights(8, duration=20.0, rate=100.0, seed=seed, vehicle="pointmass")
    for i in range(len(s)):
        u = _thrust(s, i)
        ok = _limits_ok(u, s.params.thrust_to_weight[i], s.params.max_tilt[i])
        assert ok[100:].all(), (s.kinds[i], np.flatnonzero(~ok)[:5])
        # hence the acceleration is bounded: |a| <= |u - g e_z| + c_d |v|
        a_max = (s.params.thrust_to_weight[i] + 1) * G + s.params.drag[i] * np.linalg.norm(
            s.velocities[i], axis=1
        ).max()
        assert np.linalg.norm(s.accelerations[i], axis=1).max() <= a_max


@pytest.mark.parametrize("seed", [1, 2])
def test_vehicle_respects_limits_from_the_first_sample(seed):
    s = simulate_flights(8, duration=20.0, rate=100.0, seed=seed, vehicle="pointmass")
    for i in range(len(s)):
        u = _thrust(s, i)
        assert _limits_ok(u, s.params.thrust_to_weight[i], s.params.max_tilt[i]).all(), (s.kinds[i], i)


def test_fly_saturates_the_initial_thrust():
    t = np.arange(50) / 100.0
    ref = (np.zeros((1, 50, 3)), np.zeros((1, 50, 3)), np.zeros((1, 50, 3)))
    ref[2][0, :, 0] = 50.0  # an impossible 5 g sideways
    prm = VehicleParams(*(np.array([v]) for v in (2.0, np.deg2rad(30.0), 0.1, 0.1, 4.0, 4.0)))
    _, _, A = fly(t, ref, prm)
    u0 = A[0, 0] + np.array([0.0, 0.0, G])  # v = 0 at the start
    assert _limits_ok(u0[None], 2.0, np.deg2rad(30.0)).all()


def test_hover_does_not_accelerate():
    t = np.arange(300) / 100.0
    F = 3
    rng = np.random.default_rng(0)
    pos = np.broadcast_to(np.array([1.0, -2.0, 10.0]), (F, 300, 3)).copy()
    ref = (pos, np.zeros((F, 300, 3)), np.zeros((F, 300, 3)))
    P, V, A = fly(t, ref, random_params(rng, F))
    np.testing.assert_allclose(A, 0.0, atol=1e-12)
    np.testing.assert_allclose(V, 0.0, atol=1e-12)
    np.testing.assert_allclose(P, pos, atol=1e-12)


def test_vehicle_tracks_a_gentle_reference():
    t = np.arange(1000) / 100.0
    rng = np.random.default_rng(1)
    ref = circles(t, rng, 2)
    prm = random_params(rng, 2)
    P, _, _ = fly(t, ref, prm)
    err = np.linalg.norm(P - ref[0], axis=-1)
    assert err[:, 300:].max() < 0.5  # a few tens of cm of lag on a <= 5 m/s circle


def test_track_measurement(sim):
    tr = sim.track(2)
    assert isinstance(tr, Track) and tr.name == "sim-line-2" and tr.frame == "ENU"
    np.testing.assert_array_equal(tr.positions, sim.positions[2])
    noisy = sim.track(2, noise_std=0.1, rng=np.random.default_rng(5))
    assert np.std(noisy.positions - sim.positions[2]) == pytest.approx(0.1, rel=0.05)
    again = sim.track(2, noise_std=0.1, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(noisy.positions, again.positions)
    dropped = sim.track(0, drop_fraction=0.3, jitter=0.003, rng=np.random.default_rng(6))
    assert 0.6 * len(sim.times) < len(dropped) < 0.8 * len(sim.times)
    assert dropped.times[0] == sim.times[0] and dropped.times[-1] == sim.times[-1]
    for a in range(3):  # positions are the truth at the jittered times
        np.testing.assert_allclose(
            dropped.positions[:, a], np.interp(dropped.times, sim.times, sim.positions[0, :, a]), atol=1e-12
        )
    out = sim.track(1, outlier_fraction=0.05, outlier_distance=3.0, rng=np.random.default_rng(7))
    d = np.linalg.norm(out.positions - sim.positions[1], axis=1)
    np.testing.assert_allclose(d[d > 0], 3.0, rtol=1e-9)


@pytest.mark.parametrize(
    "vehicle, flown", [("pointmass", True), ("quadrotor", True), ("pointmass", False), ("quadrotor", False)]
)
def test_every_keeps_every_kth_sample_of_the_same_flights(vehicle, flown):
    # the lean path (the point mass flies each kind as it is drawn) must leave every draw as it was
    kw = dict(
        duration=6.0, rate=100.0, seed=4, vehicle=vehicle, flown=flown, kinds=("sweep", "circle", "dash", "sweep")
    )
    full = simulate_flights(9, **kw)
    grid = simulate_flights(9, every=10, **kw)
    np.testing.assert_array_equal(grid.times, full.times[::10])
    assert grid.positions.shape == (9, 61, 3) and grid.positions.flags.c_contiguous
    for f in ("positions", "velocities", "accelerations"):
        np.testing.assert_array_equal(getattr(grid, f), getattr(full, f)[:, ::10])
    assert list(grid.kinds) == list(full.kinds) and grid.vehicle == full.vehicle
    np.testing.assert_array_equal(simulate_flights(9, every=7, **kw).positions, full.positions[:, ::7])


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(n=0), ValidationError, "n must be an integer >= 1; got 0"),
        (dict(n=2, duration=0.0), ValidationError, "duration must be a positive finite number"),
        (dict(n=2, rate=-1.0), ValidationError, "rate must be a positive finite number"),
        (dict(n=2, kinds=("circle", "spiral")), ValidationError, "kinds must be a non-empty tuple from"),
        (dict(n=2, kinds=()), ValidationError, "kinds must be a non-empty tuple from"),
        (dict(n=1.5), TypeError, "n must be an integer"),
        (dict(n=2, every=0), ValidationError, "every must be an integer >= 1; got 0"),
    ],
)
def test_simulate_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        simulate_flights(**kwargs)


# ---------------------------------------------------------------- references
T_REF = np.arange(0, 30, 0.01)


@pytest.mark.parametrize("gen", [circles, infinities, agiles])
def test_periodic_references_derivatives(gen):
    pos, vel, acc = gen(T_REF, np.random.default_rng(2), 5)
    assert pos.shape == vel.shape == acc.shape == (5, T_REF.shape[0], 3)
    np.testing.assert_allclose(np.gradient(pos, T_REF, axis=1)[:, 1:-1], vel[:, 1:-1], rtol=0, atol=1e-3)
    np.testing.assert_allclose(np.gradient(vel, T_REF, axis=1)[:, 1:-1], acc[:, 1:-1], rtol=0, atol=1e-3)


def test_circle_radius_rate_and_centre():
    pos, vel, acc = circles(T_REF, np.random.default_rng(3), 50)
    speed = np.linalg.norm(vel, axis=-1)
    amag = np.linalg.norm(acc, axis=-1)
    w = amag / speed  # uniform circular motion: |a| = r w^2, |v| = r w
    r = speed**2 / amag
    assert np.ptp(w, axis=1).max() < 1e-9 and np.ptp(r, axis=1).max() < 1e-9
    assert np.all((1.0 <= r) & (r <= 5.0)) and np.all((0.3 <= w) & (w <= 1.0))
    centre = pos + acc / w[..., None] ** 2  # p - c = -a / w^2
    assert np.ptp(centre, axis=1).max() < 1e-9
    c = centre[:, 0]
    assert np.all(np.abs(c[:, :2]) <= 40.0) and np.all((5.0 <= c[:, 2]) & (c[:, 2] <= 20.0))
    # planar: the normal v x a is constant
    n = np.cross(vel, acc)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    np.testing.assert_allclose(n, np.broadcast_to(n[:, :1], n.shape), atol=1e-9)


def test_agile_shapes_reach_their_peak_accelerations():
    """Circles and figure-eights at rates for a peak acceleration of 3-15 m/s^2: the circles' |a| = r w^2 is
    constant, the figure-eights' peak is 4 r w^2 (reached where sin(2 w t) = +-1, cos(w t) ~ 0)."""
    t = np.arange(0, 60, 0.01)
    pos, vel, acc = agiles(t, np.random.default_rng(6), 40)
    amag = np.linalg.norm(acc, axis=-1)
    circle = np.ptp(amag, axis=1) < 1e-9
    assert 8 <= circle.sum() <= 32  # about half of each
    peak = amag.max(axis=1)
    assert np.all(peak >= 3.0 * 0.99) and np.all(peak <= 15.0 * 1.02)
    # faster than the ordinary shapes (0.3-1 rad/s at 1-5 m: at most 5 m/s^2 on a circle)
    assert np.median(peak) > 5.0
    # the same shapes as circles and infinities: planar, bounded by their radius
    n = np.cross(vel[circle], acc[circle])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    np.testing.assert_allclose(n, np.broadcast_to(n[:, :1], n.shape), atol=1e-9)
    assert np.all(np.linalg.norm(pos - pos.mean(axis=1, keepdims=True), axis=-1) <= 5.0 * np.sqrt(2) + 1e-9)


def test_dashes_are_fast_3d_curves_within_their_limits():
    """Racing lines: splines time-scaled to a peak acceleration of 10-40 m/s^2, at most 15 m/s, in 3-D."""
    t = np.arange(0, 60, 0.01)
    pos, vel, acc = dashes(t, np.random.default_rng(8), 30)
    assert all(np.all(np.isfinite(a)) for a in (pos, vel, acc))
    amag, vmag = np.linalg.norm(acc, axis=-1), np.linalg.norm(vel, axis=-1)
    # the peak is sought on a grid of the whole curve: the flown part stays at or under it (grid: ~5%)
    assert np.all(amag.max(axis=1) <= 40.0 * 1.05) and np.all(vmag.max(axis=1) <= 15.0 * 1.05)
    assert np.median(amag) > 3.0 and np.median(amag.max(axis=1)) > 10.0  # far faster than tours
    # the three series are one curve and its derivatives
    np.testing.assert_allclose(np.gradient(pos, t, axis=1)[:, 1:-1], vel[:, 1:-1], rtol=0, atol=2e-3 * vmag.max())
    np.testing.assert_allclose(np.gradient(vel, t, axis=1)[:, 1:-1], acc[:, 1:-1], rtol=0, atol=5e-2 * amag.max())
    assert np.all(np.ptp(pos[..., 2], axis=1) > 0.5)  # they climb and descend, not planar in the horizontal
    again = dashes(t, np.random.default_rng(8), 30)
    np.testing.assert_array_equal(again[0], pos)


def test_infinity_is_a_figure_eight_in_a_plane():
    pos, vel, acc = infinities(T_REF, np.random.default_rng(4), 20)
    d = pos - pos.mean(axis=1, keepdims=True)
    # all points in one plane: the smallest singular value of the centred cloud is zero
    sv = np.linalg.svd(d, compute_uv=False)
    assert np.all(sv[:, 2] < 1e-8 * sv[:, 0])
    assert np.linalg.norm(d, axis=-1).max() <= np.sqrt(2) * 5.0 + 1e-9


def test_lines_speed_and_acceleration_limits():
    max_speed = 7.0
    pos, vel, acc = lines(T_REF, np.random.default_rng(5), 6, max_speed)
    speed = np.linalg.norm(vel, axis=-1)
    assert speed.max() <= max_speed + 1e-9
    assert np.linalg.norm(acc, axis=-1).max() <= 8.0 + 1e-9
    # straight legs: velocity and acceleration are parallel
    np.testing.assert_allclose(np.linalg.norm(np.cross(vel, acc), axis=-1), 0.0, atol=1e-9)
    assert (speed < 1e-12).any()  # hovers between legs
    np.testing.assert_allclose(np.gradient(pos, T_REF, axis=1)[:, 2:-2], vel[:, 2:-2], atol=0.05)


def test_cruises_hold_steady_speeds_on_long_straight_legs():
    from hybridtraj.synth import cruises

    t = np.arange(0.0, 120.0, 0.05)
    pos, vel, acc = cruises(t, np.random.default_rng(7), 8)
    speed = np.linalg.norm(vel, axis=-1)
    assert speed.max() <= 20.0 + 1e-9 and np.linalg.norm(acc, axis=-1).max() <= 4.0 + 1e-9
    np.testing.assert_allclose(np.linalg.norm(np.cross(vel, acc), axis=-1), 0.0, atol=1e-9)  # straight legs
    steady = (np.linalg.norm(acc, axis=-1) == 0.0) & (speed > 0.1)
    assert steady.mean() > 0.6 and (steady & (speed > 12.0)).any()  # mostly at a steady cruise, some of it fast
    np.testing.assert_allclose(np.gradient(pos, t, axis=1)[:, 2:-2], vel[:, 2:-2], atol=0.05)


_SHIPPED_DRAWS = {
    # the shipped default's kinds (cruise flight among them, from 2026-12-15)
    ("circle", "infinity", "line", "tour", "hover", "sweep", "agile", "dash", "sweep", "cruise"): [
        [33.6673, 20.4078, 19.6745], [-29.5237, -7.15, 8.8762], [38.3676, -22.6304, 15.0532],
        [12.2629, 34.7873, 13.9838], [11.6322, -13.6849, 14.7542], [48.4516, 49.3335, 23.1408],
        [17.6889, 1.4124, 11.8999], [34.178, -32.6618, 14.7059], [25.7543, 1.1088, 12.3391],
        [-19.2002, -177.088, 48.6363], [28.4865, 25.7139, 8.2607], [2.5336, 14.0238, 6.6247],
        [10.5072, 25.4853, 24.4597], [36.3362, -120.6976, -0.041], [-39.0715, 29.3046, 19.9422],
        [11.7517, 25.7575, 7.1621], [-8.3816, -13.801, 15.5128], [-0.5705, -55.6825, 13.3399],
        [5.3137, -25.4631, 19.1455], [-4.767, 97.1375, 42.5725],
    ],
    # the kinds of the ensemble's older members (the defaults before), taken before cruise shared the lines' code
    ("circle", "infinity", "line", "tour", "hover", "sweep", "agile", "dash", "sweep"): [
        [-8.7009, 32.1155, 14.9679], [-0.8867, -20.4525, 8.3847], [28.0681, -35.2562, -21.2201],
        [12.821, -8.0667, 14.164], [30.5786, -22.2527, 5.5041], [-35.5678, -31.195, 11.6763],
        [-24.2223, -0.7728, 9.4766], [-23.1498, 42.7847, 8.5182], [-11.8044, -21.9908, 16.7763],
        [-11.5112, -4.9703, 11.5804], [-13.9438, 8.788, 15.7627], [-1.4047, -38.3545, 36.3311],
        [-22.5047, 56.0228, 9.5636], [-31.77, 38.1777, 6.7634], [-24.5214, -26.3577, 17.3958],
        [-27.3761, 6.1319, 12.4275], [6.704, -35.1071, 15.9228], [0.1687, -1.7894, 13.4915],
    ],
}  # fmt: skip


@pytest.mark.parametrize("kinds", list(_SHIPPED_DRAWS), ids=["default", "older"])
def test_the_shipped_models_flights_are_drawn_as_they_were(kinds):
    """The shipped models' commands reproduce their flights only while every kind they name draws as it
    did: the last positions of a small draw of their kinds (a flight per kind, and two more)."""
    last = _SHIPPED_DRAWS[kinds]
    sim = simulate_flights(len(last), duration=30.0, rate=10.0, kinds=kinds, seed=3, vehicle="pointmass")
    np.testing.assert_allclose(sim.positions[:, -1, :], last, rtol=0, atol=1e-4)


def test_tours_are_smooth_and_start_at_rest():
    pos, vel, acc = tours(T_REF, np.random.default_rng(6), 6, 10.0)
    np.testing.assert_allclose(vel[:, 0], 0.0, atol=1e-9)  # clamped spline
    np.testing.assert_allclose(np.gradient(pos, T_REF, axis=1)[:, 1:-1], vel[:, 1:-1], atol=1e-2)
    assert np.linalg.norm(vel, axis=-1).max() < 25.0


def test_sweeps_oscillate_along_one_axis_in_bouts():
    F = 12
    pos, vel, acc = sweeps(T_REF, np.random.default_rng(7), F)
    base, base_v, base_a = tours(T_REF, np.random.default_rng(7), F, max_speed=4.0, min_speed=0.2)
    osc = pos - base
    amp = np.linalg.norm(osc, axis=-1)
    assert amp.max() <= 3.0 * (1 + 1 / 9) + 1e-9
    vertical = 0
    for f in range(F):
        # one fixed axis: the oscillation is rank one, and vertical or horizontal
        _, sv, vt = np.linalg.svd(osc[f], full_matrices=False)
        assert sv[1] < 1e-9 * sv[0]
        axis = vt[0]
        assert abs(axis[2]) > 1 - 1e-9 or abs(axis[2]) < 1e-9
        vertical += abs(axis[2]) > 0.5
        y = osc[f] @ axis
        # switched on and off in bouts: stretches of zero and of oscillation
        off = np.abs(y) < 1e-12
        assert 0 < off.mean() < 1 or T_REF[-1] < 20
        # the frequency: 0.2-0.8 Hz, from the zero crossings (two per period) of the "on" stretches
        on = ~off
        crossings = np.count_nonzero(np.diff(np.sign(y[on])) != 0)
        hz = crossings / 2 / (on.sum() * 0.01)
        assert 0.1 <= hz <= 1.0, hz
    assert 0 < vertical < F
    # exact derivatives (the ramps' joins, where acceleration steps, aside)
    np.testing.assert_allclose(np.gradient(pos, T_REF, axis=1)[:, 1:-1], vel[:, 1:-1], atol=2e-2)
    err = np.abs(np.gradient(vel, T_REF, axis=1) - acc)[:, 1:-1].max(axis=-1)
    assert np.quantile(err, 0.99) < 2e-2
    # full-on stretches (no ramp: the oscillation's own acceleration) stay within A w^2 (1 + 9 |b|) <= 16 m/s^2
    extra = np.linalg.norm(acc - base_a, axis=-1)
    assert np.quantile(extra, 0.9) <= 16.0 and extra.max() < 40.0


def test_races_fly_laps_within_their_limits():
    F = 10
    t = np.arange(0, 60, 0.01)
    pos, vel, acc = races(t, np.random.default_rng(8), F)
    np.testing.assert_allclose(np.gradient(pos, t, axis=1)[:, 1:-1], vel[:, 1:-1], atol=2e-2)
    np.testing.assert_allclose(np.gradient(vel, t, axis=1)[:, 1:-1], acc[:, 1:-1], atol=5e-2)  # C2 across laps
    assert np.linalg.norm(acc, axis=-1).max() <= 10.0 * 1.01  # the lap's peak, sampled finely
    speed = np.linalg.norm(vel, axis=-1)
    assert 1.0 < np.median(speed) < 20.0
    for f in range(F):
        # laps: the course comes back on itself, within 6-25 m (and 1-6 m above) its centre
        d = np.linalg.norm(pos[f, :, None, :2] - pos[f, None, ::50, :2], axis=-1)
        assert np.ptp(pos[f, :, 2]) <= 5.0 + 1.0 and np.ptp(pos[f, :, :2], axis=0).max() <= 2 * 25.0 * 1.2
        assert (d[3000:, 0] < 0.5).any() or speed[f].mean() * 60 < 2 * np.pi * 6  # back at the start


def test_sticks_chase_held_velocity_commands_within_their_limits():
    F = 12
    t = np.arange(0, 60, 0.01)
    pos, vel, acc = sticks(t, np.random.default_rng(5), F)
    assert pos.shape == vel.shape == acc.shape == (F, t.shape[0], 3)
    # the reference integrates its own acceleration exactly (held over each step)
    np.testing.assert_allclose(np.diff(vel, axis=1), acc[:, :-1] * 0.01, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(pos, axis=1), vel[:, :-1] * 0.01 + 0.5 * acc[:, :-1] * 1e-4, atol=1e-12)
    np.testing.assert_array_equal(vel[:, 0], 0.0)  # from rest
    a = np.linalg.norm(acc, axis=-1)
    assert a.max() <= 12.0 + 1e-9  # the largest acceleration limit drawn
    assert np.linalg.norm(vel, axis=-1).max() <= 12.0 * np.sqrt(1 + 1 / 9) + 1e-9  # never past a command
    # abrupt: the acceleration jumps when a command changes (many times a minute), unlike a spline's
    jumps = (np.abs(np.diff(acc, axis=1)).max(axis=-1) > 0.2).sum(axis=1)
    assert np.all(jumps >= 5), jumps
    # and the flights stay near their start (the box turns commands back)
    off = np.hypot(pos[..., 0] - pos[:, :1, 0], pos[..., 1] - pos[:, :1, 1])
    assert off.max() < 30.0 + 3.0 * 12.0 * 1.1
    np.testing.assert_array_equal(sticks(t, np.random.default_rng(5), F)[0], pos)  # seeded


def test_sweep_kind_is_flown_but_not_in_the_default_mix():
    assert (
        "sweep" not in KINDS
        and ALL_KINDS[: len(KINDS)] == KINDS
        and {"sweep", "race", "stick", "agile"} <= set(ALL_KINDS)
    )
    sim = simulate_flights(3, duration=20.0, kinds=("sweep", "line"), vehicle="pointmass", seed=4)
    assert list(sim.kinds) == ["sweep", "line", "sweep"] and np.all(np.isfinite(sim.positions))


# ---------------------------------------------------------------- measurement models
def test_add_noise():
    rng = np.random.default_rng(7)
    p = np.zeros((5000, 3))
    q = add_noise(p, 0.3, rng)
    assert np.std(q) == pytest.approx(0.3, rel=0.03) and abs(np.mean(q)) < 0.01
    np.testing.assert_array_equal(p, 0.0)  # the input is not mutated


def test_add_outliers():
    rng = np.random.default_rng(8)
    p = rng.normal(0, 1, (4000, 3))
    keep = p.copy()
    q = add_outliers(p, 0.1, 5.0, rng)
    np.testing.assert_array_equal(p, keep)
    d = np.linalg.norm(q - p, axis=1)
    hit = d > 0
    np.testing.assert_allclose(d[hit], 5.0, rtol=1e-9)
    assert hit.mean() == pytest.approx(0.1, abs=0.015)
    dirs = (q - p)[hit] / 5.0
    assert np.abs(dirs.mean(axis=0)).max() < 0.1  # random directions


def test_drop_samples():
    rng = np.random.default_rng(9)
    idx = drop_samples(10_000, 0.3, rng)
    assert idx[0] == 0 and idx[-1] == 9999 and np.all(np.diff(idx) > 0)
    assert len(idx) / 10_000 == pytest.approx(0.7, abs=0.015)
    idx = drop_samples(20, 1.0, np.random.default_rng(0))
    np.testing.assert_array_equal(idx, [0, 19])
    assert len(drop_samples(20, 1.0, np.random.default_rng(0), keep_ends=False)) == 0
    assert len(drop_samples(0, 0.5, np.random.default_rng(0))) == 0


@pytest.mark.parametrize("jitter", [0.001, 0.004, 0.0049])
def test_jitter_times(jitter):
    t = np.arange(500) * 0.01
    keep = t.copy()
    j = jitter_times(t, jitter, np.random.default_rng(10))
    np.testing.assert_array_equal(t, keep)
    assert np.all(np.diff(j) > 0) and j[0] >= t[0] and j[-1] <= t[-1]
    assert np.abs(j - t).max() <= jitter
    assert np.abs(j - t).max() > 0.5 * jitter


def test_jitter_times_refuses_jitter_of_half_the_spacing():
    t = np.arange(500) * 0.01
    with pytest.raises(ValueError, match="jitter must be less than half the smallest sample spacing"):
        jitter_times(t, 0.005, np.random.default_rng(10))
