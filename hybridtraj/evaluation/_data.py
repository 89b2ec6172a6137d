"""The protocol's data: a flight's family and frame, its resampling onto the grid, and its windows
(steps 1 to 3 of :mod:`hybridtraj.evaluation`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validation import (
    FloatArray,
    as_float_array,
    check_finite,
    check_int,
    check_positive,
    check_shape,
    check_times,
    describe,
)
from ..io.csv import read_csv
from ..types import Track
from ._corruption import InputCorruption, corrupt_windows

NED_FAMILIES = ("ansfl",)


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
