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
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics
from ._validation import (
    FloatArray,
    as_float_array,
    check_finite,
    check_int,
    check_positive,
    check_rng,
    check_shape,
    check_share,
    check_times,
    describe,
)
from .exceptions import ValidationError
from .forecaster import Forecaster
from .io.csv import read_csv
from .types import Forecast, Track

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

NED_FAMILIES = ("ansfl",)
#: The figures :meth:`Evaluation.score` and :meth:`Evaluation.family_metric` average.
_METRICS = ("rmse", "ade", "fde", "coverage")


def flight_family(path: str | Path) -> str:
    """The family of a flight file: its name's prefix before the first underscore.

    Parameters
    ----------
    path : str or pathlib.Path
        The flight file (only its name is used: the stem, without directory and suffix).
    """
    return Path(path).stem.split("_", 1)[0]


def load_flight(path: str | Path, time_scale: float = 1.0, family: str | None = None) -> Track:
    """Read a flight CSV of ../shared/data/flights as an ENU track (NED families are converted).

    Parameters
    ----------
    path : str or pathlib.Path
        The flight CSV (columns t, x, y, z, optionally vx, vy, vz); its family says whether it is NED.
    time_scale : float
        Seconds per unit of its time column (see :func:`~hybridtraj.io.read_csv`).
    family : str or None
        The flight's family; None: :func:`flight_family` of ``path`` (the file name's prefix). Give it
        where the family comes from elsewhere (``hybridtraj compare`` names files of one name after their
        directories), so that the frame follows the family the results are reported under.
    """
    if family is not None and not isinstance(family, str):
        raise TypeError(f"family must be a family name (str) or None; got {type(family).__name__} {family!r}")
    tr = read_csv(path, time_scale=time_scale)
    if (flight_family(path) if family is None else family) in NED_FAMILIES:
        p = tr.positions
        enu = np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])
        vel = (
            None
            if tr.velocities is None
            else np.column_stack([tr.velocities[:, 1], tr.velocities[:, 0], -tr.velocities[:, 2]])
        )
        tr = Track(tr.times, enu, vel, frame="ENU", name=tr.name)
    return tr


def resample(track: Track, dt: float = 0.1) -> tuple[FloatArray, FloatArray]:
    """Linear interpolation onto t0 + dt k for all k with t0 + dt k < t_last: (M,) times, (M, 3) positions.

    Parameters
    ----------
    track : Track
        The flight.
    dt : float
        Grid spacing (s), positive.
    """
    check_positive("dt", dt)
    t = track.times
    k = np.arange(int(np.ceil((t[-1] - t[0]) / dt)) + 1)
    grid = t[0] + dt * k
    grid = grid[grid < t[-1]]
    pos = np.column_stack([np.interp(grid, t, track.positions[:, a]) for a in range(3)])
    return grid, pos


@dataclass(frozen=True)
class Windows:
    """History/future pairs of W windows, N history and H future samples each.

    Attributes
    ----------
    hist_t : (W, N) ndarray
        History sample times (s).
    hist_p : (W, N, 3) ndarray
        History positions (m).
    fut_t : (W, H) ndarray
        Future sample times (s).
    fut_p : (W, H, 3) ndarray
        True future positions (m).
    """

    hist_t: FloatArray
    hist_p: FloatArray
    fut_t: FloatArray
    fut_p: FloatArray

    def __len__(self) -> int:
        return int(self.hist_t.shape[0])


def make_windows(
    times: FloatArray, positions: FloatArray, history: int = 21, horizon: int = 10, stride: int = 5
) -> Windows:
    """Cut a resampled track into windows of ``history`` inputs and ``horizon`` future samples.

    Parameters
    ----------
    times : (M,) array_like
        Grid times (s), finite and strictly increasing (as :func:`resample` returns them).
    positions : (M, 3) array_like
        Positions at those times (m), finite.
    history : int
        Samples of each window's history, >= 2.
    horizon : int
        Future samples of each window, >= 1.
    stride : int
        Samples between window starts, >= 1.

    Returns
    -------
    Windows
        Every window that fits (none when M < history + horizon).
    """
    check_int("history", history, 2)
    check_int("horizon", horizon, 1)
    check_int("stride", stride, 1)
    times = as_float_array("times", times)
    positions = as_float_array("positions", positions)
    check_shape("times", times, (None,))
    check_shape("positions", positions, (times.shape[0], 3), f"to match times (N={times.shape[0]})")
    check_times("times", times, min_len=0)  # finite, increasing: unsorted times gave windows no forecaster takes
    check_finite("positions", positions)
    L = history + horizon
    M = times.shape[0]
    if M < L:
        empty = np.zeros((0, history))
        return Windows(empty, np.zeros((0, history, 3)), np.zeros((0, horizon)), np.zeros((0, horizon, 3)))
    starts = np.arange(0, M - L + 1, stride)
    idx = starts[:, None] + np.arange(L)
    t, p = times[idx], positions[idx]
    return Windows(t[:, :history], p[:, :history], t[:, history:], p[:, history:])


@dataclass(frozen=True)
class InputCorruption:
    """How the history inputs are corrupted (the future truth never is).

    Parameters
    ----------
    noise_std : float
        Gaussian noise per coordinate (m).
    drop_fraction : float
        Share of the history samples removed (the same count from every window, at random places).
    jitter : float
        Sample times moved by up to +-``jitter`` seconds (uniform); positions are the true ones at the
        moved times (interpolated from the raw flight), so the timestamps are irregular but correct.
    outlier_fraction : float
        Probability that a sample is replaced by one ``outlier_distance`` metres away in a random direction.
    outlier_distance : float
        Size of an outlier (m).
    """

    noise_std: float = 0.0
    drop_fraction: float = 0.0
    jitter: float = 0.0
    outlier_fraction: float = 0.0
    outlier_distance: float = 5.0

    def __post_init__(self) -> None:
        for name in ("noise_std", "jitter", "outlier_distance"):
            check_positive(name, getattr(self, name), allow_zero=True)
        for name in ("drop_fraction", "outlier_fraction"):
            check_share(name, getattr(self, name))


def corrupt_windows(
    windows: Windows, corruption: InputCorruption, rng: np.random.Generator, raw: Track | None = None
) -> Windows:
    """Apply ``corruption`` to the histories; ``raw`` (the un-resampled flight) is needed for jitter.

    The noise is drawn first, then the jitter, the outliers and the dropped samples, in that order.

    Parameters
    ----------
    windows : Windows
        Clean windows (:func:`make_windows`); their futures are kept as they are.
    corruption : InputCorruption
        What to do to the histories.
    rng : numpy.random.Generator
        Source of every random draw.
    raw : Track or None
        The flight before resampling, whose positions are interpolated at the jittered times; needed when
        ``corruption.jitter`` > 0.

    Returns
    -------
    Windows
        New windows; with dropped samples, ``hist_t`` and ``hist_p`` hold fewer samples per window.
    """
    check_rng(rng)
    ht, hp = windows.hist_t.copy(), windows.hist_p.copy()
    W, N = ht.shape
    n_drop = int(np.floor(corruption.drop_fraction * N + 0.5))
    if corruption.drop_fraction > 0 and N - n_drop < 2:
        raise ValidationError(
            f"drop_fraction must leave at least 2 of the {N} history samples; got {corruption.drop_fraction}, which "
            f"drops {n_drop}"
        )
    if corruption.jitter > 0 and N > 1 and W > 0:
        spacing = float(np.min(np.diff(ht, axis=1)))
        if corruption.jitter >= 0.5 * spacing:
            raise ValidationError(
                f"jitter must be less than half the sample spacing ({0.5 * spacing:.3g} s) so that times stay in "
                f"order; got {corruption.jitter} s"
            )
    # the noise is drawn first, so that every scenario at one noise level adds the same noise to its samples
    # and a ratio to the noise-only evaluation compares like with like
    noise = rng.normal(0.0, corruption.noise_std, size=hp.shape) if corruption.noise_std > 0 else None
    if corruption.jitter > 0:
        if raw is None:
            raise ValidationError(
                "raw must be the original track when jitter > 0 (positions are re-sampled at the jittered times)"
            )
        ht = ht + rng.uniform(-corruption.jitter, corruption.jitter, size=ht.shape)
        ht = np.clip(ht, raw.times[0], raw.times[-1])
        hp = np.stack([np.interp(ht, raw.times, raw.positions[:, a]) for a in range(3)], axis=-1)
    if noise is not None:
        hp = hp + noise
    if corruption.outlier_fraction > 0:
        hit = rng.random((W, N)) < corruption.outlier_fraction
        d = rng.normal(size=(W, N, 3))
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        hp = np.where(hit[..., None], hp + corruption.outlier_distance * d, hp)
    if corruption.drop_fraction > 0:
        keep = np.argsort(rng.random((W, N)), axis=1)[:, : N - n_drop]
        keep.sort(axis=1)
        ht = np.take_along_axis(ht, keep, axis=1)
        hp = np.take_along_axis(hp, keep[..., None], axis=1)
    return Windows(ht, hp, windows.fut_t, windows.fut_p)


def flight_windows(
    track: Track,
    corruption: InputCorruption = InputCorruption(),
    *,
    seed: int = 0,
    stride: int = 5,
    dt: float = 0.1,
    history: int = 21,
    horizon: int = 10,
) -> tuple[Windows, Windows]:
    """The clean and the corrupted windows of one flight, exactly as :func:`evaluate` builds them.

    Parameters
    ----------
    track : Track
        The flight (in a z-up frame).
    corruption : InputCorruption
        What happens to the histories of the corrupted windows.
    seed : int
        The flight's own seed (:func:`evaluate` passes ``seed + i`` for flight i), so that
        ``flight_windows(track, c, seed=s + i)`` reproduces the inputs the evaluation gave the forecasters.
    stride : int
        Grid samples between window starts.
    dt : float
        Grid spacing (s) the track is resampled on (:func:`resample`).
    history : int
        Grid samples of each window's history.
    horizon : int
        Grid samples of each window's future.

    Returns
    -------
    clean : Windows
        The windows of the resampled track.
    corrupted : Windows
        The same windows with corrupted histories (:func:`corrupt_windows`).
    """
    if not isinstance(track, Track):
        raise TypeError(f"track must be a Track; got {describe(track)}")
    check_int("seed", seed, 0)  # numpy's own refusal of -1 or 0.5 did not say which argument
    gt, gp = resample(track, dt)
    win = make_windows(gt, gp, history, horizon, stride)
    return win, corrupt_windows(win, corruption, np.random.default_rng(seed), raw=track)


def dirty_input_report(
    forecasters: Mapping[str, Forecaster],
    flights: Sequence[tuple[str, Track]],
    clean: Evaluation,
    *,
    stride: int | None = None,
) -> list[str]:
    """The issues' dirty-input scenarios at 0.05 m noise (20% dropped + jitter +-30 ms; 3% outliers of 5 m):
    one line per scenario with each method's score and its ratio to ``clean`` (the same flights at 0.05 m
    noise alone). The scenarios use ``clean``'s stride (``stride``, if given, must equal it), seed and windows
    (``dt``, ``history``, ``horizon``), so that a ratio compares the same windows with the same noise on each
    sample (:func:`corrupt_windows` draws the noise first).

    Parameters
    ----------
    forecasters : mapping of name to Forecaster
        The methods, each scored in ``clean`` under the same name.
    flights : sequence of (family, Track)
        The flights ``clean`` was evaluated on (a ValidationError when their windows per family are not
        ``clean.windows``).
    clean : Evaluation
        The evaluation of ``forecasters`` on ``flights`` at 0.05 m of noise and no other corruption.
    stride : int or None
        None, or ``clean.stride``.

    Returns
    -------
    list of str
        One line per scenario.
    """
    c = clean.corruption
    if c.noise_std != 0.05 or c.drop_fraction or c.jitter or c.outlier_fraction:
        raise ValidationError(
            "clean must be an evaluation at 0.05 m of noise alone (the dirty scenarios add to that); got "
            f"{clean.corruption}"
        )
    if stride is not None and stride != clean.stride:
        raise ValidationError(
            f"stride must be clean's ({clean.stride}: the ratios compare the same windows); got {stride!r}"
        )
    missing = [m for m in forecasters if m not in clean.methods]
    if missing:
        raise ValidationError(f"clean has no score for {missing} (it has {clean.methods})")
    flights = _check_flights(flights)
    counts: dict[str, int] = {}
    for family, track in flights:  # cheap: the windows' count, before the forecasts
        n = len(make_windows(*resample(track, clean.dt), clean.history, clean.horizon, clean.stride))
        if n:
            counts[family] = counts.get(family, 0) + n
    if counts != clean.windows:  # other flights: each ratio would compare different windows
        raise ValidationError(
            f"flights must be those clean was evaluated on; they give the windows {counts}, clean has {clean.windows}"
        )
    lines = []
    for label, cor in (
        ("20% dropped + jitter +-30 ms", InputCorruption(noise_std=0.05, drop_fraction=0.2, jitter=0.03)),
        ("3% outliers of 5 m", InputCorruption(noise_std=0.05, outlier_fraction=0.03)),
    ):
        ev = evaluate(
            forecasters, flights, cor, stride=clean.stride, seed=clean.seed, dt=clean.dt, history=clean.history,
            horizon=clean.horizon,
        )  # fmt: skip
        ratios = ", ".join(f"{m} {ev.score(m):.3f} m ({ev.score(m) / clean.score(m):.3f}x)" for m in forecasters)
        lines.append(f"{label} at 0.05 m noise: {ratios}")
    return lines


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
