"""Constant-velocity, constant-acceleration and coordinated-turn forecasters behind the Kalman front end.

All three filter each history with :class:`~hybridtraj.estimators.KalmanFrontEnd` (a constant-acceleration
filter by default) and extrapolate the filtered state at the last sample:

    cv:  p(t + tau) = p + v tau
    ca:  p(t + tau) = p + v tau + a tau^2 / 2
    ct:  v turned at the rate omega = v x a / |v|^2 at constant speed (:mod:`~hybridtraj.baselines.turn`)

The covariance of a forecast point is a weighted sum of four parts:

    w0 J P J^T I          the filter's state covariance mapped through the extrapolation
    w1 q tau^5 / 20 I     the future jerk of the white-noise-jerk model (q: the density chosen for
                          that history, so an agile history gets a wide cone, a steady one a narrow one;
                          behind a constant-velocity front end, the white-noise acceleration's q tau^3 / 3)
    w2 u u^T              cv: the acceleration it ignores, u = a tau^2 / 2 (along a, so the cone
                          stretches in the direction the vehicle is turning); ct: the turn it makes,
                          u = its forecast less cv's (the turn may end, or tighten)
    w3 P_aa tau^4 / 4 I   cv and ct: the uncertainty of that acceleration

(I the 3x3 identity; every part turns with the frame, so the forecast is rotation-equivariant.)

With all weights 1 this is the model's own figure. The default weights were fitted on the project's
simulated flights (Gaussian likelihood of the forecast errors, then one common factor so that the 95%
ellipsoid 1 s ahead holds 95% of simulated truths at 0.05 m noise), behind the front end of the project's
first release. ``python -m hybridtraj.calibration`` refits them behind today's front end and simulator and
prints other values (cv 1.208, 0.208, 1.350, 0.137; ca 0.562, 0, 0, 0); the shipped ones are kept, as the
learned default's cv-anchored covariance was calibrated with them and their coverage on the dev flights
holds (cv 97.7%, ca 95.9% at 0.05 m). The ct weights were fitted the same way behind today's front end,
on :func:`hybridtraj.calibration.calibration_flights` (the shipped learned model's training mix, with its
few centimetres of truth jitter, as the recorded "noise-free" tracks carry; ``python -m hybridtraj.calibration``
prints them). Until 2026-12-25 they were fitted on the cv / ca flights, without jitter: (0.696, 0.329, 0, 0.255),
whose 95% ellipsoid held the truth in 82-85% of the dev flights' windows in the first 0.4 s and 81-88% at every
step at 0.2 m of noise (now 87-91% / 95-97% / 91-95% at 0 / 0.05 / 0.2 m over the ten steps). None of the
recorded dev flights took part in a fit.
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray, check_choice, check_future_times, describe
from ..estimators.frontend import KalmanFrontEnd
from ..exceptions import ValidationError
from ..types import Forecast
from .turn import turn_extrapolate, turn_rate

__all__ = ["KinematicForecaster", "VarianceParts", "DEFAULT_WEIGHTS", "CA_MIN_OUTLIER", "default_frontend"]

#: Weights (w0, w1, w2, w3) of the variance parts, fitted on simulated flights (see module docstring).
DEFAULT_WEIGHTS: dict[str, tuple[float, float, float, float]] = {
    "cv": (1.158, 0.292, 1.014, 0.272),
    "ca": (0.714, 0.110, 0.0, 0.0),
    "ct": (1.117, 0.031, 0.336, 0.428),
}

#: The kinds of :class:`KinematicForecaster`.
KINDS = ("cv", "ca", "ct")


@dataclass(frozen=True)
class VarianceParts:
    """The unweighted parts of the forecast covariance: isotropic variances ``state``, ``jerk`` and
    ``acceleration_uncertainty`` (B, H), and the ignored-acceleration displacement ``u`` (B, H, 3)."""

    state: FloatArray
    jerk: FloatArray
    u: FloatArray
    acceleration_uncertainty: FloatArray

    def isotropic(self, weights: tuple[float, float, float, float]) -> FloatArray:
        """The isotropic variance w0 state + w1 jerk + w3 acceleration_uncertainty, (B, H)."""
        w0, w1, _, w3 = weights
        return w0 * self.state + w1 * self.jerk + w3 * self.acceleration_uncertainty

    def combine(self, weights: tuple[float, float, float, float]) -> FloatArray:
        """The covariance (B, H, 3, 3): isotropic part times I plus w2 u u^T."""
        iso = np.maximum(self.isotropic(weights), 1e-12)
        return iso[..., None, None] * np.eye(3) + weights[2] * self.u[..., :, None] * self.u[..., None, :]

    def mahalanobis(self, e: FloatArray, weights: tuple[float, float, float, float]) -> tuple[FloatArray, FloatArray]:
        """e^T C^-1 e and log det C for errors e (B, H, 3), in closed form (Sherman-Morrison)."""
        a = np.maximum(self.isotropic(weights), 1e-12)
        b = weights[2]
        uu = np.sum(self.u * self.u, axis=-1)
        ue = np.sum(self.u * e, axis=-1)
        ee = np.sum(e * e, axis=-1)
        m = (ee - b * ue * ue / (a + b * uu)) / a
        logdet = 2.0 * np.log(a) + np.log(a + b * uu)
        return m, logdet


#: ``min_outlier`` of the "ca" method's default front end (m; the front end's own default is 1 m). A glitch
#: shorter than min_outlier is followed, and constant-acceleration extrapolation amplifies the acceleration it
#: leaves: at 100 Hz with 1 mm of noise one sample 0.5 m off gave "ca" a mean error 1 s ahead of 39 m over the
#: 2 s after it (at most 1,327 m; 0.45 m with 0, as without the glitch; ``benchmarks/stream_glitch.py``). On
#: the recorded dev flights 0 is also a little better at every noise level (README, Results). "cv" keeps 1 m:
#: there 0 costs the PX4-Gazebo flights' stamp errors, which are better followed than rejected.
CA_MIN_OUTLIER = 0.0


def default_frontend(kind: str, noise_std: float | None = None, max_gap: float = 1.0) -> KalmanFrontEnd:
    """The front end a ``kind`` ("cv", "ca" or "ct") forecaster gets by default (see :data:`CA_MIN_OUTLIER`)."""
    if kind == "ca":
        return KalmanFrontEnd(noise_std=noise_std, max_gap=max_gap, min_outlier=CA_MIN_OUTLIER)
    return KalmanFrontEnd(noise_std=noise_std, max_gap=max_gap)


def _weights(weights: Any) -> tuple[float, ...]:
    """``weights`` as four finite non-negative floats in order (a sequence or an array, not a set), or a
    ValidationError that says what arrived."""
    got = repr(weights)[:120] if isinstance(weights, (list, tuple)) else describe(weights)
    bad = ValidationError(f"weights must be four finite non-negative numbers; got {got}")
    # a set or a mapping has no order: its four numbers would land on the parts in hash order
    if isinstance(weights, (str, bytes, AbstractSet, Mapping)) or not hasattr(weights, "__iter__"):
        raise bad
    try:
        w = tuple(float(x) for x in weights)
    except (TypeError, ValueError):
        raise bad from None
    if len(w) != 4 or not all(np.isfinite(x) and x >= 0 for x in w):
        raise bad
    return w


class KinematicForecaster:
    """Extrapolate the Kalman front end's last state at constant velocity, acceleration or turn rate.

    Parameters
    ----------
    kind : {"cv", "ca", "ct"}
        Constant velocity, constant acceleration, or the coordinated turn (the velocity turned at the rate
        its acceleration across it gives, at constant speed; :mod:`~hybridtraj.baselines.turn`).
    frontend : KalmanFrontEnd or None
        The filter; by default a constant-acceleration filter that estimates the noise itself, for "ca" one
        that rejects an outlier of any size (``min_outlier=0``, :data:`CA_MIN_OUTLIER`).
    weights : tuple of 4 floats or None
        Weights of the variance parts (see the module docstring); None takes ``DEFAULT_WEIGHTS``.
    """

    kind: str
    frontend: KalmanFrontEnd
    weights: tuple[float, float, float, float]

    def __init__(
        self,
        kind: str = "cv",
        frontend: KalmanFrontEnd | None = None,
        weights: tuple[float, float, float, float] | None = None,
    ) -> None:
        object.__setattr__(self, "kind", check_choice("kind", kind, KINDS))
        if frontend is not None and not isinstance(frontend, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {type(frontend).__name__}")
        # frontend and weights are checked on every assignment (__setattr__), here and after construction
        self.frontend = frontend if frontend is not None else default_frontend(kind)
        self._check_frontend()
        self.weights = DEFAULT_WEIGHTS[kind] if weights is None else weights
        self.name = kind

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "kind":
            raise AttributeError(
                "kind is fixed when a KinematicForecaster is built (its default weights, front end and name go "
                f"with it); build a new one: KinematicForecaster({value!r})"
            )
        if name == "frontend" and not isinstance(value, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd; got {describe(value)}")
        if name == "weights":  # four floats in order, or the error that says what arrived
            value = _weights(value)
        object.__setattr__(self, name, value)

    def _check_frontend(self) -> None:
        """Refuse a front end that cannot give what ``kind`` extrapolates (checked again at every forecast,
        so a front end swapped in after construction is held to it too)."""
        if self.kind in ("ca", "ct") and getattr(self.frontend, "model", None) != "ca":
            raise ValidationError(
                f"kind {self.kind!r} needs a constant-acceleration front end (KalmanFrontEnd(model='ca')); "
                f"got model={getattr(self.frontend, 'model', None)!r}"
            )

    @property
    def min_samples(self) -> int:
        """2 when the front end is told the noise, else the 5 the noise estimate needs."""
        return 2 if self.frontend.noise_std is not None else 5

    def __repr__(self) -> str:
        return f"KinematicForecaster(kind={self.kind!r}, frontend={self.frontend!r}, weights={self.weights!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`).

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times of each history (s), N >= :attr:`min_samples`.
        positions : (B, N, 3) ndarray
            Measured positions (m).
        future_times : (B, H) ndarray
            Forecast times (s), strictly increasing along each row, after the row's last sample time.

        Returns
        -------
        Forecast
            A batch forecast: ``positions`` and ``velocities`` (B, H, 3), ``position_cov`` (B, H, 3, 3)
            from the variance parts weighted by ``weights``.
        """
        pos, vel, parts = self.forecast_parts(times, positions, future_times)
        return Forecast(future_times, pos, vel, parts.combine(self.weights), self.name)

    def forecast_parts(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, VarianceParts]:
        """Positions (B, H, 3), velocities (B, H, 3) and the unweighted variance parts.

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times of each history (s), N >= :attr:`min_samples`.
        positions : (B, N, 3) ndarray
            Measured positions (m).
        future_times : (B, H) ndarray
            Forecast times (s), after each row's last sample time.

        Returns
        -------
        positions : (B, H, 3) ndarray
            Extrapolated positions (m).
        velocities : (B, H, 3) ndarray
            Extrapolated velocities (m/s).
        parts : VarianceParts
            The unweighted parts of the covariance, (B, H) (m^2) each, ``u`` (B, H, 3) (m).
        """
        self._check_frontend()
        st = self.frontend.filter_last(times, positions)
        future_times = check_future_times(st.time, future_times)
        tau = future_times - st.time[:, None]  # (B, H)
        m, P = st.mean, st.cov  # (B, 3, n), (B, n, n)
        n = m.shape[-1]
        p, v = m[..., 0], m[..., 1]
        a = m[..., 2] if n == 3 else np.zeros_like(p)
        t1 = tau[..., None]  # (B, H, 1)
        use_a = self.kind == "ca" and n == 3
        # Jacobian of the extrapolation w.r.t. the per-axis state: (B, H, n)
        J = np.zeros(tau.shape + (n,))
        J[..., 0] = 1.0
        J[..., 1] = tau
        if use_a:
            J[..., 2] = 0.5 * tau**2
        pos = p[:, None] + v[:, None] * t1
        vel = np.broadcast_to(v[:, None], pos.shape).copy()
        if use_a:
            pos = pos + 0.5 * a[:, None] * t1**2
            vel = vel + a[:, None] * t1
        state = np.einsum("bhi,bij,bhj->bh", J, P, J)
        q = st.process_density[:, None]
        jerk = q * tau**5 / 20.0 if n == 3 else q * tau**3 / 3.0
        if self.kind == "ct" and n == 3:
            disp, vel = turn_extrapolate(v, turn_rate(v, a), tau)
            turned = p[:, None] + disp
            u = turned - pos  # the turn's displacement from the straight line
            pos = turned
            a_unc = P[:, None, 2, 2] * tau**4 / 4.0
        elif not use_a and n == 3:
            u = 0.5 * a[:, None] * t1**2
            a_unc = P[:, None, 2, 2] * tau**4 / 4.0
        else:
            u, a_unc = np.zeros(pos.shape), np.zeros(tau.shape)
        return pos, vel, VarianceParts(state, jerk, u, a_unc)
