"""Classical forecasters: constant velocity, constant acceleration, the coordinated turn, polynomial fits."""

from .kinematic import KinematicForecaster
from .polynomial import PolynomialForecaster

__all__ = ["KinematicForecaster", "PolynomialForecaster"]
