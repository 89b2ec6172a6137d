"""Review 27 of the forecast uncertainty: the blend, the mixture of mirror images and ensemble members, the
kinematic weight fit. Edge inputs that gave NumPy's messages instead of naming the argument, and the per-step
coverage of the shipped default on the recorded flights (every step, not only the 1 s the issue names)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _helpers import per_step_coverage

from hybridtraj import Track, ValidationError
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.blend import BlendedForecaster, mixture
from hybridtraj.calibration import fit_weights
from hybridtraj.types import Forecast


def _line(n: int, dt: float = 0.1) -> Track:
    t = dt * np.arange(n)
    return Track(t, np.column_stack([t, 2 * t, 0 * t]))


# ---------------------------------------------------------------- mixture: inputs that do not fit
def _parts(k: int = 2, h: int = 4) -> tuple[list, list, list]:
    rng = np.random.default_rng(27)
    pos = [rng.normal(size=(h, 3)) for _ in range(k)]
    vel = [rng.normal(size=(h, 3)) for _ in range(k)]
    cov = [np.eye(3)[None].repeat(h, 0) * (i + 1) for i in range(k)]
    return pos, vel, cov


def test_mixture_names_a_forecast_at_other_points():
    """Positions, velocities or covariances of another shape raised NumPy's 'inhomogeneous shape' ValueError, or
    a covariance of the positions' shape (no 3x3) broadcast into a wrong answer's error."""
    pos, vel, cov = _parts()
    with pytest.raises(ValidationError, match=r"positions\[1\] must have shape \(4, 3\) to match positions\[0\]"):
        mixture([pos[0], pos[1][:3]], vel, cov)
    with pytest.raises(ValidationError, match=r"velocities\[0\] must have shape \(4, 3\)"):
        mixture(pos, [vel[0][0], vel[1]], cov)
    with pytest.raises(ValidationError, match=r"covs\[1\] must have shape \(4, 3, 3\)"):
        mixture(pos, vel, [cov[0], cov[1][:, 0]])
    with pytest.raises(ValidationError, match=r"positions\[0\] must have shape \(\.\.\., 3\)"):
        mixture([np.zeros((4, 2))] * 2, vel, cov)


def test_mixture_names_a_list_that_is_not_one_and_a_value_that_is_not_finite():
    """None or a generator for a list gave 'object of type ... has no len()'; a NaN position came back as a NaN
    mean and covariance without a word."""
    pos, vel, cov = _parts()
    with pytest.raises(TypeError, match="positions must be a list or tuple of per-forecast arrays; got None"):
        mixture(None, vel, cov)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="covs must be a list or tuple of per-forecast arrays; got generator"):
        mixture(pos, vel, (c for c in cov))  # type: ignore[arg-type]
    bad = pos[1].copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValidationError, match=r"positions\[1\] must be finite; got 1 NaN or inf"):
        mixture([pos[0], bad], vel, cov)
    inf = cov[0].copy()
    inf[1, 0, 0] = np.inf
    with pytest.raises(ValidationError, match=r"covs\[0\] must be finite"):
        mixture(pos, vel, [inf, cov[1]])


def test_mixture_still_takes_none_covariances_arrays_and_nested_lists():
    pos, vel, cov = _parts()
    m, v, c = mixture(pos, vel, [cov[0], None])
    assert c is None and np.allclose(m, (pos[0] + pos[1]) / 2) and np.allclose(v, (vel[0] + vel[1]) / 2)
    m2, _, c2 = mixture(np.stack(pos), np.stack(vel), cov)
    d = (pos[0] - pos[1]) / 2
    assert c2 is not None and np.allclose(m2, m)
    assert np.allclose(c2, (cov[0] + cov[1]) / 2 + d[:, :, None] * d[:, None, :])
    m3, _, c3 = mixture([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [np.eye(3).tolist()])
    assert c3 is not None and m3.shape == (3,) and np.allclose(c3, np.eye(3))


# ---------------------------------------------------------------- blend: which member lacks a covariance
class _NoCov:
    name = "nocov"
    min_samples = 2

    def predict(self, t, p, ft):  # noqa: ANN001, ANN201
        ft = np.asarray(ft, dtype=float)
        return Forecast(ft, np.zeros(ft.shape + (3,)), np.zeros(ft.shape + (3,)), None, self.name)


def test_blend_names_the_member_without_a_covariance():
    """'both forecasters of a blend must return a position covariance' did not say which of the two gave none."""
    t = 0.1 * np.arange(21)[None]
    p = np.column_stack([t[0], 0 * t[0], 0 * t[0]])[None]
    fut = t[:, -1:] + 0.1 * np.arange(1, 11)
    cv = KinematicForecaster("cv")
    with pytest.raises(ValidationError, match="primary must return a position covariance; 'nocov' returned none"):
        BlendedForecaster(_NoCov(), cv).predict(t, p, fut)
    with pytest.raises(ValidationError, match="fallback must return a position covariance; 'nocov' returned none"):
        BlendedForecaster(cv, _NoCov(), anchor=True).predict(t, p, fut)


# ---------------------------------------------------------------- fit_weights: arguments that are not sequences
def test_fit_weights_names_flights_or_noise_levels_that_are_no_sequence():
    """None or a number for flights or noise_levels gave "'NoneType' object is not iterable"; a string of noise
    levels was read character by character ('noise_levels[0] ... got str '0'')."""
    flights = [("a", _line(40))]
    with pytest.raises(TypeError, match=r"flights must be a sequence of \(kind, Track\) pairs; got None"):
        fit_weights("cv", None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"flights must be a sequence of \(kind, Track\) pairs; got str"):
        fit_weights("cv", "flights")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"noise_levels must be a sequence of noise levels \(m\).*got float 0.1"):
        fit_weights("cv", flights, noise_levels=0.1)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"noise_levels must be a sequence of noise levels \(m\).*got str '0.1'"):
        fit_weights("cv", flights, noise_levels="0.1")  # type: ignore[arg-type]


# ---------------------------------------------------------------- per-step coverage on the recorded flights
def test_default_ellipsoid_holds_at_every_step_on_the_dev_flights(flights_dir: Path):
    """The 95% ellipsoid of ``Predictor.load()`` at each of the 10 steps, not only at 1 s, holds the truth in
    93-99.5% of windows (family mean) noise-free and at 0.2 m (measured 95.1-97.8% / 95.9-97.0%): a
    covariance of the wrong step, or one that stops growing, would leave early or late steps far off."""
    from hybridtraj import Predictor

    files = sorted(flights_dir.glob("*.csv"))
    if not files:
        pytest.skip("no recorded flights")
    fc = Predictor.load().forecaster
    for sigma in (0.0, 0.2):
        per_step = per_step_coverage(fc, files, sigma)
        assert per_step.shape == (10,)
        assert np.all((per_step >= 0.93) & (per_step <= 0.995)), (sigma, np.round(100 * per_step, 1))
