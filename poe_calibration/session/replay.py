"""Replaying recorded streams through a calibration session: the node's rule, offline.

The recorded messages (a bag's, read by :class:`poe_calibration.io.bags.BagStreams`) are
fed in log-time order, each with its own fields, through the session's
:meth:`~poe_calibration.session.CalibrationSession.receive_joint_state`,
:meth:`~poe_calibration.session.CalibrationSession.receive_pose` and
:meth:`~poe_calibration.session.CalibrationSession.receive_point`, exactly what the live
node calls with what it receives; the log time is the receive time. A replay of the bag a
node recorded therefore captures the node's samples and counts its rejections.

* Settings: :meth:`SessionConfig.for_model <poe_calibration.session.SessionConfig.for_model>`,
  the same function the live node uses.
* Clock jumps: the session's own rule (``SessionConfig.clock_jump_messages``); the replay
  counts them (:attr:`ReplayStats.time_jumps`) and closes the dwell being watched.
* A clock offset between the streams can be given or estimated from the recording first
  (:func:`~poe_calibration.session.estimate_time_offset`, an extra pass).
* Dwells without a sample are diagnosed (:mod:`.dwells`).
* Memory is flat in the recording's length: nothing is loaded whole.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model
from poe_calibration.session.clock import estimate_time_offset
from poe_calibration.session.collector import MISSING_JOINT, OUT_OF_ORDER
from poe_calibration.session.config import SessionConfig
from poe_calibration.session.dwells import DwellMonitor, MissedDwell
from poe_calibration.session.errors import RecordingError
from poe_calibration.session.messages import message_stamp
from poe_calibration.session.session import CalibrationSession
from poe_calibration.session.window import CapturedSample

__all__ = ["ProgressCallback", "RecordedMessage", "RecordedStreams", "RecordingInfo",
           "ReplayOutcome", "ReplayStats", "replay"]

MISSING_JOINT_LIMIT = 100  # joint states lacking a model joint, none accepted: error
OFFSET_ROWS = 100_000  # rows kept per stream for the clock-offset estimate (decimated)
MONITOR_STRIDE = 4  # the dwell monitor looks at every 4th joint state
PROGRESS_STRIDE = 1024  # messages between two progress reports

ProgressCallback = Callable[[int, int], None]
"""Called with ``(messages done, messages in all)`` as a replay goes."""

RecordedMessage = tuple[bool, int, int, int, Any, Any]
"""One recorded message: ``(is_joint_state, log_ns, sec, nanosec, what, values)``, with
``what`` the names (joint states) or the header's frame_id (poses: the tracker frame;
target points: the target), and
``values`` the positions (rad, m), or ``x, y, z, qx, qy, qz, qw`` (m; a point's
orientation is the identity)."""


class RecordingInfo(Protocol):
    """What the replay needs to know of a recording (``io.bags.BagInfo`` is one)."""

    @property
    def path(self) -> Path: ...

    @property
    def start_ns(self) -> int: ...

    @property
    def end_ns(self) -> int: ...


class RecordedStreams(Protocol):
    """A recording's joint-state and tracker streams (``io.bags.BagStreams`` is one)."""

    @property
    def info(self) -> RecordingInfo: ...

    @property
    def joint_topic(self) -> str: ...

    @property
    def tracker_topic(self) -> str: ...

    @property
    def points(self) -> bool:
        """Whether the tracker stream holds target points (PointStamped)."""

    def count(self) -> int:
        """Messages on the two topics."""

    def messages(self) -> Iterator[RecordedMessage]:
        """The two topics' messages in log-time order, from the start at every call."""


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
    info: RecordingInfo
    stats: ReplayStats
    joint_topic: str
    pose_topic: str


def replay(streams: RecordedStreams, model: Model, *, config: SessionConfig | None = None,
           time_offset: float | None = None, estimate_offset: bool = False,
           max_offset: float = 0.5, progress: ProgressCallback | None = None,
           session: CalibrationSession | None = None,
           point_target: str | None = None) -> ReplayOutcome:
    """Stream a recording's joint states and tracker readings through a session.

    Args:
        streams: the recording (e.g. :class:`poe_calibration.io.bags.BagStreams`).
        model: the model whose joints are read (its names select and order the joints;
            its length unit is the samples' unit).
        config: session settings (default ``SessionConfig.for_model(model)``).
        time_offset: seconds added to pose stamps (tracker clock to robot clock).
        estimate_offset: estimate that offset from the two streams first (an extra pass)
            and use it.
        max_offset: the largest offset searched when estimating (s).
        progress: called with ``(done, total)`` messages of the main pass: at its start
            (0), every :data:`PROGRESS_STRIDE` messages and at its end (done == total);
            the CLI draws its terminal bar with it. ``total`` is the recording's count,
            raised to ``done`` if the recording holds more.
        session: a session to feed (default: a new one for ``model`` and ``config``).
        point_target: for target points, the target of points whose frame_id names none.

    Raises:
        RecordingError: the model has no targets for a point recording; joint states
            that lack a model joint; a bad recording (from ``streams``: a bag's
            :class:`~poe_calibration.io.errors.BagError`).
        ConfigError: a ``point_target`` that is not a target of the model.
        InsufficientDataError: the offset cannot be estimated (too little motion).
    """
    cfg = config or SessionConfig.for_model(model)
    source = str(streams.info.path)
    targets = [t.name for t in model.targets] if streams.points else None
    if streams.points and not targets:
        raise RecordingError(f"{streams.tracker_topic!r} holds target points (PointStamped) "
                             "but the model has no targets section", source=source)
    prismatic = [j.name for j in model.joints if j.type == "prismatic"]
    sess = session or CalibrationSession(model.joint_names, cfg, prismatic_joints=prismatic,
                                         targets=targets, point_target=point_target)
    stats = ReplayStats()
    monitor = DwellMonitor(sess.collector)
    previous_hook = sess.on_sample

    def on_sample(sample: CapturedSample) -> None:
        monitor.sample(sample.stamp)
        if previous_hook is not None:
            previous_hook(sample)

    sess.on_sample = on_sample
    t0 = time.perf_counter()
    try:
        if estimate_offset:
            signals = _offset_signals(streams, model)
            stats.time_offset = estimate_time_offset(*signals, max_offset=max_offset)
            stats.time_offset_estimated = True
        elif time_offset is not None:
            stats.time_offset = float(time_offset)
        sess.time_offset = stats.time_offset
        _feed(streams, model, sess, monitor, stats, progress)
    finally:
        sess.on_sample = previous_hook
    monitor.finish()
    status = sess.status()
    stats.rejected = dict(status.rejected)
    stats.captured = sess.collector.captured
    stats.dwells = monitor.dwells
    stats.missed_dwells = monitor.missed
    stats.elapsed = time.perf_counter() - t0
    stats.bag_duration = max(0, streams.info.end_ns - streams.info.start_ns) * 1e-9
    if stats.joint_messages and not status.joint_states and status.rejected[MISSING_JOINT]:
        raise RecordingError(f"no joint-state message on {streams.joint_topic} names every "
                             f"model joint (missing: "
                             f"{', '.join(_missing_joints(model, stats.unmatched_names))})",
                             source=source)
    return ReplayOutcome(sess.samples(), sess, cfg, streams.info, stats, streams.joint_topic,
                         streams.tracker_topic)


def _missing_joints(model: Model, names: Sequence[str]) -> list[str]:
    have = set(names)
    return [n for n in model.joint_names if n not in have]


def _feed(streams: RecordedStreams, model: Model, sess: CalibrationSession,
          monitor: DwellMonitor, stats: ReplayStats,
          progress: ProgressCallback | None) -> None:
    """The main pass: feed every message, in log-time order, as the node does."""
    receive_joint, receive_pose = sess.receive_joint_state, sess.receive_pose
    receive_point, points = sess.receive_point, streams.points
    names_seen: tuple[str, ...] | None = None
    index: NDArray[np.intp] | None = None
    collector = sess.collector
    jumps = collector.clock_jumps
    stamps_before = sess.status().receive_time_stamps
    missing_run = 0
    n = n_joint = n_pose = 0
    total = streams.count() if progress is not None else 0
    if progress is not None:
        progress(0, total)
    for is_joint, log_ns, sec, nsec, what, values in streams.messages():
        n += 1
        if progress is not None and not n % PROGRESS_STRIDE:
            progress(n, max(total, n))
        if is_joint:
            n_joint += 1
            reason = receive_joint(sec, nsec, log_ns, what, values)
            if reason is None:
                missing_run = 0
                if not n_joint % MONITOR_STRIDE:
                    if what is not names_seen:
                        names_seen = what
                        lookup = {k: i for i, k in enumerate(what)}
                        index = np.array([lookup[k] for k in model.joint_names])
                    monitor.joint(collector.last_joint_stamp, values[index])
            elif reason == MISSING_JOINT:
                missing_run += 1
                stats.unmatched_names = tuple(what)
                if missing_run >= MISSING_JOINT_LIMIT and not collector.accepted[0]:
                    raise RecordingError(
                        f"joint-state messages on {streams.joint_topic} lack model joint(s) "
                        f"{', '.join(_missing_joints(model, what))} (they name "
                        f"{', '.join(what) or 'no joints'})", source=str(streams.info.path))
        else:
            n_pose += 1
            reason = (receive_point(sec, nsec, log_ns, values[:3], what) if points
                      else receive_pose(sec, nsec, log_ns, values[:3], values[3:], what))
        if reason == OUT_OF_ORDER and collector.clock_jumps != jumps:
            # the session saw its clock jump back and cleared its streams
            stats.time_jumps += collector.clock_jumps - jumps
            jumps = collector.clock_jumps
            monitor.reset()
    if progress is not None:
        progress(n, n)
    stats.messages, stats.joint_messages, stats.pose_messages = n, n_joint, n_pose
    stats.log_time_stamps = sess.status().receive_time_stamps - stamps_before


def _offset_signals(streams: RecordedStreams, model: Model) -> tuple[NDArray[np.float64], ...]:
    """First pass: decimated (stamp, joint vector) and (stamp, tool position) signals.

    At most :data:`OFFSET_ROWS` rows are held per stream: when a buffer fills, every
    other row is dropped and the stride doubles (memory stays bounded).
    """
    rows: list[list[Any]] = [[], []]
    strides, seen = [1, 1], [0, 0]
    index: NDArray[np.intp] | None = None
    cached: tuple[str, ...] = ()
    for is_joint, log_ns, sec, nsec, what, values in streams.messages():
        k = 0 if is_joint else 1
        seen[k] += 1
        if (seen[k] - 1) % strides[k]:
            continue
        if is_joint:
            if what is not cached:
                cached = what
                lookup = {name: i for i, name in enumerate(what)}
                index = (None if _missing_joints(model, what) else
                         np.array([lookup[name] for name in model.joint_names], dtype=np.intp))
            if index is None or len(values) != len(what):
                continue
            row = values[index]
        else:
            row = np.array(values[:3])
        rows[k].append((message_stamp(sec, nsec, log_ns)[0], row))
        if len(rows[k]) >= OFFSET_ROWS:
            rows[k] = rows[k][::2]
            strides[k] *= 2
    out = []
    for stream in rows:
        stream.sort(key=lambda r: r[0])
        out.append(np.array([r[0] for r in stream]))
        out.append(np.array([r[1] for r in stream]))
    return tuple(out)
