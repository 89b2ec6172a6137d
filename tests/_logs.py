"""Writers of small log files for the reader tests: ULog (by the format's specification) and ROS 2 bags
(with rosbags' Writer)."""

from __future__ import annotations

import struct
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np


def read_with_warnings(
    path: Path, reader: Callable[..., object] | None = None, **kw: object
) -> tuple[object, list[str]]:
    """What ``reader`` (default :func:`hybridtraj.load_track`) reads from ``path``, and its warnings' messages."""
    if reader is None:
        from hybridtraj import load_track as reader
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        tr = reader(path, **kw)
    return tr, [str(w.message) for w in record]


def write_file(tmp_path: Path, name: str, content: str | bytes) -> Path:
    """``content`` written to ``tmp_path / name`` (text as UTF-8)."""
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    return p


_CODES = {"uint64_t": "Q", "float": "f", "double": "d", "uint8_t": "B", "bool": "?", "int32_t": "i"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path: Path, topics: Sequence[tuple[str, Sequence[tuple[str, str, int]], dict[str, np.ndarray]]]) -> Path:
    """A ULog file with one logged topic per entry of ``topics``: (name, fields, columns).

    ``fields`` are (C type, name, array size or 0); ``columns`` maps each field name to an array with one
    row per sample (shape (N,) or (N, size) for arrays). A ``timestamp`` (uint64_t, us) field must come first.
    """
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))
    out += _msg("B", bytes(16) + struct.pack("<QQQ", 0, 0, 0))
    for name, fields, _ in topics:
        spec = "".join(f"{t}[{n}] {f};" if n else f"{t} {f};" for t, f, n in fields)
        out += _msg("F", f"{name}:{spec}".encode())
    items = []
    for msg_id, (name, fields, cols) in enumerate(topics):
        out += _msg("A", struct.pack("<BH", 0, msg_id) + name.encode())
        n = len(cols["timestamp"])
        for i in range(n):
            payload = bytearray(struct.pack("<H", msg_id))
            for t, f, size in fields:
                v = np.asarray(cols[f][i]).reshape(-1)
                vals = v.tolist() if _CODES[t] in "fd" else [int(x) for x in v.tolist()]
                payload += struct.pack("<" + _CODES[t] * max(size, 1), *vals)
            items.append((int(cols["timestamp"][i]), _msg("D", bytes(payload))))
    for _, item in items:  # in file order, as a logger writes them
        out += item
    path.write_bytes(bytes(out))
    return path


LOCAL_POSITION_FIELDS = [
    ("uint64_t", "timestamp", 0),
    ("float", "x", 0),
    ("float", "y", 0),
    ("float", "z", 0),
    ("float", "vx", 0),
    ("float", "vy", 0),
    ("float", "vz", 0),
]

ODOMETRY_FIELDS = [
    ("uint64_t", "timestamp", 0),
    ("uint64_t", "timestamp_sample", 0),
    ("float", "position", 3),
    ("float", "q", 4),
    ("float", "velocity", 3),
    ("uint8_t", "pose_frame", 0),
    ("uint8_t", "velocity_frame", 0),
]


def write_ros2_bag(
    path: Path,
    storage: str,
    topics: Sequence[tuple[str, str, Sequence[tuple[int, object]]]],
) -> Path:
    """A ROS 2 bag at ``path`` (a new directory) in ``storage`` "sqlite3" or "mcap".

    ``topics``: (topic, msgtype, messages) with messages (receive time ns, message object) where the
    message objects are built with :func:`typestore` types.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for topic, msgtype, messages in topics:
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for recv_ns, msg in messages:
                writer.write(conn, recv_ns, store.serialize_cdr(msg, msgtype))
    return path


def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


class Msgs:
    """Builders of the pose messages, from a time in ns and positions."""

    def __init__(self) -> None:
        self.ts = typestore()
        self.T = self.ts.types

    def header(self, ns: int, frame: str = "map"):
        t = self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return self.T["std_msgs/msg/Header"](stamp=t, frame_id=frame)

    def pose(self, p):
        pt = self.T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2]))
        q = self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        return self.T["geometry_msgs/msg/Pose"](position=pt, orientation=q)

    def pose_stamped(self, ns: int, p, frame: str = "map"):
        return self.T["geometry_msgs/msg/PoseStamped"](header=self.header(ns, frame), pose=self.pose(p))

    def pose_cov(self, ns: int, p, frame: str = "map"):
        pwc = self.T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(p), covariance=np.eye(6).ravel() * 0.01)
        return self.T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=self.header(ns, frame), pose=pwc)

    def odometry(self, ns: int, p, v, frame: str = "odom", child: str = "odom"):
        pwc = self.T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(p), covariance=np.zeros(36))
        vec = self.T["geometry_msgs/msg/Vector3"]
        tw = self.T["geometry_msgs/msg/Twist"](
            linear=vec(x=float(v[0]), y=float(v[1]), z=float(v[2])), angular=vec(x=0.0, y=0.0, z=0.0)
        )
        twc = self.T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36))
        return self.T["nav_msgs/msg/Odometry"](header=self.header(ns, frame), child_frame_id=child, pose=pwc, twist=twc)

    def pose_array(self, ns: int, ps, frame: str = "map"):
        return self.T["geometry_msgs/msg/PoseArray"](header=self.header(ns, frame), poses=[self.pose(p) for p in ps])
