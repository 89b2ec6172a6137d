"""PX4 ULog flight logs (``.ulg``), read with pyulog.

PX4 logs its position estimate in a local NED frame (x north, y east, z down, metres). A track is
z-up, so the reader converts to ENU::

    x_enu = y_ned,   y_enu = x_ned,   z_enu = -z_ned        (velocities likewise)

and turns the microsecond ``timestamp_sample`` field (when the message has one, set on every sample: the
time the estimate is of) or else ``timestamp`` (when it was published) into seconds (``/ 1e6``). pyulog
is imported when a file is read, not when :mod:`hybridtraj` is.

EKF2 resets its position now and then (GNSS regained after dead reckoning, a switch of height source, a
new local origin, a switch of estimator instance): the estimate jumps at one sample by an amount that is
no motion. ``vehicle_local_position`` says so: ``xy_reset_counter`` (``z_reset_counter``) steps by one
(a ``uint8``: 255 is followed by 0) at the first sample after a horizontal (vertical) reset, and
``delta_xy[0..1]`` (``delta_z``) hold that reset's change, new minus old estimate, NED, until the next
one. :func:`read_ulog` undoes them by default (``resets="undo"``): from each reset on, it subtracts the
deltas so far, which leaves the track continuous and in the frame of its first sample::

    p_track[k] = p_logged[k] - sum(delta at the resets at or before sample k)

(the deltas converted to ENU like the positions; horizontal and vertical resets counted apart).
Velocity resets (``vxy_reset_counter``, ``vz_reset_counter``) are not undone: a velocity has no origin
to keep, and the corrected velocity is the one the continuous positions go on with.
``vehicle_odometry`` has only ``reset_counter``, the sum of EKF2's attitude, velocity and position
reset counts, and no deltas: its resets are named in a warning, not undone.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import FloatArray, check_choice, check_int
from ..exceptions import ValidationError
from ..types import Track
from ._samples import make_track

__all__ = ["read_ulog", "ULOG_TOPICS", "ULOG_MAGIC", "ULOG_RESETS"]

#: Topics :func:`read_ulog` understands.
ULOG_TOPICS = ("vehicle_local_position", "vehicle_odometry")
#: What :func:`read_ulog` can do with the estimator's position resets: undo them, or keep the jumps as logged.
ULOG_RESETS = ("undo", "keep")
#: The first bytes of every ULog file.
ULOG_MAGIC = b"ULog\x01\x12\x35"

# vehicle_odometry frame codes -> the frame of the converted track (FRD: a world frame of arbitrary heading,
# which becomes RFU: x right, y forward, z up)
_NEW_FRAMES = {1: "ENU", 2: "RFU"}  # pose_frame, PX4 >= 1.14
_OLD_FRAMES = {0: "ENU", 1: "RFU"}  # local_frame, before PX4 1.14

# vehicle_local_position's position resets: (kind, counter, delta fields, the NED axes they shift)
_POSITION_RESETS = (
    ("horizontal", "xy_reset_counter", ("delta_xy[0]", "delta_xy[1]"), [0, 1]),
    ("vertical", "z_reset_counter", ("delta_z",), [2]),
)
#: How many reset times a warning lists before it says "...".
_LISTED = 3


def _fields(data: dict[str, Any], options: tuple[tuple[str, str, str], ...]) -> FloatArray | None:
    """The first triple of field names that the topic has, stacked as (N, 3) float64, or None."""
    for names in options:
        if all(n in data for n in names):
            return np.column_stack([np.asarray(data[n], dtype=np.float64) for n in names])
    return None


def _ned_to_enu(a: FloatArray) -> FloatArray:
    return np.column_stack([a[:, 1], a[:, 0], -a[:, 2]])


def _bytes_missing(path: Path) -> int:
    """How many bytes the last message of a ULog file lacks (0 when it ends on a message boundary).

    Every ULog message after the 16-byte file header starts with ``uint16 size, uint8 type``, so the
    message chain can be walked without parsing the messages.
    """
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        size = len(mm)
        pos = 16
        while pos + 3 <= size:
            pos += 3 + struct.unpack_from("<H", mm, pos)[0]
    return 0 if pos == size else (pos - size if pos > size else 3 - (size - pos))


def _topics(path: Path) -> list[str]:
    """Names of the topics with data in a ULog file (instances as ``name[i]``)."""
    from pyulog import ULog

    with contextlib.redirect_stdout(io.StringIO()):  # what pyulog prints is in read_ulog's warning already
        u = ULog(str(path))
    return sorted(d.name if d.multi_id == 0 else f"{d.name}[{d.multi_id}]" for d in u.data_list)


def read_ulog(
    path: str | os.PathLike[str],
    topic: str = "vehicle_local_position",
    *,
    instance: int = 0,
    resets: str = "undo",
) -> Track:
    """Read a PX4 ULog position estimate as a z-up track.

    Parameters
    ----------
    path : path-like
        The ``.ulg`` file.
    topic : {"vehicle_local_position", "vehicle_odometry"}
        ``vehicle_local_position`` (fields ``x, y, z, vx, vy, vz``, NED) or ``vehicle_odometry``
        (fields ``position[0..2]`` and ``velocity[0..2]``, or ``x, y, z, vx, vy, vz`` in logs before
        PX4 1.14).
    instance : int
        The topic's multi-instance id (0 for the first estimator).
    resets : {"undo", "keep"}
        What to do with the estimator's position resets (see the module docstring). "undo" (default):
        subtract the reset deltas of ``vehicle_local_position``, so that the track is continuous, in the
        frame of its first sample, with a warning that counts the resets (horizontal and vertical apart)
        and says when they were; a ``vehicle_odometry`` track, whose log has no deltas, is kept as logged
        with a warning that counts its resets. "keep": the estimate as logged, jumps and all, without
        these warnings.

    Returns
    -------
    Track
        ``times`` (N,) in seconds (PX4's microsecond clock / 1e6), ``positions`` and ``velocities``
        (N, 3) in m and m/s, frame "ENU". A ``vehicle_odometry`` log in PX4's FRD frame (a world
        frame whose heading is arbitrary, not north) gives frame "RFU" (x right, y forward, z up).
        Velocities are kept only when they are given in the position's frame.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        The file is not a ULog file, has no data for ``topic`` (the message lists the topics it has),
        or no valid sample.

    Warns
    -----
    UserWarning
        The file is truncated (the samples up to the cut are returned); the estimator flags samples as
        invalid; position resets were undone, or could not be (no deltas logged, or several resets between
        two logged samples, of which only the last one's delta is logged); samples were dropped, sorted or
        de-duplicated (see :func:`hybridtraj.io._samples.make_track`).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"path must name an existing ULog file; got {str(p)!r}")
    topic = check_choice("topic", topic, ULOG_TOPICS)
    instance = check_int("instance", instance, 0)
    resets = check_choice("resets", resets, ULOG_RESETS)
    with p.open("rb") as fh:
        magic = fh.read(16)
    if magic[:7] != ULOG_MAGIC:
        raise ValidationError(f"{p.name}: not a ULog file (it starts with {magic[:8]!r}, a ULog file with b'ULog')")
    from pyulog import ULog
    from pyulog.core import ULogException

    said = io.StringIO()  # pyulog prints what it finds wrong with a file: passed on in the warning below
    try:
        with contextlib.redirect_stdout(said):
            ulog = ULog(str(p), message_name_filter_list=[topic])
    except (ULogException, OSError, struct.error, IndexError, KeyError, ValueError, UnicodeDecodeError) as exc:
        # a damaged definitions section fails in pyulog's parser with whatever it meets
        raise ValidationError(
            f"{p.name}: pyulog cannot read this ULog file ({type(exc).__name__}: {exc}); the file is damaged"
        ) from None
    missing = _bytes_missing(p)
    damaged = f"is truncated ({missing} bytes of its last message are missing)" if missing else "is corrupt"
    try:
        data = ulog.get_dataset(topic, instance).data
    except (IndexError, KeyError):
        present = _topics(p)
        if not present:  # the file, not the argument, is at fault
            why = (
                f"{damaged} and ends before its first one"
                if missing or ulog.file_corruption
                else "holds none (a recording stopped, or cut off, before its first sample?)"
            )
            raise ValidationError(f"{p.name}: a track needs logged samples; the file {why}") from None
        listed = ", ".join(present)
        raise ValidationError(
            f"topic must be a topic with data in {p.name}; got {topic!r} (instance {instance}); "
            f"topics present: {listed}"
        ) from None
    if missing or ulog.file_corruption:
        note = " ".join(said.getvalue().split())
        extra = f" (pyulog: {note[:300]})" if note else ""
        warnings.warn(f"{p.name} {damaged}; reading the samples that are complete{extra}", stacklevel=2)

    source = f"{p.name}, topic {topic}"
    stamp = data.get("timestamp_sample")
    if stamp is None or not np.all(np.asarray(stamp) > 0):  # older messages, or samples that do not set it
        stamp = data["timestamp"]
    t = np.asarray(stamp, dtype=np.float64) / 1e6
    pos = _fields(data, (("position[0]", "position[1]", "position[2]"), ("x", "y", "z")))
    vel = _fields(data, (("velocity[0]", "velocity[1]", "velocity[2]"), ("vx", "vy", "vz")))
    if pos is None:
        raise ValidationError(
            f"{source}: expected position fields x, y, z or position[0..2]; the topic has {', '.join(data)}"
        )
    frame = "ENU"
    if topic == "vehicle_odometry":
        frame, vel = _odometry_frames(data, vel, source)
    elif "xy_valid" in data and "z_valid" in data:
        invalid = int(((np.asarray(data["xy_valid"]) == 0) | (np.asarray(data["z_valid"]) == 0)).sum())
        if invalid:
            warnings.warn(
                f"{source}: the estimator flags {invalid} of {t.shape[0]} samples as invalid (xy_valid or z_valid "
                "is 0, usually before it converges); they are kept as logged",
                stacklevel=2,
            )
    if resets == "undo":
        if topic == "vehicle_odometry":
            _note_odometry_resets(data, t, source)
        else:
            pos = _undo_resets(data, t, pos, source)
    enu_vel = None if vel is None else _ned_to_enu(vel)
    hint = "PX4 stamps are microseconds, which the reader converts: this log's are in another unit"
    return make_track(t, _ned_to_enu(pos), enu_vel, frame=frame, name=p.stem, source=source, unit_hint=hint)


def _odometry_frames(data: dict[str, Any], vel: FloatArray | None, source: str) -> tuple[str, FloatArray | None]:
    """The track frame of a vehicle_odometry topic, and its velocities if they share the position's frame."""
    # PX4 >= 1.14: pose_frame / velocity_frame with NED = 1, FRD = 2; before: local_frame with NED = 0, FRD = 1
    key, codes = ("pose_frame", _NEW_FRAMES) if "pose_frame" in data else ("local_frame", _OLD_FRAMES)
    if key not in data:
        return "ENU", None  # no frame information: positions are NED by PX4's convention, velocities unknown
    values = np.unique(np.asarray(data[key]))
    if values.shape[0] != 1 or int(values[0]) not in codes:
        raise ValidationError(
            f"{source}: {key} must be NED ({_code_of(codes, 'ENU')}) or FRD ({_code_of(codes, 'RFU')}) throughout; "
            f"got the values {values.tolist()}"
        )
    code = int(values[0])
    vframe = np.unique(np.asarray(data.get("velocity_frame", [-1])))
    if vel is not None and not (vframe.shape[0] == 1 and int(vframe[0]) == code):
        vel = None  # in the body frame or unknown: not comparable with the positions
    return codes[code], vel


def _code_of(codes: dict[int, str], frame: str) -> int:
    """The PX4 frame code that maps to ``frame``."""
    return next(k for k, v in codes.items() if v == frame)


def _steps(counter: Any, order: np.ndarray) -> np.ndarray:
    """How many resets a uint8 counter says happened before each sample in time order (0 for the first)."""
    c = np.asarray(counter).astype(np.int64)[order]
    steps = np.zeros(c.shape[0], dtype=np.int64)
    steps[1:] = np.diff(c) % 256  # (255 -> 0 is one reset)
    return steps


def _times(t: FloatArray, at: np.ndarray) -> str:
    """The first few of the times ``t[at]`` (``t`` sorted), in seconds from the first sample, for a message."""
    listed = ", ".join(f"{x:.3f} s" for x in (t[at[:_LISTED]] - t[0]).tolist())
    return listed + (", ..." if at.shape[0] > _LISTED else "")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _undo_resets(data: dict[str, Any], t: FloatArray, pos: FloatArray, source: str) -> FloatArray:
    """NED positions with vehicle_local_position's position resets undone (see the module docstring)."""
    order = np.argsort(t, kind="stable")  # resets are between samples in time, whatever the file order
    ts = t[order]
    shift = np.zeros_like(pos)  # in time order: the deltas of the resets at or before each sample
    undone: list[str] = []
    failed: list[str] = []
    n_undone = 0
    biggest = 0.0
    for kind, counter, fields, axes in _POSITION_RESETS:
        if counter not in data:
            continue
        steps = _steps(data[counter], order)
        at = np.flatnonzero(steps)  # the first sample after each reset (or resets)
        if at.size == 0:
            continue
        if not all(f in data for f in fields):
            failed.append(
                f"{_plural(at.size, kind + ' reset')} (at {_times(ts, at)}) kept as logged: {counter} "
                f"changes but the topic has no {', '.join(fields)}"
            )
            continue
        delta = np.column_stack([np.asarray(data[f], dtype=np.float64)[order][at] for f in fields])
        known = np.isfinite(delta).all(axis=1)
        jumps = np.zeros((pos.shape[0], len(axes)))
        jumps[at[known]] = delta[known]
        shift[:, axes] = np.cumsum(jumps, axis=0)
        if known.any():
            n_undone += int(known.sum())
            biggest = max(biggest, float(np.max(np.linalg.norm(delta[known], axis=1))))
            undone.append(f"{int(known.sum())} {kind} at {_times(ts, at[known])}")
        if not known.all():
            failed.append(
                f"{_plural(int((~known).sum()), kind + ' reset')} (at {_times(ts, at[~known])}) kept as "
                "logged: the delta logged is not finite"
            )
        several = int((steps[at[known]] > 1).sum())
        if several:
            failed.append(
                f"{counter} changes by more than 1 at {_plural(several, 'sample')} (several resets between two logged "
                "samples): only the last reset's delta is logged, so the jumps of those before it, unless in the "
                "same estimator update, are kept"
            )
    if undone:
        warnings.warn(
            f"{source}: undid {_plural(n_undone, 'position reset')} of the estimator ({'; '.join(undone)}; the "
            f"largest {biggest:.3g} m; times from the first sample): the positions are continuous, in the frame of "
            "the first sample, velocities as logged; resets='keep' keeps the jumps",
            stacklevel=3,
        )
    if failed:
        warnings.warn(f"{source}: " + "; ".join(failed), stacklevel=3)
    out = pos.copy()
    out[order] -= shift
    return out


def _note_odometry_resets(data: dict[str, Any], t: FloatArray, source: str) -> None:
    """Warn of the resets a vehicle_odometry topic counts and cannot undo."""
    if "reset_counter" not in data:
        return
    order = np.argsort(t, kind="stable")
    ts = t[order]
    steps = _steps(data["reset_counter"], order)
    at = np.flatnonzero(steps)
    if at.size:
        warnings.warn(
            f"{source}: reset_counter changes at {_plural(at.size, 'sample')} ({_times(ts, at)} from the first), the "
            "estimator's resets of attitude, velocity or position; vehicle_odometry logs no deltas, so any jump in "
            "position is kept as logged (topic vehicle_local_position has the deltas, and read_ulog undoes them)",
            stacklevel=3,
        )
