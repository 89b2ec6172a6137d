"""Measurement models, simulated flights, corrupted windows, calibration and the value types at their edges:
a clear error naming the argument, or the documented behaviour (each test fails on the code before its fix)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from hybridtraj import Predictor
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.blend import BlendedForecaster
from hybridtraj.calibration import fit_weights
from hybridtraj.evaluation import InputCorruption, evaluate, flight_windows
from hybridtraj.exceptions import ValidationError
from hybridtraj.physics import QuadrotorForecaster
from hybridtraj.synth import simulate_flights
from hybridtraj.synth.measurement import add_noise, add_outliers, drop_samples, jitter_times
from hybridtraj.types import Track


def _line(duration: float, rate: float = 100.0) -> Track:
    t = np.arange(0.0, duration, 1.0 / rate)
    return Track(t, np.column_stack([t, np.sin(t), 0 * t]))


def test_a_short_flight_is_skipped_with_jitter_too():
    assert len(flight_windows(_line(2.0), InputCorruption(jitter=0.01))[1]) == 0
    ev = evaluate(
        {"poly": PolynomialForecaster()}, [("a", _line(8.0)), ("b", _line(2.0))], InputCorruption(jitter=0.01)
    )
    assert ev.windows["a"] > 0 and ev.windows.get("b", 0) == 0


def test_a_drop_fraction_that_leaves_no_history_is_refused():
    with pytest.raises(ValidationError, match="drop_fraction must leave at least 2 of the 21 history samples"):
        flight_windows(_line(8.0), InputCorruption(drop_fraction=0.98))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda p, t, g: add_noise(p, -1.0, g), "noise_std must be a non-negative finite number"),
        (lambda p, t, g: add_noise(p, float("nan"), g), "noise_std must be a non-negative finite number"),
        (lambda p, t, g: add_outliers(p, 1.5, 5.0, g), r"fraction must be a probability in \[0, 1\]"),
        (lambda p, t, g: add_outliers(p, 0.5, -5.0, g), "distance must be a non-negative finite number"),
        (lambda p, t, g: drop_samples(10, float("nan"), g), "fraction must be a non-negative finite number"),
        (lambda p, t, g: jitter_times(t, -0.02, g), "jitter must be a non-negative finite number"),
    ],
)
def test_measurement_models_check_their_arguments(call, message):
    t = np.arange(10) * 0.1
    with pytest.raises(ValidationError, match=message):
        call(np.zeros((10, 3)), t, np.random.default_rng(0))


def test_simulated_tracks_check_their_arguments():
    sim = simulate_flights(2, duration=4.0, rate=50.0, seed=0)
    for kw, message in (
        ({"noise_std": -0.1}, "noise_std must be a non-negative finite number"),
        ({"jitter": float("nan")}, "jitter must be a non-negative finite number"),
        ({"drop_fraction": 1.5}, r"drop_fraction must be a share in \[0, 1\)"),
    ):
        with pytest.raises(ValidationError, match=message):
            sim.track(0, **kw)
    with pytest.raises(ValidationError, match="index must be an integer >= 0; got -1"):
        sim.track(-1)
    with pytest.raises(ValidationError, match=r"index must name one of the 2 flights \(0 to 1\); got 2"):
        sim.track(2)
    with pytest.raises(ValidationError, match="max_speed must be at least 0.3 m/s"):
        simulate_flights(1, duration=4.0, kinds=("line",), max_speed=0.29)


def test_calibration_target_is_a_share():
    with pytest.raises(ValidationError, match=r"target must be a coverage share in \(0, 1\); got 1.5"):
        fit_weights("ca", [("a", _line(8.0))], noise_levels=(0.05,), target=1.5)


@pytest.mark.parametrize("clone", [lambda v: pickle.loads(pickle.dumps(v)), copy.deepcopy])
def test_value_types_stay_read_only_when_copied(clone):
    tr = clone(Track(np.arange(3.0), np.zeros((3, 3))))
    t = np.arange(21) * 0.1
    f = clone(Predictor("cv").predict(t, np.column_stack([t, t, t])))
    for a in (tr.times, tr.positions, f.times, f.positions, f.velocities, f.position_cov):
        assert not a.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        tr.times[1] = -5.0


def test_a_blend_passes_the_frame_on_to_a_quadrotor():
    quad = QuadrotorForecaster()
    pred = Predictor(forecaster=BlendedForecaster(quad, Predictor("cv").forecaster))
    seen = []
    original = quad.set_frame
    quad.set_frame = lambda t, p: (seen.append(float(t[0])), original(t, p))[1]
    t = np.arange(25) * 0.1 + 100.0
    for ti in t:
        pred.update(ti, [ti, 0.0, 5.0])
        if pred.stream_length >= pred.min_samples:
            pred.forecast()
    assert seen and seen[-1] == pytest.approx(t[-1])


def test_the_dirty_input_report_compares_the_windows_of_its_clean_evaluation():
    from hybridtraj.baselines import KinematicForecaster
    from hybridtraj.evaluation import dirty_input_report

    flights = [("a", _line(12.0)), ("b", _line(10.0))]
    fcs = {"cv": KinematicForecaster("cv")}
    clean = evaluate(fcs, flights, InputCorruption(noise_std=0.05), stride=7, seed=3)
    lines = dirty_input_report(fcs, flights, clean)
    # the scenarios run on clean's windows and noise draws: its stride and seed, not defaults
    dirty = evaluate(fcs, flights, InputCorruption(noise_std=0.05, outlier_fraction=0.03), stride=7, seed=3)
    assert lines[1] == (
        f"3% outliers of 5 m at 0.05 m noise: cv {dirty.score('cv'):.3f} m "
        f"({dirty.score('cv') / clean.score('cv'):.3f}x)"
    )
    with pytest.raises(ValidationError, match=r"stride must be clean's \(7"):
        dirty_input_report(fcs, flights, clean, stride=5)
    with pytest.raises(ValidationError, match="clean must be an evaluation at 0.05 m of noise alone"):
        dirty_input_report(fcs, flights, evaluate(fcs, flights, InputCorruption(noise_std=0.2), stride=7))
    with pytest.raises(ValidationError, match=r"clean has no score for \['ca'\]"):
        dirty_input_report({"ca": KinematicForecaster("ca")}, flights, clean)


def test_simulate_flights_checks_seed_flown_and_duration():
    for bad, exc, said in (
        (dict(seed=-1), ValidationError, "seed must be an integer >= 0"),
        (dict(seed=1.5), TypeError, "seed must be an integer; got float"),
        (dict(seed=None), TypeError, "seed must be an integer"),
        (dict(flown="no"), ValidationError, "flown must be True or False"),
        (dict(duration=0.004), ValidationError, "duration must span at least one sample step"),
    ):
        with pytest.raises(exc, match=said):
            simulate_flights(3, kinds=("line",), **bad)


@pytest.mark.parametrize("kind", ["cv", "ct"])
def test_fit_weights_needs_windows_and_reaches_its_target(kind):
    """No window (a 10-sample track) gave weights of e^-3 and thousands of warnings; empty flights a bare
    ValueError. The scale returned is the bisection's upper end, whose coverage is at least the target
    (its middle gave 0.9471 for 0.95)."""
    with pytest.raises(ValidationError, match="needs flights long enough for one window"):
        fit_weights("cv", [("a", _line(0.1))], noise_levels=(0.05,))
    with pytest.raises(ValidationError, match="needs flights and noise levels"):
        fit_weights("cv", [], noise_levels=(0.05,))
    from hybridtraj.calibration import _collect, _coverage

    sim = simulate_flights(4, duration=20.0, seed=3, vehicle="pointmass")
    flights = [(str(sim.kinds[i]), sim.track(i)) for i in range(len(sim))]
    w = fit_weights(kind, flights, noise_levels=(0.05,))
    at05 = _collect(KinematicForecaster(kind, weights=(1.0, 1.0, 1.0, 1.0)), flights, 0.05, 0)
    assert _coverage(at05, w) >= 0.95


def test_calibration_ignores_a_kind_whose_flights_are_all_too_short():
    """A kind with no window made the coverage NaN, so the bisection ran down to e^-3 (weights ~20x too small)
    and warned that no scale reached the target."""
    import warnings

    alone = fit_weights("ca", [("a", _line(8.0))], noise_levels=(0.05,))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with_short = fit_weights("ca", [("a", _line(8.0)), ("b", _line(2.0))], noise_levels=(0.05,))
    np.testing.assert_allclose(with_short, alone, rtol=1e-12)


def test_calibration_target_may_be_a_numpy_float():
    """np.float32(0.9) was refused as not 'a coverage share in (0, 1)'."""
    w = fit_weights("ca", [("a", _line(8.0))], noise_levels=(0.05,), target=np.float32(0.9))
    assert all(np.isfinite(w))
    with pytest.raises(TypeError, match="target must be a coverage share, a real number in"):
        fit_weights("ca", [("a", _line(8.0))], noise_levels=(0.05,), target="0.9")


def test_calibration_reads_flights_given_as_a_generator_at_every_noise_level():
    """A generator was spent by the first noise level: the fit saw one level, the coverage bisection no
    flight (NaN), and the weights came out at e^-3 with a false "no scale reached" warning. A bare Track in
    place of a (kind, Track) pair failed with 'cannot unpack non-iterable Track object'."""
    import warnings

    flights = [("a", _line(8.0)), ("b", _line(9.0, rate=50.0))]
    as_list = fit_weights("ca", flights, noise_levels=(0.0, 0.05))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        as_gen = fit_weights("ca", (f for f in flights), noise_levels=(x for x in (0.0, 0.05)))
    np.testing.assert_allclose(as_gen, as_list, rtol=1e-12)
    with pytest.raises(TypeError, match=r"flights\[0\] must be a \(kind, Track\) pair; got Track"):
        fit_weights("ca", [_line(8.0)], noise_levels=(0.05,))


def test_corrupt_windows_names_an_rng_that_is_not_a_generator():
    """A seed given as rng failed inside with "'int' object has no attribute 'normal'" (and only when the
    corruption drew something)."""
    from hybridtraj.evaluation import corrupt_windows, make_windows

    tr = _line(5.0, rate=10.0)
    w = make_windows(tr.times, tr.positions)
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator .*; got int"):
        corrupt_windows(w, InputCorruption(noise_std=0.05), 42)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="got int"):
        corrupt_windows(w, InputCorruption(), 42)  # type: ignore[arg-type]
    out = corrupt_windows(w, InputCorruption(noise_std=0.05), np.random.default_rng(42))
    assert out.hist_p.shape == w.hist_p.shape


def test_the_calibration_command_answers_help_without_refitting(capsys, monkeypatch):
    """`python -m hybridtraj.calibration --help` started the refit (minutes) and printed weights."""
    import hybridtraj.synth as synth
    from hybridtraj.calibration import main

    monkeypatch.setattr(synth, "simulate_flights", lambda *a, **k: pytest.fail("the refit ran"))
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "usage: python -m hybridtraj.calibration" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["--noise", "0.1"])
    assert exc.value.code == 2
