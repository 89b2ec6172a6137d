"""The one protocol every forecaster follows.

A forecaster is configured by keyword arguments in its constructor and has one method::

    predict(times, positions, future_times) -> Forecast

with ``times`` (B, N) strictly increasing per row (s), ``positions`` (B, N, 3) (m) and
``future_times`` (B, H) strictly increasing per row, after each row's last time (s). The inputs
arrive validated and float64 (the :class:`~hybridtraj.Predictor` validates them); the result is a
batch :class:`~hybridtraj.types.Forecast` with a position covariance per point (None for a method
without uncertainty), at exactly the ``future_times`` asked. Forecasters must be vectorised over B and
must not depend on the absolute origin of time or of position: the Predictor hands each history over
relative to its last sample (that sample's time subtracted from ``times`` and ``future_times``, its
position from ``positions``, so each row ends at t = 0 and (0, 0, 0)) and adds the position back to the
forecast's. A forecaster that needs the absolute frame (a warm start across a stream's calls) gets it
from a ``set_frame(t_ref, p_ref)`` method, which the Predictor calls before it forecasts (:func:`pass_frame`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ._validation import FloatArray
from .types import Forecast

__all__ = ["Forecaster", "reset_forecasters"]


@runtime_checkable
class Forecaster(Protocol):
    """Structural type of a forecaster (see the module docstring)."""

    #: Short method name, used in tables and in :attr:`Forecast.method`.
    name: str

    @property
    def min_samples(self) -> int:
        """Fewest history samples the method needs (read-only: a class attribute or a property)."""
        ...

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories at the given future times."""
        ...


def pass_frame(t_ref: FloatArray, p_ref: FloatArray, *forecasters: object) -> None:
    """Call ``set_frame(t_ref, p_ref)`` on each forecaster that has one (those whose warm start needs to
    know where the histories of the next call are, such as the quadrotor's): how the blends pass the
    Predictor's frame on to what they hold."""
    for f in forecasters:
        set_frame = getattr(f, "set_frame", None)
        if callable(set_frame):
            set_frame(t_ref, p_ref)


def needed_history(*forecasters: object) -> float | None:
    """The longest ``min_history`` (seconds of history a fit needs, as the quadrotor's) among the
    forecasters that have one, or None: how the blends report what they hold to the Predictor."""
    needs = [getattr(f, "min_history", None) for f in forecasters]
    # any real number, as the Predictor reads one (a user's forecaster may say 2, not 2.0); not a bool
    floats = [
        float(n) for n in needs if isinstance(n, (int, float, np.integer, np.floating)) and not isinstance(n, bool)
    ]
    return max(floats) if floats else None


def warm_starts(*forecasters: object) -> bool:
    """Whether any of the forecasters starts a forecast from the previous call's solution (its
    ``warm_starts`` is true: the quadrotor's fit, and what holds one), so that a copy of it follows one
    stream only (:class:`~hybridtraj.blend.MirrorAveragedForecaster` keeps one per mirror image)."""
    return any(bool(getattr(f, "warm_starts", False)) for f in forecasters if f is not None)


def reset_forecasters(*forecasters: object) -> None:
    """Call ``reset()`` on each forecaster that has one (those that keep a warm start between calls):
    how the predictor, the blends and the learned forecaster pass a new stream on to what they hold."""
    for f in forecasters:
        reset = getattr(f, "reset", None)
        if callable(reset):
            reset()


class Wrapper:
    """What a forecaster that wraps one other (``self.forecaster``) reports of it to the Predictor: the history
    its fit needs and whether it warm-starts (the mirror average, the envelope's guard)."""

    forecaster: Forecaster

    @property
    def min_history(self) -> float | None:
        """Seconds of history the forecaster's fit needs (None: it fits no window)."""
        return needed_history(self.forecaster)

    @property
    def warm_starts(self) -> bool:
        """Whether the forecaster starts from its previous solution (see ``forecaster.warm_starts``)."""
        return warm_starts(self.forecaster)
