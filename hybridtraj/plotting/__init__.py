"""Figures. The only package that imports matplotlib (with the non-interactive Agg backend).

:func:`plot_evaluation` writes the two figures of ``hybridtraj compare --plot PATH``:

- ``PATH``: (a) a segment of one flight in 3-D with 1 s forecasts drawn along it (equal scaling on the
  three axes, one colour per method, start and end marked) and (b) the error against the forecast
  horizon (RMSE over windows at each 0.1 s step, mean over families);
- ``PATH`` with ``_time`` before the suffix (``out.png`` -> ``out_time.png``, see
  :func:`time_figure_path`): (c) the 3-D error of each method's 1 s forecast against the time it was
  made, above the true speed, on one time axis (as in the VECTOR paper's real-flight figure).

:func:`plot_horizon` draws (b) alone and :func:`plot_noise_sweep` the error against input noise.
Every figure is in metres and seconds. The horizon and the step drawn are the evaluation's own
(``Evaluation.horizon`` samples of ``Evaluation.dt`` s: 1 s at 0.1 s in the protocol).
"""

from ._figures import plot_evaluation, plot_horizon, plot_noise_sweep
from ._style import time_figure_path

__all__ = ["plot_evaluation", "plot_horizon", "plot_noise_sweep", "time_figure_path"]
