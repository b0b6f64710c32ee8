"""Replaying recorded rosbag2 bags (MCAP) through the calibration session.

A bag (a rosbag2 folder with ``metadata.yaml``, or a bare ``.mcap`` file) is read with
rosbags' ``AnyReader`` and streamed in log-time order over two topics, a
``sensor_msgs/msg/JointState`` topic and a ``geometry_msgs/msg/PoseStamped`` topic. Each
message is turned into plain numbers (stamp in s, SI positions) and fed to a
:class:`~poe_calibration.session.CalibrationSession`, the same object the live node feeds,
so the replay captures exactly the samples the node would have captured from the same
messages. Nothing is loaded whole: memory is flat in the bag's length.

* Times: the header stamp of each message (``sec + nanosec * 1e-9``); a zero stamp
  falls back to the message's log (receive) time.
* Units: bags are SI (REP 103); the session divides lengths by
  ``SessionConfig.length_scale`` (``model.metres_per_unit``), so samples come out in the
  model's units.
* Settings: :meth:`SessionConfig.for_model <poe_calibration.session.SessionConfig.for_model>`
  (length unit, prismatic joints, pose stillness tolerances from the model's noise), the
  same function the live node uses.
* Clock jumps: the session rejects a stamp older than its stream's newest one
  (``out_of_order``); after ``SessionConfig.clock_jump_messages`` consecutive such
  rejections on one stream the session itself decides the clock jumped back and clears
  its stream buffers (the live node's rule, in one place); the replay counts the jumps
  (``ReplayStats.time_jumps``) and restarts its dwell monitor.
* Decoding: little-endian CDR (what every ROS 2 middleware on x86/ARM writes) is read
  with a dedicated decoder for the two message types (about 3x faster than a generic
  deserialiser); other encodings fall back to rosbags' ``deserialize_cdr``.

Errors (all :class:`~poe_calibration.errors.BagError`, which the CLI turns into exit 2):
a missing, truncated or corrupt file; a bag without one of the two topics (the message
names the topics the bag has); a topic of the wrong message type; joint-state messages
that lack a model joint (named); a malformed message (topic and log time named).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.model import Model
from poe_calibration.core.samples import Samples
from poe_calibration.errors import BagError, PoeCalibrationError
from poe_calibration.progress import Progress
from poe_calibration.session import CalibrationSession, CapturedSample, SessionConfig
from poe_calibration.session.clock import estimate_time_offset
from poe_calibration.session.collector import MISSING_JOINT, OUT_OF_ORDER

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"  # a laser tracker's target (points mode)
DEFAULT_JOINT_TOPIC = "/joint_states"
DEFAULT_POSE_TOPIC = "/tracker/pose"
MISSING_JOINT_LIMIT = 100  # joint states lacking a model joint, none accepted: error
OFFSET_ROWS = 100_000  # rows kept per stream for the clock-offset estimate (decimated)
MONITOR_STRIDE = 4  # the dwell monitor looks at every 4th joint state
MONITOR_ROWS = 5_000  # pose rows kept per dwell by the monitor

_LE = b"\x00\x01"  # CDR little-endian encapsulation
_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length
_U32 = struct.Struct("<I")
_POSE = struct.Struct("<7d")
_POINT = struct.Struct("<3d")


# -- decoding -----------------------------------------------------------------------------


def _align8(pos: int) -> int:
    """Align a buffer offset to 8 relative to the CDR payload (after 4 header bytes)."""
    return pos + (-(pos - 4) % 8)


class JointStateDecoder:
    """Decode ``sensor_msgs/msg/JointState`` CDR bytes to (sec, nanosec, names, positions).

    The name list of consecutive messages is nearly always the same; its encoded bytes
    are compared with the previous message's and the same tuple is returned (which also
    lets the session reuse its joint-index cache).

    Args:
        fallback: decodes non-little-endian bytes to a message object (rosbags).
    """

    def __init__(self, fallback: Callable[[bytes], Any] | None = None) -> None:
        self._blob = b""
        self._names: tuple[str, ...] = ()
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, tuple[str, ...], NDArray[np.float64]]:
        """Decode one message; raises ``struct.error``/``ValueError`` when malformed."""
        if raw[:2] != _LE:
            return self._slow(raw)
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        pos = 16 + flen
        pos += -pos % 4
        blob = self._blob
        if blob and raw.startswith(blob, pos):
            names = self._names
            pos += len(blob)
        else:
            start = pos
            (count,) = _U32.unpack_from(raw, pos)
            pos += 4
            out = []
            for _ in range(count):
                pos += -pos % 4
                (size,) = _U32.unpack_from(raw, pos)
                if size == 0 or pos + 4 + size > len(raw):
                    raise ValueError("bad string length in JointState.name")
                out.append(raw[pos + 4:pos + 3 + size].decode())
                pos += 4 + size
            names = tuple(out)
            self._blob, self._names = raw[start:pos], names
        pos += -pos % 4
        (count,) = _U32.unpack_from(raw, pos)
        pos = _align8(pos + 4) if count else pos + 4
        positions = np.frombuffer(raw, "<f8", count, pos)
        return sec, nanosec, names, positions

    def _slow(self, raw: bytes) -> tuple[int, int, tuple[str, ...], NDArray[np.float64]]:
        if self._fallback is None:
            raise ValueError("not little-endian CDR")
        msg = self._fallback(raw)
        return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec), tuple(msg.name),
                np.asarray(msg.position, dtype=float))


class PoseStampedDecoder:
    """Decode ``geometry_msgs/msg/PoseStamped`` CDR bytes to (sec, nanosec, 7 floats).

    The 7 floats are ``x, y, z, qx, qy, qz, qw`` (position in m).
    """

    def __init__(self, fallback: Callable[[bytes], Any] | None = None) -> None:
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, tuple[float, ...]]:
        """Decode one message; raises ``struct.error``/``ValueError`` when malformed."""
        if raw[:2] != _LE:
            return self._slow(raw)
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        return sec, nanosec, _POSE.unpack_from(raw, _align8(16 + flen))

    def _slow(self, raw: bytes) -> tuple[int, int, tuple[float, ...]]:
        if self._fallback is None:
            raise ValueError("not little-endian CDR")
        msg = self._fallback(raw)
        p, q = msg.pose.position, msg.pose.orientation
        return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec),
                (p.x, p.y, p.z, q.x, q.y, q.z, q.w))


class PointStampedDecoder:
    """Decode ``geometry_msgs/msg/PointStamped`` CDR bytes to (sec, nanosec, frame_id,
    the 7 floats ``x, y, z, 0, 0, 0, 1``): the target named by ``frame_id`` at a position
    in m, with an identity orientation so that it flows where poses do."""

    def __init__(self, fallback: Callable[[bytes], Any] | None = None) -> None:
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, str, tuple[float, ...]]:
        if raw[:2] != _LE:
            if self._fallback is None:
                raise ValueError("not little-endian CDR")
            msg = self._fallback(raw)
            p = msg.point
            return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec),
                    str(msg.header.frame_id), (p.x, p.y, p.z, 0.0, 0.0, 0.0, 1.0))
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        frame = raw[16:16 + max(flen - 1, 0)].decode("utf-8")
        return sec, nanosec, frame, (*_POINT.unpack_from(raw, _align8(16 + flen)), 0.0, 0.0,
                                     0.0, 1.0)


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
    hint = ""
    lowered = text.lower()
    if any(w in lowered for w in ("magic", "footer", "summary", "read", "size", "checksum",
                                  "record", "chunk", "unexpected", "empty", "decompress",
                                  "frame")):
        hint = " (the file is truncated or corrupt; an interrupted recording lacks its index)"
    return BagError(f"cannot read bag: {text}{hint}", source=str(path))


@contextmanager
def open_bag(path: str | Path) -> Iterator[tuple[AnyReader, BagInfo]]:
    """Open a bag for reading; every reader failure becomes a :class:`BagError`."""
    from rosbags.highlevel import AnyReader  # rosbags loads when a bag is read

    path = Path(path)
    reader = AnyReader(_reader_paths(path))
    try:
        reader.open()
    except PoeCalibrationError:
        raise
    except Exception as exc:  # rosbags raises several unrelated types on bad files
        raise _bag_failure(path, exc) from None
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


# -- dwell monitor (report: dwells that gave no sample, and why) --------------------------


@dataclass(frozen=True)
class MissedDwell:
    """A stretch where the joints stood still for a window but no sample was captured."""

    start: float
    end: float
    reason: str


class _DwellMonitor:
    """Finds joint dwells (every joint within ``joint_still_tol`` of the dwell's first
    reading for at least one window) that produced no sample, and guesses why from the
    tracker data seen during the dwell. A diagnosis for the report; the session alone
    decides what is captured."""

    def __init__(self, config: SessionConfig) -> None:
        self.config = config
        self.missed: list[MissedDwell] = []
        self.dwells = 0
        self._ref: NDArray[np.float64] | None = None
        self._start = self._last = 0.0
        self._poses: list[tuple[float, tuple[float, ...]]] = []
        self._captured: list[float] = []
        self.time_offset = 0.0

    def sample(self, stamp: float) -> None:
        self._captured.append(stamp)

    def joint(self, stamp: float, values: NDArray[np.float64]) -> None:
        ref = self._ref
        if ref is not None and float(np.max(np.abs(values - ref))) <= self.config.joint_still_tol:
            self._last = stamp
            return
        self.finish()
        self._ref = values.copy()
        self._start = self._last = stamp
        self._poses.clear()

    def pose(self, stamp: float, row: tuple[float, ...]) -> None:
        if self._ref is not None and len(self._poses) < MONITOR_ROWS:
            self._poses.append((stamp + self.time_offset, row))

    def reset(self) -> None:
        self.finish()
        self._ref = None
        self._poses.clear()

    def finish(self) -> None:
        """Close the current still stretch (at motion, a clock jump or the end)."""
        if self._ref is None or self._last - self._start < self.config.window:
            return
        self.dwells += 1
        start, end = self._start, self._last
        if any(start - 1e-9 <= s <= end + 1e-9 for s in self._captured[-4:]):
            return
        self.missed.append(MissedDwell(start, end, self._reason(start, end)))

    def _reason(self, start: float, end: float) -> str:
        cfg = self.config
        rows = [r for s, r in self._poses if end - cfg.window <= s <= end]
        if len(rows) < 2:
            return "no tracker data in the dwell's last window (time offset or dropout?)"
        values = np.array(rows)
        spread = float(np.max(np.ptp(values[:, :3], axis=0)))
        if spread > cfg.pose_still_tol_position:
            return (f"tool position spread {spread * 1e3:.3g} mm > pose_still_tol_position "
                    f"{cfg.pose_still_tol_position * 1e3:.3g} mm")
        quats = values[:, 3:]
        dots = np.abs(quats @ quats[-1]) / np.linalg.norm(quats, axis=1)
        angle = 2.0 * math.acos(min(1.0, float(dots.min()) / np.linalg.norm(quats[-1])))
        if angle > cfg.pose_still_tol_orientation:
            return (f"tool orientation spread {angle:.3g} rad > pose_still_tol_orientation "
                    f"{cfg.pose_still_tol_orientation:.3g} rad")
        return ("the two streams did not cover a common window (a gap, or a clock offset "
                "larger than max_time_offset?)")


# -- replay -------------------------------------------------------------------------------


@dataclass
class ReplayStats:
    """What happened during a replay."""

    messages: int = 0
    joint_messages: int = 0
    pose_messages: int = 0
    time_jumps: int = 0
    log_time_stamps: int = 0  # messages with a zero header stamp (log time used)
    unmatched_names: tuple[str, ...] = ()  # names of the last message lacking a model joint
    dwells: int = 0
    missed_dwells: list[MissedDwell] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    captured: int = 0
    time_offset: float = 0.0
    time_offset_estimated: bool = False
    elapsed: float = 0.0
    bag_duration: float = 0.0


@dataclass
class ReplayOutcome:
    """A replay's samples (model units) with the session that made them."""

    samples: Samples
    session: CalibrationSession
    config: SessionConfig
    info: BagInfo
    stats: ReplayStats
    joint_topic: str
    pose_topic: str


def _stamp(sec: int, nanosec: int, log_ns: int) -> tuple[float, bool]:
    if sec == 0 and nanosec == 0:
        return log_ns * 1e-9, True
    return sec + nanosec * 1e-9, False


def _connections(reader: AnyReader, joint_topic: str, pose_topic: str) -> list[Any]:
    return [c for c in reader.connections if c.topic in (joint_topic, pose_topic)]


def _fallbacks(reader: AnyReader, points: bool = False) -> tuple[Callable[[bytes], Any],
                                                                Callable[[bytes], Any]]:
    store = reader.typestore
    tracker = POINT_STAMPED if points else POSE_STAMPED
    return (lambda raw: store.deserialize_cdr(raw, JOINT_STATE),
            lambda raw: store.deserialize_cdr(raw, tracker))


def _tracker_decoder(reader: AnyReader, targets: Sequence[str] | None,
                     point_target: str | None) -> Callable[[bytes], tuple[Any, ...]]:
    """(sec, nanosec, marker or None, 7 floats) for a pose, or for a target point: the
    target is the message's frame_id when it names one, else ``point_target`` (as the
    node decides)."""
    fallback = _fallbacks(reader, targets is not None)[1]
    if targets is None:
        decode_pose = PoseStampedDecoder(fallback)

        def pose(raw: bytes) -> tuple[Any, ...]:
            sec, nsec, values = decode_pose(raw)
            return sec, nsec, None, values
        return pose
    decode_point = PointStampedDecoder(fallback)
    names = frozenset(targets)

    def point(raw: bytes) -> tuple[Any, ...]:
        sec, nsec, frame, values = decode_point(raw)
        return sec, nsec, frame if frame in names or not point_target else point_target, values
    return point


def _missing_joints(model: Model, names: Sequence[str]) -> list[str]:
    have = set(names)
    return [n for n in model.joint_names if n not in have]


def _message_error(topic: str, log_ns: int, exc: BaseException, info: BagInfo) -> BagError:
    return BagError(f"malformed message on {topic} at log time {log_ns * 1e-9:.9f} s: {exc}",
                    source=str(info.path))


def _collect_offset_signals(reader: AnyReader, info: BagInfo, model: Model, joint_topic: str,
                            pose_topic: str, targets: Sequence[str] | None = None,
                            point_target: str | None = None) -> tuple[NDArray[np.float64], ...]:
    """First pass: decimated (stamp, joint vector) and (stamp, tool position) signals.

    At most :data:`OFFSET_ROWS` rows are held per stream: when a buffer fills, every
    other row is dropped and the stride doubles (memory stays bounded).
    """
    decode_j = JointStateDecoder(_fallbacks(reader)[0])
    decode_p = _tracker_decoder(reader, targets, point_target)
    streams: dict[str, list[Any]] = {joint_topic: [[], 1, 0], pose_topic: [[], 1, 0]}
    index: NDArray[np.intp] | None = None
    cached: tuple[str, ...] = ()
    for conn, log_ns, raw in _messages(reader, info, joint_topic, pose_topic):
        entry = streams[conn.topic]
        entry[2] += 1
        if (entry[2] - 1) % entry[1]:
            continue
        try:
            if conn.topic == joint_topic:
                sec, nsec, names, pos = decode_j(raw)
                if names is not cached:
                    cached = names
                    lookup = {n: i for i, n in enumerate(names)}
                    index = (None if _missing_joints(model, names) else
                             np.array([lookup[n] for n in model.joint_names], dtype=np.intp))
                if index is None or len(pos) != len(names):
                    continue
                row = pos[index]
            else:
                sec, nsec, _, values = decode_p(raw)
                row = np.array(values[:3])
        except PoeCalibrationError:
            raise
        except Exception as exc:  # struct/ValueError/UnicodeError, rosbags SerdeError
            raise _message_error(conn.topic, log_ns, exc, info) from None
        entry[0].append((_stamp(sec, nsec, log_ns)[0], row))
        if len(entry[0]) >= OFFSET_ROWS:
            entry[0] = entry[0][::2]
            entry[1] *= 2
    out = []
    for topic in (joint_topic, pose_topic):
        rows = sorted(streams[topic][0], key=lambda r: r[0])
        out.append(np.array([r[0] for r in rows]))
        out.append(np.array([r[1] for r in rows]))
    return tuple(out)


def _messages(reader: AnyReader, info: BagInfo, joint_topic: str,
              pose_topic: str) -> Iterator[tuple[Any, int, bytes]]:
    """Raw messages of the two topics in log-time order; read failures are BagErrors."""
    gen = reader.messages(connections=_connections(reader, joint_topic, pose_topic))
    while True:
        try:
            item = next(gen)
        except StopIteration:
            return
        except PoeCalibrationError:
            raise
        except Exception as exc:  # rosbags: ReaderError, zstd/lz4 errors, struct errors
            raise _bag_failure(info.path, exc) from None
        yield item


def replay_bag(path: str | Path, model: Model, *, joint_topic: str = DEFAULT_JOINT_TOPIC,
               pose_topic: str = DEFAULT_POSE_TOPIC, config: SessionConfig | None = None,
               time_offset: float | None = None, estimate_offset: bool = False,
               max_offset: float = 0.5, progress: TextIO | None = None,
               session: CalibrationSession | None = None,
               point_target: str | None = None) -> ReplayOutcome:
    """Stream a bag's joint states and tool poses through a calibration session.

    Args:
        path: a rosbag2 folder or a bare ``.mcap`` file.
        model: the model whose joints are read (its names select and order the joints;
            its length unit is the samples' unit).
        joint_topic, pose_topic: the two topics.
        config: session settings (default ``SessionConfig.for_model(model)``).
        time_offset: seconds added to pose stamps (tracker clock to robot clock).
        estimate_offset: estimate that offset from the two streams first (an extra pass
            over the bag, :func:`~poe_calibration.session.estimate_time_offset`) and use it.
        max_offset: the largest offset searched when estimating (s).
        progress: where a progress bar goes if it is a terminal (default: stderr).
        session: a session to feed (default: a new one for ``model`` and ``config``).
        point_target: for a PointStamped tracker topic (the model's targets), the target
            of points whose frame_id names none.

    Raises:
        BagError: unreadable bag, missing topic, wrong type, missing joint, bad message.
        InsufficientDataError: the offset cannot be estimated (too little motion).
    """
    cfg = config or SessionConfig.for_model(model)
    prismatic = [j.name for j in model.joints if j.type == "prismatic"]
    stats = ReplayStats()
    monitor = _DwellMonitor(cfg)
    with open_bag(path) as (_, info):
        points = check_topics(info, joint_topic, pose_topic)
    targets = [t.name for t in model.targets] if points else None
    if points and not targets:
        raise BagError(f"{pose_topic!r} holds target points (PointStamped) but the model "
                       "has no targets section", source=str(info.path))
    sess = session or CalibrationSession(model.joint_names, cfg, prismatic_joints=prismatic,
                                         targets=targets)
    previous_hook = sess.on_sample

    def on_sample(sample: CapturedSample) -> None:
        monitor.sample(sample.stamp)
        if previous_hook is not None:
            previous_hook(sample)

    sess.on_sample = on_sample
    t0 = time.perf_counter()
    try:
        with open_bag(path) as (reader, info):
            if estimate_offset:
                signals = _collect_offset_signals(reader, info, model, joint_topic, pose_topic,
                                                  targets, point_target)
                stats.time_offset = estimate_time_offset(*signals, max_offset=max_offset)
                stats.time_offset_estimated = True
            elif time_offset is not None:
                stats.time_offset = float(time_offset)
            sess.time_offset = stats.time_offset
            monitor.time_offset = stats.time_offset
            total = sum(t.count for t in info.topics if t.name in (joint_topic, pose_topic))
            bar = Progress(f"replay {info.path.name}", total, progress, unit=" msgs")
            try:
                _feed(reader, info, model, sess, monitor, stats, bar, joint_topic, pose_topic,
                      _tracker_decoder(reader, targets, point_target))
            finally:
                bar.close()
    finally:
        sess.on_sample = previous_hook
    monitor.finish()
    status = sess.status()
    stats.rejected = dict(status.rejected)
    stats.captured = sess.collector.captured
    stats.dwells = monitor.dwells
    stats.missed_dwells = monitor.missed
    stats.elapsed = time.perf_counter() - t0
    stats.bag_duration = max(0, info.end_ns - info.start_ns) * 1e-9
    if stats.joint_messages and not status.joint_states and status.rejected["missing_joint"]:
        raise BagError(f"no joint-state message on {joint_topic} names every model joint "
                       f"(missing: {', '.join(_missing_joints(model, stats.unmatched_names))})",
                       source=str(info.path))
    return ReplayOutcome(sess.samples(), sess, cfg, info, stats, joint_topic, pose_topic)


def _feed(reader: AnyReader, info: BagInfo, model: Model, sess: CalibrationSession,
          monitor: _DwellMonitor, stats: ReplayStats, bar: Progress, joint_topic: str,
          pose_topic: str, decode_p: Callable[[bytes], tuple[Any, ...]]) -> None:
    """The second (main) pass: decode and feed every message, in log-time order."""
    decode_j = JointStateDecoder(_fallbacks(reader)[0])
    add_joint, add_pose, add_point = sess.add_joint_state, sess.add_pose, sess.add_point
    names_seen: tuple[str, ...] | None = None
    index: NDArray[np.intp] | None = None
    collector = sess.collector
    jumps = collector.clock_jumps
    missing_run = 0
    n = n_joint = n_pose = 0
    for conn, log_ns, raw in _messages(reader, info, joint_topic, pose_topic):
        n += 1
        if not n & 1023:
            bar.update(n)
        try:
            if conn.topic == joint_topic:
                n_joint += 1
                sec, nsec, names, positions = decode_j(raw)
                stamp, logged = _stamp(sec, nsec, log_ns)
                stats.log_time_stamps += logged
                reason = add_joint(stamp, names, positions)
                if reason is None:
                    missing_run = 0
                    if not n_joint % MONITOR_STRIDE:
                        if names is not names_seen:
                            names_seen = names
                            lookup = {k: i for i, k in enumerate(names)}
                            index = np.array([lookup[k] for k in model.joint_names])
                        monitor.joint(stamp, positions[index])
                elif reason == MISSING_JOINT:
                    missing_run += 1
                    stats.unmatched_names = names
                    if missing_run >= MISSING_JOINT_LIMIT and not sess.collector.accepted[0]:
                        raise BagError(
                            f"joint-state messages on {joint_topic} lack model joint(s) "
                            f"{', '.join(_missing_joints(model, names))} (they name "
                            f"{', '.join(names) or 'no joints'})", source=str(info.path))
            else:
                n_pose += 1
                sec, nsec, marker, values = decode_p(raw)
                stamp, logged = _stamp(sec, nsec, log_ns)
                stats.log_time_stamps += logged
                reason = (add_pose(stamp, values[:3], values[3:]) if marker is None
                          else add_point(stamp, values[:3], marker))
                if reason is None:
                    monitor.pose(stamp, values)
        except PoeCalibrationError:
            raise
        except Exception as exc:  # struct/ValueError/UnicodeError, rosbags SerdeError
            raise _message_error(conn.topic, log_ns, exc, info) from None
        if reason == OUT_OF_ORDER and collector.clock_jumps != jumps:
            # the session saw its clock jump back and cleared its streams
            stats.time_jumps += collector.clock_jumps - jumps
            jumps = collector.clock_jumps
            monitor.reset()
    bar.update(n)
    stats.messages, stats.joint_messages, stats.pose_messages = n, n_joint, n_pose
