"""One entry point for every log format: :func:`load_track` looks at the file and calls its reader.

=====================================  ==========  =========================================
file                                   format      reader
=====================================  ==========  =========================================
``.ulg`` (starts with ``ULog``)        ``ulog``    :func:`~hybridtraj.io.read_ulog`
``.bag`` (starts with ``#ROSBAG``)     ``ros1``    :func:`~hybridtraj.io.read_rosbag`
directory with ``metadata.yaml``,      ``ros2``    :func:`~hybridtraj.io.read_rosbag`
a ``.db3`` or a ``.mcap`` file
``.csv`` with ``#timestamp`` header    ``euroc``   :func:`~hybridtraj.io.read_euroc`
other ``.csv`` (``t,x,y,z`` header)    ``csv``     :func:`~hybridtraj.io.read_csv`
``.txt`` / ``.tum``                    ``tum``     :func:`~hybridtraj.io.read_tum`
=====================================  ==========  =========================================

The first bytes decide for the binary formats whatever the suffix (a ULog file named ``.bin`` is
read as a ULog); a binary suffix whose file does not start with its format's magic bytes is an error. A
ROS 2 bag's ``metadata.yaml`` stands for its directory, and a directory without one is read through its
one ``.db3`` or ``.mcap`` file.
"""

from __future__ import annotations

import os
from pathlib import Path

from .._validation import describe
from ..exceptions import ValidationError
from ..types import Track
from ._bag1_salvage import ROS1_MAGIC
from .csv import read_csv
from .rosbag import is_ros2_metadata, read_rosbag
from .tum import is_euroc_header, read_euroc, read_tum
from .ulog import ULOG_MAGIC, read_ulog

__all__ = ["load_track", "detect_format", "FORMATS", "TOPIC_FORMATS"]

#: Formats :func:`detect_format` names.
FORMATS = ("ulog", "ros1", "ros2", "euroc", "csv", "tum")
#: Formats whose files hold several topics, so that ``topic`` applies.
TOPIC_FORMATS = ("ulog", "ros1", "ros2")

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_MAGIC = {"ulog": ULOG_MAGIC, "ros1": ROS1_MAGIC, "mcap": _MCAP_MAGIC, "sqlite": _SQLITE_MAGIC}
#: What a file whose first bytes are a format's magic is, and the suffix its reader wants.
_NAMES = {
    "ulog": ("a PX4 ULog", ".ulg"),
    "ros1": ("a ROS 1 bag", ".bag"),
    "mcap": ("an MCAP file (a ROS 2 bag's storage)", ".mcap"),
    "sqlite": ("an SQLite database (a ROS 2 bag's storage?)", ".db3"),
}
_SUFFIX = {".ulg": "ulog", ".bag": "ros1", ".mcap": "mcap", ".db3": "sqlite"}
_SUPPORTED = (
    "a PX4 ULog (.ulg), a ROS 1 bag (.bag), a ROS 2 bag (a directory with metadata.yaml, or a .db3 or .mcap "
    "file), a CSV (.csv with a t,x,y,z header, or EuRoC ground truth), or a TUM trajectory (.txt, .tum)"
)


def _magic_kind(head: bytes) -> str | None:
    return next((kind for kind, magic in _MAGIC.items() if head.startswith(magic)), None)


def detect_format(path: str | os.PathLike[str]) -> str:
    """The format of a log file, one of :data:`FORMATS` (see the module docstring).

    Parameters
    ----------
    path : path-like
        The log file, or a ROS 2 bag directory.

    Returns
    -------
    str
        "ulog", "ros1", "ros2", "euroc", "csv" or "tum".

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        The file is of no supported format, or its suffix promises a format its content is not.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a path (str or os.PathLike); got {describe(path)}")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"path must name an existing log file or ROS 2 bag directory; got {str(p)!r}")
    if p.is_dir():
        if (p / "metadata.yaml").is_file() or any(p.glob("*.db3")) or any(p.glob("*.mcap")):
            return "ros2"
        raise ValidationError(
            f"path {p.name!r} is a directory without metadata.yaml, .db3 or .mcap files; {_SUPPORTED}"
        )
    if is_ros2_metadata(p):  # a ROS 2 bag's metadata.yaml, given for its directory
        return "ros2"
    with p.open("rb") as fh:  # the magic numbers, or a text file's first lines
        head = fh.read(4096)
    kind = _magic_kind(head)
    suffix = p.suffix.lower()
    expected = _SUFFIX.get(suffix)
    if expected is not None and kind != expected:
        what = "the file is damaged or not of that format"
        if kind is not None:
            what = "it is {}: name it {}".format(*_NAMES[kind])
        raise ValidationError(
            f"{p.name}: a {suffix} file must start with {_MAGIC[expected]!r}; it starts with {head[:8]!r} ({what})"
        )
    if kind is not None:
        return {"mcap": "ros2", "sqlite": "ros2"}.get(kind, kind)
    if suffix == ".csv":  # (is_euroc_header looks past blank lines and a byte-order mark, as Excel writes)
        return "euroc" if is_euroc_header(head.decode("utf-8", errors="replace")) else "csv"
    if suffix in (".txt", ".tum"):
        return "tum"
    raise ValidationError(
        f"{p.name}: cannot tell the format from the suffix {suffix!r} or the first bytes; {_SUPPORTED}"
    )


def load_track(
    path: str | os.PathLike[str],
    topic: str | None = None,
    *,
    index: int | None = None,
    instance: int | None = None,
    time_scale: float = 1.0,
    resets: str | None = None,
) -> Track:
    """Read a track from any supported log (see the module docstring for the dispatch).

    Parameters
    ----------
    path : path-like
        The log file, or a ROS 2 bag directory.
    topic : str, optional
        For ULog files: ``"vehicle_local_position"`` (default) or ``"vehicle_odometry"``; for bags: the
        pose topic (default: the bag's only pose topic). Not allowed for CSV and TUM files.
    index : int, optional
        For bags with a ``geometry_msgs/msg/PoseArray`` topic: which pose (target) to read.
    instance : int, optional
        For ULog files: the topic's multi-instance id (default 0, the first estimator).
    time_scale : float
        For CSV and TUM files: seconds per unit of their time column (1e-9 for nanoseconds). The binary
        formats and EuRoC files state their unit, so it must stay 1 for them.
    resets : {"undo", "keep"}, optional
        For ULog files: undo the estimator's position resets (default; the jumps EKF2 makes when it
        re-acquires GPS or switches its height source) or keep the estimate as logged. See
        :func:`~hybridtraj.io.read_ulog`.

    Returns
    -------
    Track
        Times in seconds, positions in metres. ULog tracks are converted to ENU; bags keep the frame
        of their ``header.frame_id``; TUM and EuRoC tracks are in frame "world"; a CSV is read as is
        (frame "ENU").

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        Unknown format, unknown topic (the message lists the topics present), ``topic``, ``index``,
        ``instance``, ``resets`` or ``time_scale`` for a format without them, no valid sample, or times whose median
        step is 1,000 s or more (not seconds). ``ValidationError`` is a ``ValueError``.

    Warns
    -----
    UserWarning
        Samples were dropped (not finite), sorted or de-duplicated, a truncated file was read as far
        as it is complete, or a ULog estimate's position resets were undone.

    Examples
    --------
    >>> from hybridtraj import load_track
    >>> track = load_track("flight.ulg")                              # doctest: +SKIP
    >>> track = load_track("run.bag", topic="groundtruth")            # doctest: +SKIP
    >>> track = load_track("tracker_bag/", topic="/targets", index=2)  # doctest: +SKIP
    """
    fmt = detect_format(path)
    p = Path(path)
    if fmt not in TOPIC_FORMATS and topic is not None:
        raise ValidationError(f"topic applies to ULog files and bags; {p.name} is a {fmt} file, so pass topic=None")
    if fmt not in ("ros1", "ros2") and index is not None:
        raise ValidationError(f"index applies to bags with a PoseArray topic; {p.name} is a {fmt} file")
    if fmt != "ulog" and instance is not None:
        raise ValidationError(f"instance applies to ULog files; {p.name} is a {fmt} file, so pass instance=None")
    if fmt != "ulog" and resets is not None:
        raise ValidationError(f"resets applies to ULog files; {p.name} is a {fmt} file, so pass resets=None")
    if fmt not in ("csv", "tum") and time_scale != 1.0:
        raise ValidationError(
            f"time_scale applies to CSV and TUM files; {p.name} is a {fmt} file, whose times are converted by "
            f"its reader; got time_scale={time_scale!r}"
        )
    if fmt == "ulog":
        inst = 0 if instance is None else instance
        undo = "undo" if resets is None else resets
        if topic is None:
            return read_ulog(p, instance=inst, resets=undo)
        return read_ulog(p, topic, instance=inst, resets=undo)
    if fmt == "ros1":
        return read_rosbag(p, topic, index=index)
    if fmt == "ros2":
        return read_rosbag(p, topic, index=index)  # (a directory without metadata.yaml: its one storage file)
    if fmt == "euroc":
        return read_euroc(p)
    if fmt == "tum":
        return read_tum(p, time_scale=time_scale)
    return read_csv(p, time_scale=time_scale)
