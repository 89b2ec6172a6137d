"""hybridtraj: real-time 3-D trajectory prediction for drones, from noisy positions, with honest
uncertainty.

The pipeline runs one way: a :class:`Track` (timestamped positions) goes through the Kalman front end
(:mod:`hybridtraj.estimators`) into a forecaster (the classical ones of :mod:`hybridtraj.baselines`, the
learned ones of :mod:`hybridtraj.learned`, the quadrotor model of :mod:`hybridtraj.physics`) that returns a
:class:`Forecast`. :class:`Predictor` wires the two together and is the only class most users need::

    from hybridtraj import Predictor
    forecast = Predictor("cv").predict(times, positions)   # 1 s ahead at 0.1 s, with covariance
    forecast = Predictor.load().predict(times, positions)  # the shipped learned model
"""

from ._version import __version__
from .exceptions import ModelNotAvailableError, NotFittedError, TrainingDivergedError, ValidationError
from .io import load_track
from .predictor import METHODS, Predictor
from .types import Forecast, StateEstimate, Track

__all__ = [
    "__version__",
    "Predictor",
    "METHODS",
    "Track",
    "StateEstimate",
    "Forecast",
    "load_track",
    "ValidationError",
    "ModelNotAvailableError",
    "NotFittedError",
    "TrainingDivergedError",
]
