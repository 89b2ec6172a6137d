"""The evaluation protocol behind every accuracy figure of the project.

1. A flight's family is its file-name prefix before the first ``_``; ``ansfl`` flights are NED and are
   turned into ENU (x_enu = y, y_enu = x, z_enu = -z).
2. Positions are linearly interpolated onto t0 + 0.1 k for every k with t0 + 0.1 k < t_last.
3. A window is 21 consecutive grid samples (2 s of history) and the 10 that follow (1 s forecast),
   starting every ``stride`` grid samples.
4. Optional corruption of the 21 inputs only: Gaussian noise of ``noise_std`` per coordinate, dropped
   samples, irregular sample times, outliers (:class:`InputCorruption`). The future stays noise-free.
5. Forecasts are made at the 10 future times from the inputs alone; the forecaster is not told sigma.
6. Per window: e_k = ||forecast_k - truth_k||, RMSE = sqrt(mean_k e_k^2), ADE = mean e_k, FDE = e_10.
7. Score: mean of the windows' RMSE per family, then the plain mean over families.
8. Coverage: share of windows whose 1 s truth lies inside the 95% ellipsoid (e^T C^-1 e <= 7.815).

The protocol's data (families, frames, the grid, windows) is in ``_data``, the corruption of the inputs in
``_corruption``, the scores and :func:`evaluate` in ``_scoring``; this package re-exports them.
"""

from ._corruption import InputCorruption, corrupt_windows, dirty_input_report
from ._data import NED_FAMILIES as NED_FAMILIES  # not public, but hybridtraj.cli's
from ._data import Windows, flight_family, flight_windows, load_flight, make_windows, resample
from ._scoring import Evaluation, MethodScore, evaluate

__all__ = [
    "flight_family",
    "load_flight",
    "resample",
    "Windows",
    "make_windows",
    "InputCorruption",
    "corrupt_windows",
    "flight_windows",
    "MethodScore",
    "Evaluation",
    "evaluate",
    "dirty_input_report",
]
