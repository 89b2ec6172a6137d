"""Input corruption: what is done to the histories (never to the future truth), and the issues' dirty-input
scenarios built on it (step 4 of :mod:`hybridtraj.evaluation`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .._validation import check_positive, check_rng, check_share
from ..exceptions import ValidationError
from ..forecaster import Forecaster
from ..types import Track

if TYPE_CHECKING:  # the windows and the scores are built on this module, not it on them
    from ._data import Windows
    from ._scoring import Evaluation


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
    return replace(windows, hist_t=ht, hist_p=hp)  # the futures as they were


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
    # looked up on the package when called: its modules import this one, and a spy or a wrapper set on
    # hybridtraj.evaluation.evaluate is the evaluate that runs
    from . import evaluate, make_windows, resample
    from ._scoring import _check_flights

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
