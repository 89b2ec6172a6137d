"""The pose topics of a ROS bag (:mod:`hybridtraj.io.rosbag`): which topic to read, and the track of its
deserialised messages, for rosbags' reader and the salvage readers alike."""

from __future__ import annotations

import traceback
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ValidationError
from ..types import Track
from ._samples import make_track

__all__ = ["POSE_TYPES", "IndexNotApplicable"]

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


def _stem(p: Path) -> str:
    """The track's name: the file's stem, without the ".bag" of a "name.bag.active" recording."""
    return p.name[: -len(".bag.active")] if p.name.lower().endswith(".bag.active") else p.stem


def _inside_rosbags(exc: BaseException) -> bool:
    """Whether ``exc`` was raised in rosbags' code (or below it), not in this module's."""
    import rosbags  # a namespace package: its directories, not a file

    homes = [Path(d).resolve() for d in rosbags.__path__]
    frames = traceback.extract_tb(exc.__traceback__)
    return any(Path(f.filename).resolve().is_relative_to(h) for f in frames for h in homes)
