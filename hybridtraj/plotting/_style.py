"""The figures' look: the colours and line styles each method keeps, matplotlib's settings, the log error
axes and where the files go."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Okabe-Ito colours (distinguishable with the common colour-vision deficiencies), then line styles.
_COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#999999"]
_DASHES = ["-", "--", "-.", ":"]
_RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "savefig.dpi": 200,
}


def _mpl() -> Any:
    """matplotlib, for figures made without pyplot: no backend is chosen or switched (a notebook's or an
    application's stays as it is), no figure is registered anywhere, and savefig renders with Agg."""
    import matplotlib
    import matplotlib.figure

    return matplotlib


def _figure(**kw: Any) -> Any:
    """A figure outside pyplot's registry (see :func:`_mpl`)."""
    return _mpl().figure.Figure(**kw)


#: The built-in methods keep their colour and line style in every figure (k: colour k % 8, dashes k // 8; ct is
#: cv's colour dashed); other methods take the remaining pairs in order (not black, the colour of the forecasts'
#: starting points), then the pairs again.
_FIXED = {
    "cv": 0,
    "ca": 1,
    "poly": 2,
    "default": 3,
    "learned": 3,
    "quadrotor": 4,
    "default+mirror": 5,
    "ensemble": 7,
    "ct": 8,
}
_BLACK = 6


def _styles(names: Sequence[str]) -> dict[str, dict[str, str]]:
    """Colour and line style of each method, the same in every panel of a figure."""
    pairs = len(_COLOURS) * len(_DASHES)
    free = [k for k in range(pairs) if k not in _FIXED.values() and k % len(_COLOURS) != _BLACK]
    out: dict[str, dict[str, str]] = {}
    n = 0
    for name in names:
        if name in _FIXED:
            k = _FIXED[name]
        else:
            k = free[n % len(free)]
            n += 1
        out[name] = {"color": _COLOURS[k % len(_COLOURS)], "linestyle": _DASHES[(k // len(_COLOURS)) % len(_DASHES)]}
    return out


def _save(fig: Any, out: str | Path) -> Path:
    out = Path(out)
    if not out.suffix:  # what matplotlib would write, named so
        out = out.with_name(out.name + ".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def time_figure_path(out: str | Path) -> Path:
    """Where :func:`plot_evaluation` writes the error-over-time figure: ``out.png`` -> ``out_time.png``."""
    p = Path(out)
    return p.with_name(f"{p.stem}_time{p.suffix}")


def _ncol(handles: Sequence[Any], width: float, most: int = 4) -> int:
    """Legend columns that fit ``width`` inches at the figures' 8 pt legend font."""
    longest = max(len(str(h.get_label())) for h in handles)
    return int(max(1, min(most, width // (0.058 * longest + 0.55))))


def _log_if_spread(ax: Any, values: Sequence[float], ratio: float = 6.0) -> bool:
    """A log error axis when the methods differ by more than ``ratio`` (one bad method would flatten the rest)."""
    v = np.asarray([x for x in values if np.isfinite(x) and x > 0])
    if v.size > 1 and v.max() / v.min() > ratio:
        _log_axis(ax, v)
        return True
    return False


def _log_axis(ax: Any, values: Any) -> None:
    """A log y axis labelled in plain numbers (0.2, 0.5, 1, 2, ...), more densely over a narrow range."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    decades = float(np.log10(v.max() / v.min())) if v.size else 3.0
    ax.set_yscale("log")
    subs = (1.0, 2.0, 5.0) if decades > 1.5 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=subs))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
