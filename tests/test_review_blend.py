"""Review of the composite forecasters, the Forecast type and the baselines: arguments refused by name,
member forecasts held to the times asked for."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Forecast, Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.blend import BlendedForecaster, EnsembleForecaster, MirrorAveragedForecaster, mixture


class Fixed:
    """Holds the last position, with a unit covariance."""

    min_samples = 2
    name = "fixed"

    def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
        B, H = future_times.shape
        pos = np.broadcast_to(positions[:, -1:], (B, H, 3)).copy()
        return Forecast(future_times, pos, np.zeros((B, H, 3)), np.broadcast_to(np.eye(3), (B, H, 3, 3)).copy(), "f")


class OwnGrid(Fixed):
    """Ignores the future times it is given: forecasts on its own 0.5 s grid."""

    name = "own"

    def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
        f = super().predict(times, positions, future_times)
        H = future_times.shape[1]
        return Forecast(times[:, -1:] + 0.5 * np.arange(1, H + 1), f.positions, f.velocities, f.position_cov, "own")


class FirstRowOnly(Fixed):
    """Returns a single forecast (of the first history) for a batch."""

    name = "single"

    def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
        f = super().predict(times, positions, future_times)
        return f[0]


def _hist(B: int = 3):
    t = np.tile(np.arange(21) * 0.1, (B, 1))
    p = np.random.default_rng(0).normal(size=(B, 21, 3))
    return t, p, t[:, -1:] + 0.1 * np.arange(1, 11)


COMPOSITES = [
    lambda **kw: BlendedForecaster(Fixed(), Fixed(), **kw),
    lambda **kw: MirrorAveragedForecaster(Fixed(), **kw),
    lambda **kw: EnsembleForecaster([Fixed(), Fixed()], **kw),
]


@pytest.mark.parametrize("make", COMPOSITES)
@pytest.mark.parametrize("name, exc", [("", ValidationError), (None, TypeError), (5, TypeError), (b"x", TypeError)])
def test_composite_name_must_be_a_non_empty_string(make, name, exc):
    """An empty or non-string name was accepted, to fail at the first forecast as 'method' (or, through the
    ensemble's fast path, to be the method of every forecast)."""
    with pytest.raises(exc, match="name must be a non-empty string; got"):
        make(name=name)


def test_ensemble_fast_path_never_carries_a_bad_name():
    fc = Predictor.load().forecaster
    assert hasattr(fc, "_predict_arrays")
    with pytest.raises(ValidationError, match="name must be a non-empty string"):
        EnsembleForecaster([fc, fc], name="")


@pytest.mark.parametrize("value", ["no", None, 1, 0.0])
def test_shared_frontend_must_be_a_bool(value):
    """shared_frontend went through bool(): "no" was True."""
    with pytest.raises(ValidationError, match=r"shared_frontend must be True or False; got"):
        BlendedForecaster(Fixed(), Fixed(), shared_frontend=value)


@pytest.mark.parametrize("mirrors", [5, None, [["y"]], {"y"}])
def test_mirrors_that_are_no_sequence_of_names_are_refused_by_name(mirrors):
    with pytest.raises(ValidationError, match="mirrors must be distinct names from"):
        MirrorAveragedForecaster(Fixed(), mirrors)


@pytest.mark.parametrize("member", [OwnGrid, FirstRowOnly])
@pytest.mark.parametrize(
    "make, who",
    [
        (lambda m: BlendedForecaster(Fixed(), m), "fallback"),
        (lambda m: BlendedForecaster(m, Fixed(), anchor=True), "primary"),
        (lambda m: EnsembleForecaster([Fixed(), m]), r"forecasters\[1\]"),
        (lambda m: MirrorAveragedForecaster(m), "forecaster"),
    ],
)
def test_a_member_forecast_at_other_times_is_refused(member, make, who):
    """A member's forecast at other times (or of one history for a batch) was mixed point by point with the
    others' and labelled with the times asked for (the blend broadcast one history's forecast to every row;
    the mirror average returned the member's times, or a single forecast for a batch)."""
    t, p, fut = _hist()
    with pytest.raises(ValidationError, match=rf"{who} must forecast at the future_times it is given"):
        make(member()).predict(t, p, fut)


def test_members_at_the_times_asked_still_mix():
    t, p, fut = _hist()
    for fc in (BlendedForecaster(Fixed(), Fixed()), EnsembleForecaster([Fixed(), Fixed()])):
        np.testing.assert_array_equal(fc.predict(t, p, fut).times, fut)
    np.testing.assert_array_equal(MirrorAveragedForecaster(Fixed()).predict(t, p, fut).times, fut)


def test_mixture_refuses_lists_that_do_not_pair_up():
    """mixture([], [], []) returned NaNs; one covariance for two positions was averaged as if for both."""
    with pytest.raises(ValidationError, match="mixture needs one velocity and one covariance"):
        mixture([], [], [])
    with pytest.raises(ValidationError, match="got 2 positions, 2 velocities and 1 covariances"):
        mixture([np.zeros(3), np.ones(3)], [np.zeros(3)] * 2, [np.eye(3)])


class _NeedsTwoSeconds(KinematicForecaster):
    min_history = 2  # an int: seconds, as the Predictor reads it


@pytest.mark.parametrize(
    "wrap",
    [
        lambda f: BlendedForecaster(f, KinematicForecaster("cv")),
        lambda f: MirrorAveragedForecaster(f),
        lambda f: EnsembleForecaster([KinematicForecaster("cv"), f]),
    ],
)
def test_an_integer_min_history_reaches_through_the_composites(wrap):
    """needed_history counted floats only: a member's min_history = 2 vanished inside a composite, so the
    Predictor took history=1 s for it (it refuses that for the member alone)."""
    inner = _NeedsTwoSeconds("cv")
    with pytest.raises(ValidationError, match="history must cover the 2 s"):
        Predictor(forecaster=inner, history=1.0)
    fc = wrap(inner)
    assert fc.min_history == 2.0
    with pytest.raises(ValidationError, match="history must cover the 2 s"):
        Predictor(forecaster=fc, history=1.0)


@pytest.mark.parametrize(
    "weights", [{1.158, 0.292, 1.014, 0.272}, frozenset({1.0, 2.0, 3.0, 4.0}), {1: 0, 2: 0, 3: 0, 4: 0}]
)
def test_unordered_weights_are_refused(weights):
    """A set of four weights was taken in hash order: {1.158, 0.292, 1.014, 0.272} became
    (0.272, 1.158, 0.292, 1.014), each weight on another part."""
    with pytest.raises(ValidationError, match="weights must be four finite non-negative numbers; got"):
        KinematicForecaster("cv", weights=weights)
    np.testing.assert_array_equal(KinematicForecaster("cv", weights=np.array([1.0, 2, 3, 4])).weights, (1, 2, 3, 4))


def test_forecast_time_errors_speak_of_forecast_times():
    """A Forecast's bad times were told to 'drop or repair that sample' / 'sort the samples'."""
    z = np.zeros((3, 3))
    with pytest.raises(ValidationError, match=r"times must be finite; .*\(forecast times must be finite\)"):
        Forecast([0.0, np.nan, 2.0], z, z, None, "m")
    with pytest.raises(ValidationError, match=r"times must be strictly increasing; got repeated .*sort them$"):
        Forecast([0.0, 1.0, 1.0], z, z, None, "m")
