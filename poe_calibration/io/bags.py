"""Reading recorded rosbag2 bags (MCAP): opening, checking the topics, decoding.

A bag (a rosbag2 folder with ``metadata.yaml``, or a bare ``.mcap`` file) is read with
rosbags' ``AnyReader``. :class:`BagStreams` yields a bag's joint-state and tracker
messages in log-time order as plain numbers (header stamp, SI positions), which
:func:`poe_calibration.session.replay.replay` feeds to a calibration session exactly as
the live node feeds what it receives; :func:`replay_bag` does both.

* Topics: a ``sensor_msgs/msg/JointState`` topic and a ``geometry_msgs/msg/PoseStamped``
  (tool poses) or ``geometry_msgs/msg/PointStamped`` (target points) topic.
* Units: bags are SI (REP 103); the session divides lengths by the model's
  ``metres_per_unit``.
* Decoding: little-endian CDR (what every ROS 2 middleware on x86/ARM writes) is read
  with a dedicated decoder for the three message types (:mod:`poe_calibration.io.cdr`:
  it reads the fields the replay uses, where a generic deserialiser builds every message
  object); other encodings fall back to rosbags' ``deserialize_cdr``.

Errors (all :class:`~poe_calibration.io.errors.BagError`, which the CLI turns into exit 2):
a missing, truncated or corrupt file; a bag without one of the two topics (the message
names the topics the bag has); a topic of the wrong message type; a malformed message
(topic and log time named).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from poe_calibration.core.model.model import Model
from poe_calibration.io.cdr import JointStateDecoder, PointStampedDecoder, PoseFrameDecoder
from poe_calibration.io.errors import BagError
from poe_calibration.session import CalibrationSession, RecordingError, SessionConfig
from poe_calibration.session.messages import JOINT_STATE_TOPIC, POSE_TOPIC
from poe_calibration.session.replay import (
    ProgressCallback,
    RecordedMessage,
    ReplayOutcome,
    replay,
)

__all__ = ["DEFAULT_JOINT_TOPIC", "DEFAULT_POSE_TOPIC", "JOINT_STATE", "POINT_STAMPED",
           "POSE_STAMPED", "BagInfo", "BagStreams", "TopicSummary", "check_topics",
           "open_bag", "replay_bag"]

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"  # a laser tracker's target (points mode)
DEFAULT_JOINT_TOPIC = "/" + JOINT_STATE_TOPIC  # the node's streams in the root namespace
DEFAULT_POSE_TOPIC = "/" + POSE_TOPIC

def _zstd_errors() -> tuple[type[BaseException], ...]:
    """The zstd error class of whichever zstd module rosbags decompresses chunks with
    (Python 3.14's ``compression.zstd``, else ``backports.zstd``; older rosbags:
    ``zstandard``)."""
    found: list[type[BaseException]] = []
    for name in ("compression.zstd", "backports.zstd", "zstandard"):
        try:
            module = __import__(name, fromlist=["ZstdError"])
        except ImportError:
            continue
        error = getattr(module, "ZstdError", None)
        if isinstance(error, type) and issubclass(error, BaseException):
            found.append(error)
    return tuple(found)


@cache
def read_errors() -> tuple[type[BaseException], ...]:
    """What rosbags raises on a truncated or corrupt file: its own reader errors, and what
    its MCAP parser and decompressors (zstd; lz4: RuntimeError) raise on damaged bytes.
    (Asked when a bag is read: rosbags is not imported to parse a command line.)"""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError

    return (AnyReaderError, ReaderError, OSError, EOFError, ValueError, struct.error,
            ArithmeticError, RuntimeError, *_zstd_errors())


@cache
def message_errors() -> tuple[type[BaseException], ...]:
    """What a decoder raises on a malformed message (UnicodeDecodeError is a ValueError)."""
    from rosbags.serde import SerdeError

    return struct.error, ValueError, IndexError, SerdeError


_DAMAGED = "the file is truncated or corrupt; an interrupted recording lacks its index"


# -- opening a bag ------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: message type and count."""

    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds (from its index)."""

    path: Path
    topics: tuple[TopicSummary, ...]
    message_count: int
    start_ns: int
    end_ns: int

    def topic(self, name: str) -> TopicSummary | None:
        """The topic called ``name``, if the bag has it."""
        return next((t for t in self.topics if t.name == name), None)

    def describe_topics(self) -> str:
        """``/a (pkg/msg/A, 10 msgs), ...`` for error messages."""
        if not self.topics:
            return "no topics"
        return ", ".join(f"{t.name} ({t.msgtype}, {t.count} msgs)" for t in self.topics)


def _reader_paths(path: Path) -> list[Path]:
    if not path.exists():
        raise BagError("no such file or folder", source=str(path))
    if path.is_dir():
        if not (path / "metadata.yaml").exists():
            mcaps = sorted(path.glob("*.mcap"))
            if len(mcaps) == 1:  # a folder holding only the storage file
                return mcaps
            raise BagError("folder has no metadata.yaml (not a rosbag2 bag) and "
                           f"{len(mcaps)} .mcap files; pass the .mcap file itself",
                           source=str(path))
        return [path]
    if path.suffix != ".mcap":
        raise BagError(f"expected a rosbag2 folder or a .mcap file, got {path.name!r}",
                       source=str(path))
    return [path]

def _bag_failure(path: Path, exc: BaseException) -> BagError:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    return BagError(f"cannot read bag: {text} ({_DAMAGED})", source=str(path))


@contextmanager
def open_bag(path: str | Path) -> Iterator[tuple[AnyReader, BagInfo]]:
    """Open a bag for reading; a reader failure becomes a :class:`BagError`."""
    from rosbags.highlevel import AnyReader  # rosbags loads when a bag is read

    path = Path(path)
    try:
        reader = AnyReader(_reader_paths(path))
        reader.open()
    except read_errors() as exc:
        raise _bag_failure(path, exc) from exc
    try:
        counts: dict[str, list[Any]] = {}
        for conn in reader.connections:
            entry = counts.setdefault(conn.topic, [conn.msgtype, 0])
            entry[1] += conn.msgcount
        topics = tuple(TopicSummary(name, t, n) for name, (t, n) in sorted(counts.items()))
        info = BagInfo(path, topics, int(reader.message_count), int(reader.start_time),
                       int(reader.end_time))
        yield reader, info
    finally:
        reader.close()


def check_topics(info: BagInfo, joint_topic: str, pose_topic: str) -> bool:
    """Both topics present with the expected types, else a :class:`BagError`; True when
    the tracker topic holds target points (PointStamped) rather than poses."""
    for topic, expected, option, what in ((joint_topic, (JOINT_STATE,), "--joint-topic",
                                           "joint-state"),
                                          (pose_topic, (POSE_STAMPED, POINT_STAMPED),
                                           "--pose-topic", "tracker")):
        found = info.topic(topic)
        if found is None:
            raise BagError(f"bag has no {what} topic {topic!r} ({' or '.join(expected)}); "
                           f"it has: {info.describe_topics()}; choose one with {option}",
                           source=str(info.path))
        if found.msgtype not in expected:
            raise BagError(f"topic {topic!r} has message type {found.msgtype}, expected "
                           f"{' or '.join(expected)}", source=str(info.path))
    tracker = info.topic(pose_topic)
    return tracker is not None and tracker.msgtype == POINT_STAMPED


# -- streams ------------------------------------------------------------------------------


class BagStreams:
    """A bag's joint-state and tracker topics as the replay's recorded streams
    (:class:`poe_calibration.session.replay.RecordedStreams`).

    Opening checks the file and the topics; every :meth:`messages` call reads the bag
    again from the start (a replay that estimates the clock offset reads it twice).

    Raises:
        BagError: unreadable bag, missing topic, wrong type (on opening); a read failure
            or a malformed message (while reading, naming the topic and log time).
    """

    def __init__(self, path: str | Path, joint_topic: str = DEFAULT_JOINT_TOPIC,
                 tracker_topic: str = DEFAULT_POSE_TOPIC) -> None:
        with open_bag(path) as (_, info):
            self.points = check_topics(info, joint_topic, tracker_topic)
        self.info = info
        self.joint_topic = joint_topic
        self.tracker_topic = tracker_topic

    def count(self) -> int:
        """Messages on the two topics."""
        return sum(t.count for t in self.info.topics
                   if t.name in (self.joint_topic, self.tracker_topic))

    def messages(self) -> Iterator[RecordedMessage]:
        """``(is_joint_state, log_ns, sec, nanosec, names | frame_id, values)`` of
        every message on the two topics, in log-time order (see ``RecordedMessage``)."""
        with open_bag(self.info.path) as (reader, info):
            store = reader.typestore
            decode_joint = JointStateDecoder(
                lambda raw: store.deserialize_cdr(raw, JOINT_STATE))
            tracker_type = POINT_STAMPED if self.points else POSE_STAMPED
            decode_tracker = (PointStampedDecoder if self.points else PoseFrameDecoder)(
                lambda raw: store.deserialize_cdr(raw, tracker_type))
            joint_topic, malformed = self.joint_topic, message_errors()
            for topic, log_ns, raw in self._raw(reader, info):
                try:
                    if topic == joint_topic:
                        sec, nsec, names, positions = decode_joint(raw)
                        yield True, log_ns, sec, nsec, names, positions
                    else:
                        yield (False, log_ns, *decode_tracker(raw))
                except malformed as exc:
                    raise BagError(f"malformed message on {topic} at log time "
                                   f"{log_ns * 1e-9:.9f} s: {exc}",
                                   source=str(info.path)) from exc

    def _raw(self, reader: AnyReader, info: BagInfo) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time ns, CDR bytes) in log-time order; read failures: BagError."""
        wanted = [c for c in reader.connections
                  if c.topic in (self.joint_topic, self.tracker_topic)]
        items, damaged = reader.messages(connections=wanted), read_errors()
        while True:
            try:
                conn, log_ns, raw = next(items)
            except StopIteration:
                return
            except damaged as exc:
                raise _bag_failure(info.path, exc) from exc
            yield conn.topic, log_ns, raw


def replay_bag(path: str | Path, model: Model, *, joint_topic: str = DEFAULT_JOINT_TOPIC,
               pose_topic: str = DEFAULT_POSE_TOPIC, config: SessionConfig | None = None,
               time_offset: float | None = None, estimate_offset: bool = False,
               max_offset: float = 0.5, progress: ProgressCallback | None = None,
               session: CalibrationSession | None = None,
               point_target: str | None = None) -> ReplayOutcome:
    """Replay a bag (a rosbag2 folder or a bare ``.mcap``) through a calibration session:
    :func:`poe_calibration.session.replay.replay` of its :class:`BagStreams`; the
    arguments are those of ``replay`` (``pose_topic``: the tracker topic, poses or
    target points).

    Raises:
        BagError: unreadable bag, missing topic, wrong type, missing joint, bad message
            (what the replay finds in the streams, a session ``RecordingError``, is
            raised as a BagError naming the bag, the cause kept).
        InsufficientDataError: the offset cannot be estimated (too little motion).
    """
    try:
        return replay(BagStreams(path, joint_topic, pose_topic), model, config=config,
                      time_offset=time_offset, estimate_offset=estimate_offset,
                      max_offset=max_offset, progress=progress, session=session,
                      point_target=point_target)
    except BagError:
        raise
    except RecordingError as exc:
        raise BagError(exc.message, source=exc.source or str(path)) from exc
