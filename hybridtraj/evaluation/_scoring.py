"""Scoring: per-window figures of every method on every family, their means, and :func:`evaluate`, which runs
the forecasters over the flights (steps 5 to 8 of :mod:`hybridtraj.evaluation`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import metrics
from .._validation import FloatArray, check_int, check_positive, describe
from ..exceptions import ValidationError
from ..forecaster import Forecaster
from ..types import Forecast, Track
from ._corruption import InputCorruption
from ._data import Windows, flight_windows

#: The figures :meth:`Evaluation.score` and :meth:`Evaluation.family_metric` average.
_METRICS = ("rmse", "ade", "fde", "coverage")


@dataclass
class MethodScore:
    """Per-window figures of one method on one family (arrays over its W windows, H forecast steps).

    Attributes
    ----------
    rmse : (W,) ndarray
        RMSE of the 3-D error over the steps (m).
    ade : (W,) ndarray
        Average displacement error (m).
    fde : (W,) ndarray
        Final displacement error, at the last step (m).
    step_sq : (W, H) ndarray
        Squared 3-D error at each step (m^2).
    inside : (W,) ndarray
        1.0 where the last step's truth lies inside the 95% ellipsoid, else 0.0; NaN without covariance.
    time : (W,) ndarray or None
        Time of each window's last history sample (s, grid time).
    flight : (W,) ndarray or None
        Index of each window's flight in the flights evaluated.
    """

    rmse: FloatArray
    ade: FloatArray
    fde: FloatArray
    step_sq: FloatArray  # (W, H) squared step errors
    inside: FloatArray  # (W,) 1 if the 1 s truth is inside the 95% ellipsoid, NaN without covariance
    time: FloatArray | None = None  # (W,) time of each window's last history sample (s, grid time)
    flight: np.ndarray | None = None  # (W,) index of each window's flight in the flights evaluated

    @property
    def summary(self) -> dict[str, object]:
        """Means over windows of rmse, ade, fde and coverage; rmse_by_step: the RMSE over windows at each step."""
        return {
            "rmse": float(np.mean(self.rmse)),
            "ade": float(np.mean(self.ade)),
            "fde": float(np.mean(self.fde)),
            "rmse_by_step": np.sqrt(np.mean(self.step_sq, axis=0)).tolist(),
            "coverage": float(np.mean(self.inside)),
        }


@dataclass
class Evaluation:
    """Scores per method and family; :meth:`score` averages families with equal weight.

    Attributes
    ----------
    corruption : InputCorruption
        What was done to the inputs.
    families : dict of str to dict of str to MethodScore
        Family name, then method name, to the method's per-window figures on that family.
    windows : dict of str to int
        Family name to its number of windows.
    seed : int
        Seed of the corruption: flight i was corrupted with ``seed + i`` (see :func:`flight_windows`).
    stride : int
        Grid samples between window starts.
    dt : float
        Spacing of the grid the flights were resampled on (s).
    history, horizon : int
        Grid samples of each window's history and forecast.
    """

    corruption: InputCorruption
    families: dict[str, dict[str, MethodScore]] = field(default_factory=dict)  # family -> method -> score
    windows: dict[str, int] = field(default_factory=dict)
    seed: int = 0  # flight i was corrupted with seed + i (see flight_windows)
    stride: int = 5  # grid samples between window starts
    dt: float = 0.1
    history: int = 21
    horizon: int = 10

    @property
    def methods(self) -> list[str]:
        """The methods' names, as scored on the first family."""
        first = next(iter(self.families.values()), {})
        return list(first)

    def family_metric(self, method: str, metric: str = "rmse") -> dict[str, float]:
        """Mean over windows of ``metric`` for each family.

        Parameters
        ----------
        method : str
            A method's name.
        metric : {"rmse", "ade", "fde", "coverage"}
            The figure (m, or a share of windows for "coverage").
        """
        if metric not in _METRICS:
            raise ValidationError(f"metric must be one of {', '.join(repr(m) for m in _METRICS)}; got {metric!r}")
        self._check_method(method)
        return {f: float(self.families[f][method].summary[metric]) for f in self.families}  # type: ignore[arg-type]

    def _check_method(self, method: str) -> None:
        if not self.families:  # the mean over no family was NaN, for any method name
            raise ValidationError(
                f"method {method!r} has no score: the evaluation holds no windows (every flight is shorter than "
                f"{self.history} + {self.horizon} grid samples of {self.dt:g} s, or there were no flights)"
            )
        missing = [f for f in self.families if method not in self.families[f]]
        if missing:
            raise ValidationError(
                f"method must be one of the methods evaluated ({', '.join(map(repr, self.methods)) or 'none'}); got "
                f"{method!r}" + ("" if len(missing) == len(self.families) else f" (not scored on {missing})")
            )

    def score(self, method: str, metric: str = "rmse") -> float:
        """Mean over families of the per-family mean of ``metric``.

        Parameters
        ----------
        method : str
            A method's name.
        metric : {"rmse", "ade", "fde", "coverage"}
            The figure (m, or a share of windows for "coverage").
        """
        return float(np.mean(list(self.family_metric(method, metric).values())))

    def table(self, metrics_: str | Sequence[str] = ("rmse", "coverage")) -> str:
        """A plain-text table, one block per metric: a row per method, a column per family, then the mean.

        Parameters
        ----------
        metrics_ : str or sequence of str
            The figures, one block each: any of "rmse", "ade", "fde", "coverage" (one name: one block).
        """
        if isinstance(metrics_, str):  # one name, not its letters
            metrics_ = (metrics_,)
        fams = list(self.families)
        w = max([12] + [len(m) + 2 for m in self.methods])  # long method names keep the columns aligned
        cw = {f: max(11, len(f) + 2) for f in fams}
        head = f"{'method':<{w}}" + "".join(f"{f:>{cw[f]}}" for f in fams) + f"{'mean':>9}"
        lines = []
        for metric in metrics_:
            lines.append(f"[{metric}, sigma={self.corruption.noise_std} m]")
            lines.append(head)
            for m in self.methods:
                fm = self.family_metric(m, metric)
                lines.append(
                    f"{m:<{w}}" + "".join(f"{fm[f]:>{cw[f]}.3f}" for f in fams) + f"{np.mean(list(fm.values())):>9.3f}"
                )
        return "\n".join(lines)

    def rmse_by_step(self, method: str) -> FloatArray:
        """RMSE over windows at each horizon step, mean over families, (H,) metres.

        Parameters
        ----------
        method : str
            A method's name.
        """
        self._check_method(method)
        return np.mean([np.asarray(self.families[f][method].summary["rmse_by_step"]) for f in self.families], axis=0)

    def step_table(self, dt: float | None = None) -> str:
        """A plain-text table of the RMSE at each horizon step (mean over families), one row per method.

        Parameters
        ----------
        dt : float or None
            Grid spacing of the evaluation (s), for the column headings (``k dt`` s); None: :attr:`dt`, the
            spacing the evaluation used.
        """
        dt = self.dt if dt is None else check_positive("dt", dt)
        w = max([12] + [len(m) + 2 for m in self.methods])
        H = len(self.rmse_by_step(self.methods[0])) if self.methods else 0
        # one decimal as at 0.1 s, more where the steps need them (0.05 s: 0.05, 0.10, ...)
        digits = next((d for d in range(1, 7) if abs(round(dt, d) - dt) <= 1e-9 * dt), 6)
        head = f"{'method':<{w}}" + "".join(f"{f'{(k + 1) * dt:.{digits}f} s':>{max(8, digits + 7)}}" for k in range(H))
        lines = [f"[rmse by horizon step, mean over families, sigma={self.corruption.noise_std} m]", head]
        for m in self.methods:
            lines.append(f"{m:<{w}}" + "".join(f"{v:>{max(8, digits + 7)}.3f}" for v in self.rmse_by_step(m)))
        return "\n".join(lines)


def _check_flights(flights: object) -> list[tuple[str, Track]]:
    """``flights`` as a list of (family, Track) pairs, or the TypeError that says which item is not one."""
    if isinstance(flights, (str, bytes, Track)) or not isinstance(flights, Iterable):
        raise TypeError(f"flights must be a sequence of (family, Track) pairs; got {describe(flights)}")
    out = list(flights)
    for i, item in enumerate(out):
        pair = isinstance(item, (tuple, list)) and len(item) == 2
        if not (pair and isinstance(item[0], str) and isinstance(item[1], Track)):
            raise TypeError(
                f"flights[{i}] must be a (family, Track) pair, family a str (see flight_family); got {describe(item)}"
            )
    return [(str(f), tr) for f, tr in out]


def _check_forecast(name: str, fcst: object, windows: Windows) -> None:
    """Refuse a forecast of another shape, or at other times, than the windows' futures it was asked for (its
    errors would be measured against the truth at the asked times)."""
    asked = windows.fut_t
    got = getattr(fcst, "times", None)
    if not isinstance(fcst, Forecast) or got is None:
        raise TypeError(f"forecaster {name!r} must return a Forecast from predict(); got {describe(fcst)}")
    ref = windows.hist_t[:, -1:]
    tol = 1e-9 * np.maximum(1.0, np.abs(asked - ref)) + 8 * np.spacing(np.abs(asked))
    bad_shape = got.shape != asked.shape or fcst.positions.shape != windows.fut_p.shape
    if bad_shape or not np.all(np.abs(got - asked) <= tol):
        shown = f"positions of shape {fcst.positions.shape}" if bad_shape else f"times {got.ravel()[:3].tolist()}..."
        raise ValidationError(
            f"forecaster {name!r} must answer at the {asked.shape} future times it was asked for "
            f"({asked.ravel()[:3].tolist()}...); got {shown}"
        )


def evaluate(
    forecasters: Mapping[str, Forecaster],
    flights: Sequence[tuple[str, Track]],
    corruption: InputCorruption = InputCorruption(),
    *,
    stride: int = 5,
    seed: int = 0,
    dt: float = 0.1,
    history: int = 21,
    horizon: int = 10,
    progress: bool = False,
) -> Evaluation:
    """Run every forecaster over every flight with the protocol of this module.

    Parameters
    ----------
    forecasters : mapping of name to Forecaster
        The methods, by the names the scores are kept under.
    flights : sequence of (family, Track)
        Tracks in a z-up frame (see :func:`load_flight`).
    corruption : InputCorruption
        What happens to the inputs; every method sees the same corrupted inputs.
    stride : int
        Grid samples between window starts (5: every 0.5 s).
    seed : int
        Seed of the corruption; flight i uses ``seed + i`` (see :func:`flight_windows`).
    dt : float
        Spacing of the grid each flight is resampled on (s).
    history : int
        Grid samples of each window's history (21: 2 s at 0.1 s). A count of samples, unlike
        ``Predictor(history=...)``, which is in seconds.
    horizon : int
        Grid samples forecast after each history (10: 1 s at 0.1 s), also a count of samples.
    progress : bool
        Show a progress bar (per flight and method) when the output is a terminal.

    Returns
    -------
    Evaluation
        Per family and method the per-window figures, with each window's time and flight index (no family
        when no flight is long enough for a window: its scores then raise).

    Raises
    ------
    TypeError
        ``forecasters`` is not a mapping, an item of ``flights`` not a (family, Track) pair, or a forecaster
        returns something else than a Forecast.
    ValidationError
        A bad ``seed``, ``stride``, ``dt``, ``history`` or ``horizon``, or a forecast at other times (or of
        another shape) than the windows' futures it was asked for.
    """
    from tqdm import tqdm

    flights = _check_flights(flights)
    if not isinstance(forecasters, Mapping):
        raise TypeError(
            f"forecasters must be a mapping of name to Forecaster ({{'cv': ...}}); got {describe(forecasters)}"
        )
    check_int("seed", seed, 0)
    ev = Evaluation(corruption, seed=seed, stride=stride, dt=dt, history=history, horizon=horizon)
    per_family: dict[str, list[tuple[Windows, dict[str, tuple], FloatArray, np.ndarray]]] = {}
    bar = tqdm(total=len(flights) * len(forecasters), desc="forecasts", unit="run", disable=None if progress else True)
    for i, (family, track) in enumerate(flights):
        win, cw = flight_windows(
            track, corruption, seed=seed + i, stride=stride, dt=dt, history=history, horizon=horizon
        )
        if len(win) == 0:
            bar.update(len(forecasters))
            continue
        out = {}
        for name, fc in forecasters.items():
            bar.set_postfix_str(f"{track.name or f'flight {i}'}: {name}", refresh=False)
            fcst = fc.predict(cw.hist_t, cw.hist_p, cw.fut_t)
            _check_forecast(name, fcst, cw)
            out[name] = (fcst.positions, fcst.position_cov)
            bar.update(1)
        per_family.setdefault(family, []).append((cw, out, win.hist_t[:, -1], np.full(len(win), i)))
    bar.close()
    for family, items in per_family.items():
        truth = np.concatenate([w.fut_p for w, *_ in items])
        times = np.concatenate([t for *_, t, _ in items])
        index = np.concatenate([k for *_, k in items])
        ev.windows[family] = int(truth.shape[0])
        ev.families[family] = {}
        for name in forecasters:
            pred = np.concatenate([o[name][0] for _, o, *_ in items])
            covs = [o[name][1] for _, o, *_ in items]
            e = metrics.step_errors(pred, truth)
            if all(c is not None for c in covs):
                c10 = np.concatenate(covs)[:, -1:]
                inside = (metrics.nees(pred[:, -1:], truth[:, -1:], c10)[:, 0] <= metrics.CHI2_3DOF_95).astype(float)
            else:
                inside = np.full(truth.shape[0], np.nan)
            ev.families[family][name] = MethodScore(
                rmse=np.sqrt(np.mean(e**2, axis=1)),
                ade=e.mean(axis=1),
                fde=e[:, -1],
                step_sq=e**2,
                inside=inside,
                time=times,
                flight=index,
            )
    return ev
