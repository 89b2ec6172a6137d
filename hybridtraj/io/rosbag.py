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
import traceback
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import check_int
from ..exceptions import ValidationError
from ..types import Track
from ._bag1_salvage import ROS1_MAGIC, salvage_ros1
from ._mcap_salvage import ZSTD_MAGIC, salvage_mcap, zstd_decompress
from ._samples import make_track
from ._sqlite_salvage import salvage_sqlite

__all__ = ["read_rosbag", "POSE_TYPES", "ros2_target", "is_ros2_metadata"]

#: Message types :func:`read_rosbag` turns into tracks (ROS 2 names; ROS 1 bags use the same types).
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseArray",
    "geometry_msgs/msg/TransformStamped",  # motion capture (vicon_bridge): the child frame's origin
    "geometry_msgs/msg/PointStamped",  # a tracker's position alone
)
_POSE_ARRAY = "geometry_msgs/msg/PoseArray"


class IndexNotApplicable(ValidationError):
    """``index`` was given for a topic that is not a PoseArray (an option that does not fit this log)."""


def _listing(topics: dict[str, tuple[str | None, int]]) -> str:
    if not topics:
        return "none"
    return ", ".join(f"{name} ({typ}, {count} messages)" for name, (typ, count) in sorted(topics.items()))


def _choose_topic(topics: dict[str, tuple[str | None, int]], topic: str | None, where: str) -> str:
    """The topic to read: the one asked for, or the only pose topic of the bag."""
    if topic is None:
        poses = [name for name, (typ, _) in topics.items() if typ in POSE_TYPES]
        if len(poses) > 1:  # a topic recorded but never published is no choice (ros2 bag record -a lists those)
            poses = [name for name in poses if topics[name][1] > 0] or poses
        if len(poses) == 1:
            return poses[0]
        why = "it has several" if poses else "it has none"
        raise ValidationError(
            f"topic must name one pose topic of {where} ({', '.join(POSE_TYPES)}); got None and {why}; "
            f"pass topic=... (--topic on the command line); topics present: {_listing(topics)}"
        )
    if not isinstance(topic, str):
        raise TypeError(f"topic must be a string or None; got {type(topic).__name__} {topic!r}")
    for name in (topic, "/" + topic.lstrip("/"), topic.lstrip("/")):
        if name in topics:
            typ = topics[name][0]
            if typ not in POSE_TYPES:
                px4 = (
                    " (PX4's own messages, bridged to ROS 2: read the flight's ULog instead)"
                    if str(typ).startswith("px4_msgs/")
                    else ""
                )
                raise ValidationError(
                    f"topic {name!r} of {where} holds {typ}; a track needs one of {', '.join(POSE_TYPES)}{px4}"
                )
            return name
    raise ValidationError(f"topic must be a topic of {where}; got {topic!r}; topics present: {_listing(topics)}")


def _point(p: Any) -> tuple[float, float, float]:
    return (float(p.x), float(p.y), float(p.z))


def _collect(messages: Iterable[tuple[Any, int]], msgtype: str, index: int | None, name: str, source: str) -> Track:
    """A track from (deserialised message, receive time in ns) pairs of one pose topic."""
    if index is not None and msgtype != _POSE_ARRAY:
        raise IndexNotApplicable(f"index selects a pose of a {_POSE_ARRAY} topic; {source} holds {msgtype}")
    sec, nsec, recv, frames, pos, vel = [], [], [], [], [], []
    poses: list[list[tuple[float, float, float]]] = []
    twist_frames_match = True
    try:
        for msg, recv_ns in messages:
            stamp = msg.header.stamp
            sec.append(int(stamp.sec))
            nsec.append(int(stamp.nanosec))
            recv.append(int(recv_ns))
            frames.append(str(msg.header.frame_id))
            if msgtype == "geometry_msgs/msg/PoseStamped":
                pos.append(_point(msg.pose.position))
            elif msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
                pos.append(_point(msg.pose.pose.position))
            elif msgtype == "geometry_msgs/msg/TransformStamped":
                pos.append(_point(msg.transform.translation))
            elif msgtype == "geometry_msgs/msg/PointStamped":
                pos.append(_point(msg.point))
            elif msgtype == "nav_msgs/msg/Odometry":
                pos.append(_point(msg.pose.pose.position))
                vel.append(_point(msg.twist.twist.linear))
                twist_frames_match &= msg.child_frame_id in ("", msg.header.frame_id)
            else:
                poses.append([_point(q.position) for q in msg.poses])
    except AttributeError as exc:  # a message type whose fields are not the pose type's
        if _inside_rosbags(exc):
            raise
        raise ValidationError(
            f"{source}: the messages do not have the fields of {msgtype}, the type the bag declares (its message "
            f"definition is damaged?): {exc}"
        ) from None
    if not sec:
        raise ValidationError(f"{source}: a track needs at least 1 valid sample; the topic has no messages")

    keep = np.ones(len(sec), dtype=bool)
    if msgtype == _POSE_ARRAY:
        sizes = np.array([len(q) for q in poses])
        if sizes.max() == 0:
            raise ValidationError(f"{source}: a track needs at least 1 valid sample; no PoseArray holds a pose")
        if index is None:
            if not np.all(sizes == 1):
                raise ValidationError(
                    f"index must choose a target of {source}: its PoseArray messages hold {sizes.min()} to "
                    f"{sizes.max()} poses; pass index=0..{max(sizes.max() - 1, 0)}"
                )
            index = 0
        if not (sizes > index).any():  # every message would be skipped: the index is out of range
            raise ValidationError(
                f"index must choose a target of {source}: its PoseArray messages hold {sizes.min()} to "
                f"{sizes.max()} poses; got index={index}, past all of them (pass index=0..{max(sizes.max() - 1, 0)})"
            )
        keep = sizes > index
        n_short = int((~keep).sum())
        if n_short:
            warnings.warn(
                f"{source}: skipped {n_short} of {len(sizes)} messages with no pose at index {index}", stacklevel=3
            )
        pos = [q[index] for q, k in zip(poses, keep, strict=True) if k]

    frame_ids = sorted({f for f, k in zip(frames, keep, strict=True) if k})
    if len(frame_ids) > 1:
        raise ValidationError(
            f"{source}: the messages' header.frame_id must be one frame for one track; got {', '.join(frame_ids)}"
        )
    frame = frame_ids[0] if frame_ids and frame_ids[0] else "unknown"
    s, ns = np.array(sec, dtype=np.int64)[keep], np.array(nsec, dtype=np.int64)[keep]
    if s.shape[0] and not (s.any() or ns.any()):
        warnings.warn(f"{source}: every header stamp is zero; using the bag's receive times instead", stacklevel=3)
        r = np.array(recv, dtype=np.int64)[keep]
        s, ns = r // 10**9, r % 10**9
    times = s.astype(np.float64) + ns.astype(np.float64) * 1e-9
    velocities = np.array(vel)[keep] if vel and twist_frames_match else None
    hint = "Header stamps are sec + nanosec, which the reader converts: the publisher stamped them in another unit"
    positions = np.array(pos, dtype=np.float64).reshape(-1, 3)
    return make_track(times, positions, velocities, frame=frame, name=name, source=source, unit_hint=hint)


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


def _stem(p: Path) -> str:
    """The track's name: the file's stem, without the ".bag" of a "name.bag.active" recording."""
    return p.name[: -len(".bag.active")] if p.name.lower().endswith(".bag.active") else p.stem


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


def _inside_rosbags(exc: BaseException) -> bool:
    """Whether ``exc`` was raised in rosbags' code (or below it), not in this module's."""
    import rosbags  # a namespace package: its directories, not a file

    homes = [Path(d).resolve() for d in rosbags.__path__]
    frames = traceback.extract_tb(exc.__traceback__)
    return any(Path(f.filename).resolve().is_relative_to(h) for f in frames for h in homes)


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


def _keep(topic: str | None) -> Callable[[str, str], bool]:
    """Which topics' payloads a salvage reader keeps: those ``topic`` may name, or every pose topic."""
    if topic is None or not isinstance(topic, str):
        return lambda name, typ: typ in POSE_TYPES
    names = {topic, "/" + topic.lstrip("/"), topic.lstrip("/")}
    return lambda name, typ: name in names


_DECODE_ERRORS = (ValueError, KeyError, IndexError, TypeError, AssertionError, OverflowError, struct.error)


def _decoded(decode: Callable[[Any], Any], messages: Iterable[tuple[int, Any]]) -> tuple[list[tuple[Any, int]], int]:
    """The messages that decode, as (message, time ns), and how many did not (their bytes are damaged)."""
    from rosbags.serde import SerdeError

    out, bad = [], 0
    for t, raw in messages:
        try:
            out.append((decode(raw), t))
        except (SerdeError, *_DECODE_ERRORS):
            bad += 1
    return out, bad


def _uncompressed(raw: bytes) -> bytes:
    """A message's CDR bytes; a bag recorded with compression mode MESSAGE holds each one as a zstd frame."""
    if not raw.startswith(ZSTD_MAGIC):
        return raw
    try:
        return zstd_decompress(raw)
    except Exception as exc:  # noqa: BLE001  # the zstd modules raise their own errors on damaged bytes
        raise ValueError(f"a damaged zstd frame ({exc})") from None


def _none_decoded(p: Path, chosen: str, msgs: list[tuple[Any, int]], bad: int) -> None:
    if bad and not msgs:
        raise ValidationError(
            f"{p.name}: none of the {bad} complete messages of {chosen} can be decoded (their bytes are damaged)"
        )


def _skipped(n: int) -> str:
    return f"; skipped {n} that cannot be decoded (damaged bytes)" if n else ""


def _read_sqlite_salvaged(db3: Path, p: Path, topic: str | None, index: int | None, error: str) -> Track:
    """Read the complete messages of a cut-off or damaged sqlite3 bag from the leaf pages of its database."""
    bag = salvage_sqlite(db3, _keep(topic))
    what = "is truncated" if bag.truncated else "cannot be read by rosbags"
    how = "from the pages of its sqlite3 database that remain"
    if bag.damaged:
        how += f" ({bag.damaged} damaged rows of its messages table, of topics unknown, were left out)"
    elif not bag.truncated and p.suffix == ".db3" and any(raw.startswith(ZSTD_MAGIC) for _, _, raw in bag.messages):
        # a whole database of per-message compressed messages, given without the metadata.yaml that says so
        what = "holds zstd-compressed messages, which rosbags reads only with the bag's metadata.yaml"
        how = "from its sqlite3 database (nothing was found damaged; give the bag's directory to avoid this)"
    return _read_cdr_records(p, bag.topics, bag.counts, bag.messages, topic, index, error, what, how)


def _read_mcap_salvaged(mcap: Path, p: Path, topic: str | None, index: int | None, error: str) -> Track:
    """Read the complete messages of a cut-off MCAP file, record by record."""
    bag = salvage_mcap(mcap, _keep(topic))
    what = "is truncated" if bag.truncated else "cannot be read by rosbags"
    return _read_cdr_records(p, bag.channels, bag.counts, bag.messages, topic, index, error, what, "record by record")


def _read_cdr_records(
    p: Path,
    channels: dict[int, tuple[str, str]],
    counts: dict[int, int],
    messages: list[tuple[int, int, bytes]],
    topic: str | None,
    index: int | None,
    error: str,
    what: str,
    how: str,
) -> Track:
    """One topic of salvaged ROS 2 messages (channel id -> (topic, type); complete messages per channel;
    (channel id, time ns, CDR) of the kept channels)."""
    from rosbags.typesys import Stores, get_typestore

    if not sum(counts.values()):
        raise ValidationError(f"{p.name}: rosbags cannot read this ROS 2 bag ({error}) and no message is recoverable")
    topics: dict[str, tuple[str | None, int]] = {}
    for cid, (name, typ) in channels.items():
        topics[name] = (typ, topics.get(name, (typ, 0))[1] + counts.get(cid, 0))
    chosen = _choose_topic(topics, topic, p.name)
    ids = {cid for cid, (name, _) in channels.items() if name == chosen}
    msgtype = str(topics[chosen][0])
    store = get_typestore(Stores.LATEST)
    msgs, bad = _decoded(
        lambda raw: store.deserialize_cdr(_uncompressed(raw), msgtype), ((t, raw) for c, t, raw in messages if c in ids)
    )
    said = f"{p.name} {what} (rosbags: {error}); read the {len(msgs) + bad} complete messages of {chosen} {how}"
    return _salvaged_track(p, chosen, msgtype, msgs, bad, index, said, stacklevel=6)


def _read_salvaged(p: Path, topic: str | None, index: int | None, error: str, what: str | None = None) -> Track:
    """Read a ROS 1 bag without its index (or one rosbags cannot read), record by record."""
    from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

    listed = salvage_ros1(p, None)
    if not listed.connections:
        raise ValidationError(f"{p.name}: rosbags cannot read this ROS 1 bag ({error}) and no message is recoverable")
    topics: dict[str, tuple[str | None, int]] = {}
    for cid, (name, typ, _) in listed.connections.items():
        topics[name] = (typ, topics.get(name, (typ, 0))[1] + listed.counts.get(cid, 0))
    chosen = _choose_topic(topics, topic, p.name)
    bag = salvage_ros1(p, chosen, listed.connections)
    if what is None:
        what = "is truncated" if bag.truncated else "cannot be read through its index"
    store = get_typestore(Stores.EMPTY)
    for _, typ, msgdef in {bag.connections[c] for c, _, _ in bag.messages}:
        try:
            store.register(get_types_from_msg(msgdef, typ))
        except TypesysError:  # a damaged message definition: the standard type of that name, if there is one
            pass
    noetic = get_typestore(Stores.ROS1_NOETIC)
    msgtype = str(topics[chosen][0])
    conn = bag.connections

    def decode(rec: tuple[int, bytes]) -> Any:
        typ = conn[rec[0]][1]
        return (store if typ in store.types else noetic).deserialize_ros1(rec[1], typ)

    msgs, bad = _decoded(decode, ((t, (cid, raw)) for cid, t, raw in bag.messages))
    said = f"{p.name} {what} (rosbags: {error}); read the {len(bag.messages)} complete messages of {chosen}"
    said += " record by record"
    return _salvaged_track(p, chosen, msgtype, msgs, bad, index, said, stacklevel=5)


def _salvaged_track(
    p: Path,
    chosen: str,
    msgtype: str,
    msgs: list[tuple[Any, int]],
    bad: int,
    index: int | None,
    said: str,
    stacklevel: int,
) -> Track:
    """The track of the decoded salvaged messages ``msgs`` of topic ``chosen``, with the warning ``said`` (and
    how many of them could not be decoded, ``bad``); a ValidationError if none could."""
    _none_decoded(p, chosen, msgs, bad)
    warnings.warn(said + _skipped(bad), stacklevel=stacklevel)
    return _collect(msgs, msgtype, index, _stem(p), f"{p.name}, topic {chosen}")
