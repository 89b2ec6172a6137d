"""Figures. The only module that imports matplotlib (with the non-interactive Agg backend)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ._validation import FloatArray
from .evaluation import Evaluation

__all__ = ["plot_comparison"]

_COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"]


def plot_comparison(
    evaluation: Evaluation,
    path_times: FloatArray,
    path_positions: FloatArray,
    forecasts: Mapping[str, tuple[FloatArray, FloatArray]],
    out: str | Path,
    title: str = "",
) -> Path:
    """Write a two-panel figure: the flight with forecasts drawn along it, and error against horizon.

    Parameters
    ----------
    evaluation : Evaluation
        Scores of the methods (the right panel: RMSE at each horizon step, mean over families).
    path_times, path_positions : (M,), (M, 3)
        The true flight to draw.
    forecasts : mapping name -> (origins (K, 3), forecast positions (K, H, 3))
        A few forecasts per method to draw along the path.
    out : path
        The image file to write (PNG, PDF or SVG by its suffix).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5.2), constrained_layout=True)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.plot(*path_positions.T, color="0.55", lw=1.0, label="true path")
    for c, (name, (origins, fpos)) in zip(_COLOURS, forecasts.items(), strict=False):
        for k in range(fpos.shape[0]):
            seg = np.vstack([origins[k], fpos[k]])
            ax3.plot(*seg.T, color=c, lw=1.4, label=name if k == 0 else None)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("1 s forecasts along the flight")
    ax3.legend(loc="upper left", fontsize=8)

    ax = fig.add_subplot(1, 2, 2)
    for c, name in zip(_COLOURS, evaluation.methods, strict=False):
        steps = []
        for fam in evaluation.families:
            steps.append(np.asarray(evaluation.families[fam][name].summary["rmse_by_step"]))
        curve = np.mean(steps, axis=0)
        h = np.arange(1, curve.shape[0] + 1) * 0.1
        ax.plot(h, curve, "-o", color=c, ms=3.5, label=f"{name} (RMSE {evaluation.score(name):.3f} m)")
    ax.set_xlabel("forecast horizon (s)")
    ax.set_ylabel("position error, RMSE over windows (m)")
    ax.set_title(f"Error against horizon (input noise {evaluation.corruption.noise_std:g} m)")
    ax.grid(True, alpha=0.3)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out
