"""PX4 ULog flight logs (``.ulg``), read with pyulog.

PX4 logs its position estimate in a local NED frame (x north, y east, z down, metres). A track is
z-up, so the reader converts to ENU::

    x_enu = y_ned,   y_enu = x_ned,   z_enu = -z_ned        (velocities likewise)

and turns the microsecond ``timestamp_sample`` field (when the message has one, set on every sample: the
time the estimate is of) or else ``timestamp`` (when it was published) into seconds (``/ 1e6``). pyulog
is imported when a file is read, not when :mod:`hybridtraj` is.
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

__all__ = ["read_ulog", "ULOG_TOPICS", "ULOG_MAGIC"]

#: Topics :func:`read_ulog` understands.
ULOG_TOPICS = ("vehicle_local_position", "vehicle_odometry")
#: The first bytes of every ULog file.
ULOG_MAGIC = b"ULog\x01\x12\x35"

# vehicle_odometry frame codes -> the frame of the converted track (FRD: a world frame of arbitrary heading,
# which becomes RFU: x right, y forward, z up)
_NEW_FRAMES = {1: "ENU", 2: "RFU"}  # pose_frame, PX4 >= 1.14
_OLD_FRAMES = {0: "ENU", 1: "RFU"}  # local_frame, before PX4 1.14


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
        invalid; samples were dropped, sorted or de-duplicated (see :func:`hybridtraj.io._samples.make_track`).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"path must name an existing ULog file; got {str(p)!r}")
    topic = check_choice("topic", topic, ULOG_TOPICS)
    instance = check_int("instance", instance, 0)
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
