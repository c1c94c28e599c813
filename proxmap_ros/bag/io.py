"""rosbag2 MCAP bags as streams of raw CDR messages.

Messages stay serialised end to end: the reader yields the bytes rosbag2 stored, the replayer
publishes those bytes unchanged and the recorder writes what it received. Nothing is decoded
that does not have to be, so a bag replays bit-exactly and no typestore round trip can alter a
message. Decoding, where a tool needs it, is the caller's choice (``rclpy.serialization`` for
live types, see ``proxmap_ros.bag.codec``).

This module imports no rclpy, so bags can be inspected and written on machines without ROS.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Literal

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, ReaderError, WriterError
from rosbags.typesys import Stores, get_typestore

from .errors import BagError  # re-exported; defined apart so it imports cheaply
from .mcap_storage import CheckedWriter, check_summary_crc

__all__ = [
    "BagError",
    "BagMessage",
    "TopicInfo",
    "BagReader",
    "BagWriter",
    "has_header",
    "header_stamp_ns",
    "normalise_topic",
    "pick_topic",
    "topic_listing",
    "typestore",
    "write_tail",
]

ROSBAG2_VERSION: Literal[8, 9] = 9  # what rosbag2 on Jazzy writes


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str  # 'sensor_msgs/msg/LaserScan'
    # rosbag2 log time (receive time when recorded, header stamp for our samples)
    timestamp_ns: int
    data: bytes  # CDR exactly as stored


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int


_TYPESTORE = None


def typestore():
    """The ROS 2 Jazzy typestore, built once (message definitions for MCAP schemas)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def normalise_topic(name: str) -> str:
    """Bags store absolute names; users type ``scan`` or ``/scan`` interchangeably."""
    name = name.strip()
    return name if name.startswith("/") else "/" + name


def topic_listing(topics: dict) -> str:
    """'/scan (LaserScan), ...': a bag's ``topics`` (name -> info with ``msgtype``) for errors."""
    listed = (f"{t} ({i.msgtype.rsplit('/', 1)[-1]})" for t, i in sorted(topics.items()))
    return ", ".join(listed) or "no topics"


def pick_topic(
    topics: dict,
    msgtype: str,
    where: str,
    named: str | None = None,
    default: str | None = None,
    beside: str | None = None,
    why: str = "",
) -> str:
    """The topic of type ``msgtype`` a tool reads from a bag with ``topics``: ``named`` if given
    (it must be there, of that type), else ``default``, else the CameraInfo beside the image
    topic ``beside`` (``/cam/image_raw`` -> ``/cam/camera_info``), else the first topic of that
    type in name order. Every tool that reads a sensor from a bag (demo, bag-eval, bag-dataset,
    calibrate-depth) picks with this one rule, so that they read the same topics. Raises
    ``BagError`` naming ``where`` (the bag) and what it has; ``why`` ends the no-topic line."""
    if named:
        topic = normalise_topic(named)
        if topic not in topics or topics[topic].msgtype != msgtype:
            raise BagError(
                f"{where} has no {msgtype} topic '{topic}' (it has {topic_listing(topics)})"
            )
        return topic
    candidates = [default] if default else []
    if beside:
        candidates.append(beside.rsplit("/", 1)[0] + "/camera_info")
    for topic in candidates:
        if topic in topics and topics[topic].msgtype == msgtype:
            return topic
    found = sorted(t for t, i in topics.items() if i.msgtype == msgtype)
    if not found:
        raise BagError(f"{where} has no {msgtype} topic (it has {topic_listing(topics)}){why}")
    return found[0]


def has_header(msgtype: str) -> bool:
    """True when the type's first field is a std_msgs/Header, so ``header_stamp_ns`` applies."""
    fields = typestore().fielddefs.get(msgtype)
    if not fields or not fields[1]:
        return False
    first = fields[1][0][1]
    return first[1] == "std_msgs/msg/Header"


_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


def header_stamp_ns(data: bytes | memoryview) -> int:
    """Header stamp of a CDR message whose first field is a std_msgs/Header, in nanoseconds.

    The stamp sits right after the 4-byte encapsulation header, so a grid's stamp can be read
    without deserialising 65 k cells. Only valid for types where ``has_header`` is true.
    """
    if len(data) < 12:
        raise BagError(f"message of {len(data)} bytes is too short to hold a header")
    little = data[1] & 0x01
    sec, nanosec = (_STAMP if little else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def _describe(err: BaseException) -> str:
    """One line for an error from inside rosbags: its message, or its type where it has none."""
    if isinstance(err, (ReaderError, OSError, BagError)) or type(err) is ValueError:
        return str(err)
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return f"{type(err).__name__}{': ' + text if text else ''} (the file is corrupt or truncated)"


def _bag_dir(path: Path) -> Path:
    """A rosbag2 directory; a path to its .mcap or metadata.yaml is accepted for convenience."""
    if path.is_file() and (path.suffix == ".mcap" or path.name == "metadata.yaml"):
        return path.parent
    return path


class BagReader:
    """Context manager over a rosbag2 directory (MCAP or SQLite), yielding raw messages in log
    order."""

    def __init__(self, path: str | Path):
        self.path = _bag_dir(Path(path))
        if not self.path.exists():
            raise BagError(f"bag '{self.path}' does not exist")
        if not (self.path / "metadata.yaml").is_file():
            raise BagError(f"'{self.path}' is not a rosbag2 directory (no metadata.yaml)")
        self._reader: Reader | None = None

    def open(self) -> "BagReader":
        try:
            for mcap in sorted(self.path.glob("*.mcap")):
                check_summary_crc(mcap)
            self._reader = Reader(self.path)
            self._reader.open()
        # rosbags lets struct/zstd/overflow errors out on garbage
        except Exception as err:  # noqa: BLE001
            self._reader = None
            raise BagError(f"cannot read bag '{self.path}': {_describe(err)}") from err
        return self

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def __enter__(self) -> "BagReader":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def _open(self) -> Reader:
        if self._reader is None:
            raise BagError(f"bag '{self.path}' is not open (use 'with BagReader(...)')")
        return self._reader

    @property
    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for name, info in self._open.topics.items():
            # rosbags gives no type for a topic recorded with several: name them all, so no
            # tool mistakes it for any one of them
            msgtype = info.msgtype or " | ".join(sorted({c.msgtype for c in info.connections}))
            out[name] = TopicInfo(name=name, msgtype=msgtype, count=info.msgcount)
        return out

    @property
    def message_count(self) -> int:
        return self._open.message_count

    @property
    def start_ns(self) -> int:
        return self._open.start_time

    @property
    def end_ns(self) -> int:
        """Log time of the last message (rosbags' ``end_time`` is one past it)."""
        return self._open.end_time - 1 if self.message_count else self._open.end_time

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages of ``topics`` (all when None) in log-time order."""
        reader = self._open
        if topics is not None:
            wanted = {normalise_topic(t) for t in topics}
            missing = wanted - set(reader.topics)
            if missing:
                raise BagError(
                    f"bag '{self.path}' has no topic {', '.join(sorted(missing))} "
                    f"(it has {', '.join(sorted(reader.topics))})"
                )
            connections = [c for c in reader.connections if c.topic in wanted]
        else:
            connections = list(reader.connections)
        expected = {c.topic: 0 for c in connections}
        for c in connections:
            expected[c.topic] += c.msgcount
        read = dict.fromkeys(expected, 0)
        try:
            for conn, timestamp, data in reader.messages(connections=connections):
                read[conn.topic] += 1
                yield BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))
        # see open(): any failure inside rosbags is a damaged file
        except Exception as err:  # noqa: BLE001
            raise BagError(f"bag '{self.path}' is damaged: {_describe(err)}") from err
        # a chunk whose header is garbage is skipped by the reader without a word; the counts in
        # the bag's summary are the only witness
        short = [f"{t} {read[t]} of {n}" for t, n in sorted(expected.items()) if read[t] < n]
        if short:
            raise BagError(
                f"bag '{self.path}' is damaged: fewer messages than its index lists "
                f"({', '.join(short)}); the file is corrupt or truncated"
            )


class BagWriter:
    """Context manager writing a new rosbag2 MCAP directory; never overwrites an existing path.

    Chunks are zstd-compressed and carry CRCs, as do the data section and the summary
    (``mcap_storage``). A block that ends in an exception removes the partial bag, so a failed
    recording never leaves a directory that looks like a complete one.

    Topics are registered with ``add_topic`` (or implicitly by the first ``write``) and need a
    type the Jazzy typestore knows, or an explicit ``msgdef``, because MCAP stores a schema per
    topic so that other tools (``mcap``, Foxglove) can decode the messages.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(
                f"output '{self.path}' already exists; choose another path or delete it"
            )
        if not self.path.parent.exists():
            raise BagError(
                f"cannot write bag '{self.path}': folder '{self.path.parent}' does not exist"
            )
        self._writer: CheckedWriter | None = None
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}

    def open(self) -> "BagWriter":
        try:
            self._writer = CheckedWriter(self.path, version=ROSBAG2_VERSION)
            self._writer.open()
        except (WriterError, OSError) as err:
            self._writer = None
            raise BagError(f"cannot write bag '{self.path}': {err}") from err
        return self

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def abort(self) -> None:
        """Drop the bag being written: close the file and remove the directory."""
        import shutil

        writer, self._writer = self._writer, None
        if writer is not None and writer.storage is not None:
            writer.storage.abort()
        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        else:
            self.close()

    def add_topic(self, topic: str, msgtype: str, msgdef: str | None = None) -> None:
        if self._writer is None:
            raise BagError(f"bag '{self.path}' is not open (use 'with BagWriter(...)')")
        topic = normalise_topic(topic)
        if topic in self._connections:
            return
        try:
            if msgdef is not None:
                conn = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01="")
            else:
                if msgtype not in typestore().fielddefs:
                    raise BagError(
                        f"type '{msgtype}' of topic '{topic}' is not in the ROS 2 Jazzy "
                        "typestore; "
                        "pass its message definition"
                    )
                conn = self._writer.add_connection(topic, msgtype, typestore=typestore())
        except WriterError as err:
            raise BagError(f"cannot add topic '{topic}' to '{self.path}': {err}") from err
        self._connections[topic] = conn
        self.counts[topic] = 0

    def write(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        topic = normalise_topic(topic)
        if topic not in self._connections:
            self.add_topic(topic, msgtype)
        if self._writer is None:
            raise BagError(f"bag '{self.path}' is closed")
        self._writer.write(self._connections[topic], int(timestamp_ns), bytes(data))
        self.counts[topic] += 1

    def write_message(self, message: BagMessage) -> None:
        self.write(message.topic, message.msgtype, message.timestamp_ns, message.data)


def write_tail(
    source: str | Path, out: str | Path, topic: str, from_stamp_ns: int
) -> dict[str, int]:
    """A new bag ``out``: bag ``source`` from the first ``topic`` message whose header stamp is
    at least ``from_stamp_ns``, with everything logged after it and, of every other topic, the
    messages logged before it that a late joiner would still hold (all of ``/tf_static``, the
    last message of the others: a latched plan, the last pose). Messages stay bytes, as stored.

    Replaying the tail costs what scoring it needs, not the whole drive, and a chain whose grids
    depend on each message alone (the laser mapper, the predictor) answers it as it would have
    answered the same messages of the whole bag. Returns the messages written per topic.
    """
    topic = normalise_topic(topic)
    held: dict[str, BagMessage] = {}
    statics: list[BagMessage] = []
    started = False
    with BagReader(source) as reader, BagWriter(out) as writer:
        for m in reader.messages():
            if not started:
                if m.topic == topic and header_stamp_ns(m.data) >= from_stamp_ns:
                    started = True
                    for kept in sorted([*statics, *held.values()], key=lambda k: k.timestamp_ns):
                        writer.write_message(kept)
                elif m.topic == "/tf_static":
                    statics.append(m)
                    continue
                else:
                    if m.topic != topic:
                        held[m.topic] = m
                    continue
            writer.write_message(m)
        if not started:
            raise BagError(
                f"bag '{source}' has no {topic} message stamped at or after "
                f"{from_stamp_ns / 1e9:.3f} s"
            )
        return dict(writer.counts)
