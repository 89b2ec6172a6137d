"""Reading what remains of a ROS bag that rosbags cannot read (:mod:`hybridtraj.io.rosbag`): the complete
messages the salvage readers recover (:mod:`hybridtraj.io._bag1_salvage`, :mod:`hybridtraj.io._mcap_salvage`,
:mod:`hybridtraj.io._sqlite_salvage`), decoded with rosbags' type stores, those that do not decode skipped and
counted in the warning."""

from __future__ import annotations

import struct
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..exceptions import ValidationError
from ..types import Track
from ._bag1_salvage import salvage_ros1
from ._mcap_salvage import ZSTD_MAGIC, salvage_mcap, zstd_decompress
from ._rosbag_topics import POSE_TYPES, _choose_topic, _collect, _stem
from ._sqlite_salvage import salvage_sqlite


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
