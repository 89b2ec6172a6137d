"""Logs as tracks for the commands that read them (compare, predict): each file's format, its family for the
per-family tables, and the options that choose what to read (``--topic``, ``--time-scale``, ``--index``,
``--keep-resets``), refused where they apply to none of the logs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..evaluation import NED_FAMILIES, flight_family, load_flight
from ..types import Track
from ._args import _bad_options


def _families(paths: Sequence[str]) -> list[str]:
    """The family of each log for the per-family tables: the prefix of its name before the first underscore
    (:func:`~hybridtraj.evaluation.flight_family`), where the name is the file's stem or, for files of one
    name in several directories (EuRoC's ``<sequence>/mav0/<sensor>/data.csv``), the nearest directory
    whose name tells it from the others."""
    ps = [Path(p).resolve() for p in paths]
    out = []
    for p in ps:
        others = [q for q in ps if q.name == p.name and q != p]
        name = p.stem
        for level, parent in enumerate(p.parents if others else ()):
            if all(level >= len(q.parents) or q.parents[level].name != parent.name for q in others):
                name = parent.name
                break
        out.append(flight_family(name))
    return out


def _load_logs(
    paths: Sequence[str],
    topics: Sequence[str],
    protocol_frames: bool = True,
    time_scale: float = 1.0,
    index: int | None = None,
    families: Sequence[str] | None = None,
    keep_resets: bool = False,
) -> list[Track]:
    """Logs as tracks: flight CSVs (t,x,y,z) through load_flight, other formats through load_track.

    ``families`` (one per path; None: each file name's prefix) decide, with ``protocol_frames``, which flight
    CSVs are NED and turned into ENU: those whose reported family is NED, or whose file name's is.

    ``topics`` holds at most one ULog topic (for the ULog files) and one other topic (for the bags); each
    must be used by some log. A ULog topic's name given where no log is a ULog file is a bag's topic.
    ``time_scale`` (seconds per unit of the time column) applies to the CSV and TUM logs, and there must be one;
    ``index`` (the pose of a PoseArray topic) to the bags, and there must be one; ``keep_resets`` (the
    estimate as logged, its position resets not undone) to the ULog files, and there must be one.
    """
    from ..io import detect_format, load_track
    from ..io.ulog import ULOG_TOPICS

    formats = {}
    for path in paths:
        try:
            formats[path] = detect_format(path)
        except (ValueError, TypeError, FileNotFoundError) as exc:
            raise SystemExit(f"hybridtraj: cannot read {path}: {exc}") from None
    any_ulog = "ulog" in formats.values()
    ulog_topics = [t for t in topics if t in ULOG_TOPICS and any_ulog]
    bag_topics = [t for t in topics if t not in ulog_topics]
    if len(ulog_topics) > 1 or len(bag_topics) > 1:
        _bad_options(f"--topic takes one ULog topic and one bag topic at most; got {', '.join(topics)}")
    any_bag = any(f in ("ros1", "ros2") for f in formats.values())
    if bag_topics and any_ulog and not any_bag:  # a ULog topic hybridtraj does not read, not a bag's
        _bad_options(
            f"--topic {bag_topics[0]} is not a ULog topic hybridtraj reads (and no log is a bag); ULog files give "
            f"a track from {' or '.join(ULOG_TOPICS)}"
        )
    if index is not None and not any_bag:
        _bad_options(f"--index {index} applies to none of the logs (bags with a geometry_msgs/msg/PoseArray topic)")
    if keep_resets and not any_ulog:
        _bad_options("--keep-resets applies to none of the logs (PX4 ULog files have estimator resets)")
    if time_scale != 1.0 and not any(f in ("csv", "tum") for f in formats.values()):
        _bad_options(
            f"--time-scale {time_scale:g} applies to none of the logs (CSV and TUM logs have it; the others state "
            "their time unit)"
        )
    from ..io.rosbag import IndexNotApplicable

    tracks: list[Track] = []
    used: set[str | None] = set()
    indexed = False
    for i, path in enumerate(paths):
        try:
            fmt = formats[path]
            scale = time_scale if fmt in ("csv", "tum") else 1.0
            choices = {"ulog": ulog_topics, "ros1": bag_topics, "ros2": bag_topics}.get(fmt, [])
            topic = choices[0] if choices else None
            used.add(topic)
            # for the protocol (compare), a flight CSV keeps the family rule of load_flight: NED families are
            # turned into ENU; a forecast of a log (predict) stays in the log's own frame
            if fmt == "csv" and protocol_frames:
                # NED by the family reported (EuRoC-style data.csv under ansfl/) or by the file's own name
                # (ansfl_vertical_1.csv under run1/, which the report names after its directory)
                named = None if families is None or families[i] not in NED_FAMILIES else families[i]
                tracks.append(load_flight(path, time_scale=scale, family=named))
            else:
                bag_index = index if fmt in ("ros1", "ros2") else None
                resets = "keep" if keep_resets and fmt == "ulog" else None
                try:
                    tracks.append(load_track(path, topic, time_scale=scale, index=bag_index, resets=resets))
                    indexed |= bag_index is not None
                except IndexNotApplicable:  # a bag without a PoseArray topic: the index is another bag's
                    tracks.append(load_track(path, topic, time_scale=scale))
        except (ValueError, TypeError, FileNotFoundError) as exc:
            raise SystemExit(f"hybridtraj: cannot read {path}: {exc}") from None
    if unused := [t for t in topics if t not in used]:
        _bad_options(f"--topic {unused[0]} applies to none of the logs (ULog files and bags have topics)")
    if index is not None and not indexed:
        _bad_options(f"--index {index} applies to none of the logs (bags with a geometry_msgs/msg/PoseArray topic)")
    return tracks
