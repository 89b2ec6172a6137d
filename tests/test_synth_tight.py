"""The ``tight`` kind: sustained 1-3 g turns, and the racer's envelope the point mass flies them with."""

from __future__ import annotations

import numpy as np

from hybridtraj.synth import simulate_flights
from hybridtraj.synth.references import agiles, tights, turns
from hybridtraj.synth.vehicle import G, racer_params, random_params


def test_tight_turns_reach_their_peaks_in_near_level_planes():
    t = np.arange(0, 30, 0.01)
    pos, vel, acc = tights(t, np.random.default_rng(11), 40)
    amag = np.linalg.norm(acc, axis=-1)
    peak = amag.max(axis=1)
    assert np.all(peak >= 10.0 * 0.99) and np.all(peak <= 30.0 * 1.02)
    circle = np.ptp(amag, axis=1) < 1e-9
    assert 8 <= circle.sum() <= 32  # about half circles, half figure-eights
    # planar: the plane's normal (v x a on a circle) within 30 degrees of vertical, either way up
    n = np.cross(vel[circle], acc[circle])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    assert np.all(np.abs(n[..., 2]) >= np.cos(np.deg2rad(30.0)) - 1e-9)
    assert np.abs(n[..., 2]).min() < np.cos(np.deg2rad(15.0))  # and not all of them level
    # far past the agile shapes of the same draw sizes (3-15 m/s^2)
    agile_peak = np.linalg.norm(agiles(t, np.random.default_rng(11), 40)[2], axis=-1).max(axis=1)
    assert np.median(peak) > 1.5 * np.median(agile_peak)


def test_racer_envelope_flies_a_3g_level_turn_that_the_ordinary_one_cannot():
    rng = np.random.default_rng(2)
    racer, ordinary = racer_params(rng, 500), random_params(rng, 500)

    def level_limit(p):  # horizontal specific thrust at a level hover's collective (g)
        return np.minimum(G * np.tan(p.max_tilt), G * np.sqrt(np.maximum(p.thrust_to_weight**2 - 1.0, 0.0)))

    assert level_limit(racer).min() >= 1.7 * G  # g tan(60 degrees) = 1.73 g, the lowest draw
    assert np.mean(level_limit(racer) >= 3.0 * G) > 0.35  # tilt above 71.6 degrees: 3 g and more
    assert level_limit(ordinary).max() < 1.5 * G  # tilt 55 degrees at most: 1.43 g


def test_tight_flights_are_flown_with_the_racer_envelope_and_sustain_their_turns():
    sim = simulate_flights(12, duration=20.0, kinds=("agile", "tight"), vehicle="pointmass", seed=5)
    tight = sim.kinds == "tight"
    prm = sim.params
    assert np.all(prm.thrust_to_weight[tight] >= 4.0) and np.all(prm.thrust_to_weight[~tight] <= 3.5)
    assert np.all(prm.max_tilt[tight] >= np.deg2rad(60.0)) and np.all(prm.max_tilt[~tight] <= np.deg2rad(55.0))
    # flown, not only drawn: the tight flights' median |a| over 1-19 s is past anything the agile ones sustain
    amag = np.linalg.norm(sim.accelerations[:, 100:1900], axis=-1)
    assert np.median(amag[tight]) > 10.0 and np.median(amag[tight]) > 1.5 * np.median(amag[~tight])
    assert np.all(np.isfinite(sim.positions))
    # seeded: the same draw again
    again = simulate_flights(12, duration=20.0, kinds=("agile", "tight"), vehicle="pointmass", seed=5)
    np.testing.assert_array_equal(again.positions, sim.positions)


def test_turns_are_the_tight_turns_up_to_2g_and_fly_with_the_racer_envelope():
    t = np.arange(0, 30, 0.01)
    pos, vel, acc = turns(t, np.random.default_rng(11), 40)
    peak = np.linalg.norm(acc, axis=-1).max(axis=1)
    assert np.all(peak >= 10.0 * 0.99) and np.all(peak <= 20.0 * 1.02)
    assert peak.max() > 17.0  # the range is used, not only its low end
    # the same shapes and planes as the tight turns of the same draw, only slower
    tpos = tights(t, np.random.default_rng(11), 40)[0]
    np.testing.assert_allclose(pos[:, 0], tpos[:, 0])  # same centres and phases at t = 0
    sim = simulate_flights(8, duration=10.0, kinds=("agile", "turn"), vehicle="pointmass", seed=3)
    turn = sim.kinds == "turn"
    assert np.all(sim.params.max_tilt[turn] >= np.deg2rad(60.0))
    assert np.all(sim.params.max_tilt[~turn] <= np.deg2rad(55.0))
