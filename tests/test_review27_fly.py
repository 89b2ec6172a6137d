"""The simulator's compiled loop (session 27): ``fly`` spent nearly all its time in the overhead of small NumPy
arrays (the demo's five 60 s flights took 16 s); the compiled loop flies the same equations, held here to the
NumPy loop, which stays as ``engine="numpy"``."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import ValidationError
from hybridtraj.physics import QuadrotorParams, design_gains, random_params
from hybridtraj.physics.control import ControllerGains, random_gains
from hybridtraj.physics.simulator import ENGINES, fly
from hybridtraj.synth import references


def _both(t, ref, prm, gains, **kw):
    return fly(t, ref, prm, gains, **kw), fly(t, ref, prm, gains, engine="numpy", **kw)


def _assert_same(a, b, rtol=1e-9):
    for name in ("positions", "velocities", "accelerations", "attitudes", "rates", "inputs"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        scale = max(1.0, float(np.abs(y).max()))
        np.testing.assert_allclose(x, y, rtol=0, atol=rtol * scale, err_msg=name)


@pytest.mark.parametrize("shape", ["agiles", "tours", "cruises"])
def test_the_compiled_loop_flies_as_the_numpy_loop(shape):
    """Random vehicles and gains, agile shapes that saturate tilt and collective, racing-like tours."""
    rng = np.random.default_rng(7)
    t = np.arange(801) * 0.01
    ref = getattr(references, shape)(t, rng, 6)
    prm = random_params(rng, 6)
    a, b = _both(t, ref, prm, random_gains(rng, prm))
    _assert_same(a, b)


def test_the_compiled_loop_substeps_and_interpolates_the_reference_as_the_numpy_loop():
    """A 10 Hz output with a 3 ms rate loop: 17 control and RK4 steps per sample, the reference
    interpolated between samples; one vehicle's parameters broadcast to the batch."""
    rng = np.random.default_rng(3)
    t = np.arange(41) * 0.1
    ref = references.circles(t, rng, 3)
    prm = QuadrotorParams(rate_time_constant=3e-3)
    gains = design_gains(prm.broadcast(3))
    a, b = _both(t, ref, prm, gains, substeps=2)
    _assert_same(a, b)
    assert np.all(np.isfinite(a.positions)) and np.abs(a.positions - ref[0]).max() < 1.0


def test_one_flight_one_sample_and_a_flight_of_a_batch():
    rng = np.random.default_rng(5)
    t = np.arange(201) * 0.01
    ref = references.infinities(t, rng, 4)
    prm = random_params(rng, 4)
    gains = random_gains(rng, prm)
    whole = fly(t, ref, prm, gains)
    one = fly(
        t,
        tuple(r[2:3] for r in ref),
        prm.select(np.array([2])),
        ControllerGains(*(v[2:3] for v in gains.__dict__.values())),
    )
    np.testing.assert_array_equal(one.positions[0], whole.positions[2])  # each flight is flown on its own
    a, b = _both(t[:1], tuple(r[:, :1] for r in ref), prm, gains)
    _assert_same(a, b)
    np.testing.assert_array_equal(a.positions[:, 0], ref[0][:, 0])


def test_an_unknown_engine_is_named():
    t = np.arange(3) * 0.01
    ref = references.circles(t, np.random.default_rng(0), 1)
    prm = QuadrotorParams().broadcast(1)
    with pytest.raises(ValidationError, match=r"engine must be one of 'compiled', 'numpy'; got 'fast'"):
        fly(t, ref, prm, design_gains(prm), engine="fast")
    assert ENGINES == ("compiled", "numpy")
