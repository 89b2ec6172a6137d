"""Review of the simulated flights and the training windows: arguments that got through silently or
crashed with a bare exception, files that load_flights refused or read wrong, and docstrings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.exceptions import ValidationError
from hybridtraj.learned.dataset import build_windows, check_sampling, split_flights
from hybridtraj.learned.flights_file import load_flights, save_flights
from hybridtraj.synth import (
    add_noise,
    add_outliers,
    drop_samples,
    jitter_times,
    random_params,
    references,
    simulate_flights,
)


@pytest.fixture(scope="module")
def sim():
    return simulate_flights(4, duration=6.0, rate=10.0, vehicle="pointmass", seed=0)


# ---------------------------------------------------------------- split_flights
@pytest.mark.parametrize(
    "fractions, match",
    [
        ((0.8, 0.9), "train \\+ validation at most 1"),  # was: an empty training set
        ((0.8, 1.5), r"fractions\[1\] must be a share in \[0, 1\]; got 1.5"),
        ((float("nan"), 0.1), r"fractions\[0\] must be a non-negative finite number; got nan"),  # was: bare ValueError
        ((-0.5, 0.1), r"fractions\[0\] must be a non-negative finite number"),
        ((0.8,), "fractions must be the \\(train, validation\\) shares"),
    ],
)
def test_split_flights_refuses_fractions_that_are_no_split(fractions, match):
    with pytest.raises(ValidationError, match=match):
        split_flights(10, fractions)


def test_split_flights_needs_a_seed_that_reproduces_it():
    """seed=None drew another split on every call; a negative seed crashed in numpy."""
    with pytest.raises(TypeError, match="seed must be an integer; got None"):
        split_flights(10, seed=None)
    with pytest.raises(ValidationError, match="seed must be an integer >= 0; got -1"):
        split_flights(10, seed=-1)
    with pytest.raises(TypeError, match="n must be an integer; got float 10.0"):
        split_flights(10.0)
    tr, va, te = split_flights(10, (0.8, 0.1), seed=3)  # the default split, unchanged
    assert (len(tr), len(va), len(te)) == (8, 1, 1)


# ---------------------------------------------------------------- check_sampling
@pytest.mark.parametrize("duration", [float("nan"), float("inf")])
def test_check_sampling_names_a_duration_that_is_no_number(duration):
    """NaN raised numpy's 'cannot convert float NaN to integer', infinity an OverflowError."""
    with pytest.raises(ValidationError, match="duration must be a positive finite number"):
        check_sampling(100.0, duration)


# ---------------------------------------------------------------- build_windows
@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(chunk=-1), ValidationError, "chunk must be an integer >= 1; got -1"),  # was: uninitialised x
        (dict(chunk=0), ValidationError, "chunk must be an integer >= 1; got 0"),  # was: range() arg 3
        (dict(flights=np.array([True, False, True, False])), ValidationError, "not a mask"),  # ids misaligned
        (dict(flights=np.array([-1])), ValidationError, r"indices of the 4 flights \(0 to 3\); got -1"),
        (dict(flights=np.array([7])), ValidationError, r"indices of the 4 flights \(0 to 3\); got 7"),
        (dict(flights=np.array([0, 0])), ValidationError, "each flight once"),
        (dict(flights=np.array([0.0, 1.0])), ValidationError, "flight indices"),
        (dict(flights=np.array([], dtype=int)), ValidationError, "at least one flight"),
        (dict(max_noise=-1.0), ValidationError, "max_noise must be a non-negative finite number; got -1.0"),
        (dict(max_noise=float("nan")), ValidationError, "max_noise must be a non-negative finite number"),
        (dict(max_truth_jitter=float("nan")), ValidationError, "max_truth_jitter must be a non-negative finite"),
        (dict(stamp_error_share="a"), TypeError, "stamp_error_share must be a real number; got str 'a'"),
        (dict(stamp_error_share=1.5), ValidationError, r"stamp_error_share must be a share in \[0, 1\]; got 1.5"),
        (dict(zero_noise_share=2.0), ValidationError, r"zero_noise_share must be a share in \[0, 1\]; got 2.0"),
        (dict(quantised_share=-0.1), ValidationError, "quantised_share must be a non-negative"),
        (dict(yaw="no"), ValidationError, "yaw must be True or False; got str 'no'"),
        (dict(kind="velx"), ValueError, "kind must be one of"),
        (dict(baseline="x"), ValueError, "baseline must be 'cv', 'ct' or 'quadrotor'; got 'x'"),
    ],
)
def test_build_windows_refuses_bad_arguments_before_any_work(sim, monkeypatch, kw, exc, match):
    import hybridtraj.learned.dataset as ds

    def no_work(*a, **k):
        raise AssertionError("the arguments were not checked before the work")

    monkeypatch.setattr(ds, "window_features", no_work)
    args = dict(flights=np.array([0, 1]), kind="vel")
    args.update(kw)
    flights, kind = args.pop("flights"), args.pop("kind")
    with pytest.raises(exc, match=match):
        build_windows(sim, flights, KalmanFrontEnd(), kind, **args)


def test_build_windows_takes_a_list_of_flights(sim):
    ws = build_windows(sim, [1, 3], KalmanFrontEnd(), "vel", stride=4)
    assert set(ws.flight.tolist()) == {1, 3} and ws.flight.shape == (len(ws),) and np.isfinite(ws.x).all()


# ---------------------------------------------------------------- measurement models and tracks
def test_measurement_models_name_an_rng_that_is_not_a_generator(sim):
    """An int seed for ``rng`` raised AttributeError: 'int' object has no attribute 'normal'."""
    p = np.zeros((5, 3))
    for call in (
        lambda: add_noise(p, 0.1, 42),
        lambda: add_outliers(p, 0.5, 1.0, 42),
        lambda: drop_samples(5, 0.5, 42),
        lambda: jitter_times(np.arange(5.0), 0.1, 42),
        lambda: sim.track(0, noise_std=0.1, rng=42),
    ):
        with pytest.raises(TypeError, match="rng must be a numpy.random.Generator.*got int 42"):
            call()


def test_drop_samples_names_a_bad_count():
    rng = np.random.default_rng(0)
    with pytest.raises(ValidationError, match="n must be an integer >= 0; got -1"):
        drop_samples(-1, 0.1, rng)  # was: numpy's 'negative dimensions are not allowed'
    with pytest.raises(TypeError, match="n must be an integer; got float 2.5"):
        drop_samples(2.5, 0.1, rng)


def test_jitter_times_names_times_that_are_no_time_axis():
    rng = np.random.default_rng(0)
    with pytest.raises(ValidationError, match="times must be a 1-D array"):
        jitter_times(np.array([]), 0.01, rng)  # was: IndexError
    with pytest.raises(ValidationError, match="times must be strictly increasing; got decreasing"):
        jitter_times(np.array([0.3, 0.2, 0.1]), 0.01, rng)  # was: 'half the smallest spacing (-0.05 s)'
    with pytest.raises(ValidationError, match="times must be strictly increasing; got repeated"):
        jitter_times(np.array([0.0, 0.1, 0.1]), 0.0, rng)  # was: jitter 0 refused
    assert jitter_times(np.array([0.0]), 0.5, rng).shape == (1,)


# ---------------------------------------------------------------- flights files
def test_save_flights_refuses_a_seed_that_load_flights_refuses(sim, tmp_path):
    """seed=None or -1 wrote a file that load_flights then refused; a numpy integer crashed in json."""
    with pytest.raises(TypeError, match="seed must be an integer; got None"):
        save_flights(sim, tmp_path / "a.npz", None)
    with pytest.raises(ValidationError, match="seed must be an integer >= 0; got -1"):
        save_flights(sim, tmp_path / "b.npz", -1)
    with pytest.raises(ValidationError, match="flown must be True or False; got str 'no'"):
        save_flights(sim, tmp_path / "c.npz", 0, flown="no")
    assert not list(tmp_path.iterdir())  # nothing written
    p = save_flights(sim, tmp_path / "d.npz", np.int64(3))
    with np.load(p, allow_pickle=False) as z:
        assert json.loads(z["metadata"].tobytes())["seed"] == 3
    assert load_flights(p).positions.shape == sim.positions.shape


def test_load_flights_refuses_a_quadrotor_file_without_its_parameters(tmp_path):
    """The quadrotor's missing parameters were silently QuadrotorParams' defaults (mass 1 kg, ...)."""
    quad = simulate_flights(3, duration=4.0, rate=10.0, vehicle="quadrotor", seed=0)
    p = save_flights(quad, tmp_path / "q.npz", 0)
    with np.load(p, allow_pickle=False) as z:
        arrays = dict(z)
    assert load_flights(p).params.batch == 3
    np.savez(tmp_path / "no_mass.npz", **{k: v for k, v in arrays.items() if k != "param_mass"})
    with pytest.raises(ValidationError, match="no_mass.npz: the quadrotor flights' parameters .*missing param_mass"):
        load_flights(tmp_path / "no_mass.npz")
    np.savez(tmp_path / "none.npz", **{k: v for k, v in arrays.items() if not k.startswith("param_")})
    with pytest.raises(ValidationError, match="missing param_mass, param_drag_xy"):
        load_flights(tmp_path / "none.npz")


def test_load_flights_refuses_non_finite_parameters(sim, tmp_path):
    p = save_flights(sim, tmp_path / "pm.npz", 0)
    with np.load(p, allow_pickle=False) as z:
        arrays = dict(z)
    arrays["param_tau"] = arrays["param_tau"].copy()
    arrays["param_tau"][2] = np.nan
    np.savez(tmp_path / "nan.npz", **arrays)
    with pytest.raises(ValidationError, match="nan.npz: param_tau must be finite; got nan for flight 2"):
        load_flights(tmp_path / "nan.npz")


def test_load_flights_says_a_directory_is_one(tmp_path):
    with pytest.raises(ValidationError, match="a directory"):
        load_flights(tmp_path)


# ---------------------------------------------------------------- docstrings
def test_cruises_is_exported_by_the_references_module():
    assert "cruises" in references.__all__
    assert all(hasattr(references, name) for name in references.__all__)


def test_the_point_mass_parameters_are_the_seeds_first_draws():
    """As simulate_flights' docstring now says (it said both vehicles draw theirs after the references)."""
    s = simulate_flights(4, duration=2.0, rate=10.0, vehicle="pointmass", seed=7)
    assert np.array_equal(s.params.tau, random_params(np.random.default_rng(7), 4).tau)
    import hybridtraj.synth.flights as fl

    assert "The point mass's parameters are drawn first" in (fl.simulate_flights.__doc__ or "")
