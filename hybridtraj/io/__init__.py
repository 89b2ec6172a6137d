"""Readers that turn log files into :class:`~hybridtraj.types.Track` objects.

:func:`load_track` reads any supported file; the format readers are public too. pyulog and rosbags are
imported only when a ULog file or a bag is read.
"""

from .csv import read_csv
from .load import FORMATS, TOPIC_FORMATS, detect_format, load_track
from .rosbag import POSE_TYPES, read_rosbag
from .tum import read_euroc, read_tum
from .ulog import ULOG_RESETS, ULOG_TOPICS, read_ulog

__all__ = [
    "load_track",
    "detect_format",
    "FORMATS",
    "TOPIC_FORMATS",
    "read_csv",
    "read_ulog",
    "ULOG_TOPICS",
    "ULOG_RESETS",
    "read_rosbag",
    "POSE_TYPES",
    "read_tum",
    "read_euroc",
]
