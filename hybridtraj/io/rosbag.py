"""ROS 1 bags and ROS 2 bags (sqlite3 or MCAP storage), read with rosbags' ``AnyReader``.

One topic of one of the pose types below becomes a track. Times are the messages' header stamps,
``stamp.sec + stamp.nanosec * 1e-9`` (s); positions stay in the bag's frame, whose name (the header's
``frame_id``) becomes the track's frame, since a bag does not say which way is up. rosbags is
imported when a bag is read, not when :mod:`hybridtraj` is.

A ROS 1 bag without its index (a recording that was cut off) is read record by record
(:mod:`hybridtraj.io._bag1_salvage`) with a warning; so is a cut-off MCAP file
(:mod:`hybridtraj.io._mcap_salvage`), and a cut-off sqlite3 database from the leaf pages that remain
(:mod:`hybridtraj.io._sqlite_salvage`). A bag whose damaged bytes make rosbags fail while reading it (an
index entry that no longer matches its record, a connection id or a page SQLite refuses) is read the same
way; messages whose bytes cannot be decoded are skipped and counted in the warning. A ROS 1 bag need not be
named ``*.bag``: ``name.bag.active`` (what ``rosbag record`` leaves when it is stopped abruptly) and
``NAME.BAG`` are read too.
"""

from __future__ import annotations

import os
import sqlite3
import struct
import tempfile
import warnings
from pathlib import Path

from .._validation import check_int
from ..exceptions import ValidationError
from ..types import Track
from ._bag1_salvage import ROS1_MAGIC
from ._rosbag_salvaged import _read_mcap_salvaged, _read_salvaged, _read_sqlite_salvaged
from ._rosbag_topics import POSE_TYPES, IndexNotApplicable, _choose_topic, _collect, _inside_rosbags, _stem

__all__ = ["read_rosbag", "POSE_TYPES", "IndexNotApplicable", "ros2_target", "is_ros2_metadata"]


def read_rosbag(path: str | os.PathLike[str], topic: str | None = None, *, index: int | None = None) -> Track:
    """Read one pose topic of a ROS 1 or ROS 2 bag as a track.

    Parameters
    ----------
    path : path-like
        A ROS 1 ``.bag`` file, a ROS 2 bag directory (with ``metadata.yaml``) or its ``metadata.yaml``, or a
        ROS 2 storage file (``.db3`` or ``.mcap``; a directory without ``metadata.yaml`` is read through its
        one storage file).
    topic : str, optional
        The topic; None reads the bag's only topic of a type in :data:`POSE_TYPES` (of those with messages,
        when several are listed but only one holds any).
    index : int, optional
        Which pose of a ``geometry_msgs/msg/PoseArray`` topic (one target of a multi-target log);
        messages without a pose at ``index`` are skipped with a warning. May be None when every message
        holds exactly one pose.

    Returns
    -------
    Track
        ``times`` (N,) header stamps in seconds, ``positions`` (N, 3) in metres, in the frame named by
        ``header.frame_id`` ("unknown" when empty). ``nav_msgs/msg/Odometry`` also gives ``velocities``
        (m/s) when its twist is in the header's frame (``child_frame_id`` empty or equal to it). A
        ``geometry_msgs/msg/TransformStamped`` gives its translation: where the ``child_frame_id`` (the body a
        motion-capture system tracks) is in ``header.frame_id``.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        The bag cannot be read, ``topic`` is not in it or is not a pose type (the message lists the
        topics with their types), the frames differ between messages, or no valid sample is left.

    Warns
    -----
    UserWarning
        A ROS 1 bag lacks its index, a ROS 2 bag's MCAP or sqlite3 file was cut off, or rosbags failed on
        damaged bytes (what is complete is read; messages that cannot be decoded are skipped and counted);
        samples were dropped, sorted or de-duplicated.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"path must name an existing bag (file or ROS 2 directory); got {str(p)!r}")
    p = ros2_target(p)
    if index is not None:
        index = check_int("index", index, 0)
    is_ros1 = False
    if p.is_file():
        with p.open("rb") as fh:
            is_ros1 = fh.read(len(ROS1_MAGIC)) == ROS1_MAGIC
    if is_ros1 and p.suffix != ".bag":  # "x.bag.active" (a recording cut off), "X.BAG": rosbags needs ".bag"
        with tempfile.TemporaryDirectory() as tmp:
            link = Path(tmp) / f"{p.name.split('.')[0] or 'bag'}.bag"
            try:
                link.symlink_to(p.resolve())
            except OSError:  # no symbolic links here: the record walk reads any bag, indexed or not
                return _read_salvaged(p, topic, index, "it opens only files named *.bag", "cannot be opened by rosbags")
            return _read_rosbag(link, p, topic, index, is_ros1)
    return _read_rosbag(p, p, topic, index, is_ros1)


def is_ros2_metadata(p: Path) -> bool:
    """Whether ``p`` is a ROS 2 bag's ``metadata.yaml`` (which stands for its directory)."""
    if p.name != "metadata.yaml" or not p.is_file():
        return False
    with p.open("rb") as fh:
        return b"rosbag2_bagfile_information" in fh.read(4096)


def ros2_target(p: Path) -> Path:
    """What rosbags opens for a ROS 2 bag: the directory with metadata.yaml (given, or its metadata.yaml given),
    a storage file, or the one storage file of a directory without metadata.yaml. Other paths are returned as
    they are."""
    if is_ros2_metadata(p):
        return p.parent
    if not p.is_dir() or (p / "metadata.yaml").is_file():
        return p
    files = sorted([*p.glob("*.db3"), *p.glob("*.mcap")])
    if len(files) != 1:
        raise ValidationError(
            f"path {p.name!r} must be a ROS 2 bag directory with metadata.yaml, or hold exactly one .db3 or .mcap "
            f"file; it holds {', '.join(f.name for f in files) or 'none'} and no metadata.yaml"
        )
    return files[0]


def _rosbags_errors() -> tuple[type[BaseException], ...]:
    """What rosbags (and the apsw it reads sqlite3 with) raise on a damaged bag, beyond its own errors:
    they are caught only when raised inside rosbags (:func:`_inside_rosbags`), so that this module's own
    errors (a topic that is not in the bag, frames that differ) pass."""
    import apsw

    return (
        AssertionError,
        AttributeError,
        KeyError,
        IndexError,
        TypeError,
        ValueError,
        OverflowError,
        MemoryError,  # a damaged length that rosbags tries to read
        OSError,  # a damaged offset that rosbags seeks to
        struct.error,
        apsw.Error,
        sqlite3.Error,
    )


def _read_rosbag(p: Path, shown: Path, topic: str | None, index: int | None, is_ros1: bool) -> Track:
    """Read the bag at ``p`` with rosbags, falling back to the salvage readers; ``shown`` names it."""
    if not is_ros1:
        _warn_unread_wal(p)
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError
    from rosbags.serde import SerdeError
    from rosbags.typesys import Stores, TypesysError, get_typestore

    try:
        with AnyReader([p], default_typestore=get_typestore(Stores.LATEST)) as reader:
            topics = {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}
            chosen = _choose_topic(topics, topic, shown.name)
            msgtype = str(topics[chosen][0])
            conns = [c for c in reader.connections if c.topic == chosen]
            msgs = ((reader.deserialize(raw, c.msgtype), t) for c, t, raw in reader.messages(connections=conns))
            return _collect(msgs, msgtype, index, _stem(shown), f"{shown.name}, topic {chosen}")
    except (SerdeError, TypesysError, AnyReaderError, Ros1ReaderError, Ros2ReaderError) as exc:  # opening, or later
        error = str(exc) or type(exc).__name__
    except _rosbags_errors() as exc:
        if not _inside_rosbags(exc):
            raise
        error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__  # damaged bytes met on the way
    if is_ros1:
        return _read_salvaged(shown, topic, index, error)
    mcap = [p] if p.suffix == ".mcap" else (sorted(p.glob("*.mcap")) if p.is_dir() else [])
    if len(mcap) == 1:
        return _read_mcap_salvaged(mcap[0], p, topic, index, error)
    db3 = [p] if p.suffix == ".db3" else (sorted(p.glob("*.db3")) if p.is_dir() else [])
    if len(db3) == 1:
        return _read_sqlite_salvaged(db3[0], p, topic, index, error)
    raise ValidationError(f"{p.name}: rosbags cannot read this ROS 2 bag ({error})")


def _warn_unread_wal(p: Path) -> None:
    """Warn when a sqlite3 bag's write-ahead log holds data: rows committed there but not yet checkpointed
    into the database (rosbag2's resilient profile, a recording stopped abruptly) are read by neither
    rosbags nor the salvage."""
    for db3 in [p] if p.suffix == ".db3" else (sorted(p.glob("*.db3")) if p.is_dir() else []):
        wal = db3.with_name(db3.name + "-wal")
        if wal.is_file() and wal.stat().st_size > 0:
            warnings.warn(
                f"{db3.name}: its write-ahead log {wal.name} holds {wal.stat().st_size} bytes not yet in the database; "
                "the messages in it are not read (open the database once with sqlite3 to move them in)",
                stacklevel=5,
            )
