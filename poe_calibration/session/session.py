"""The calibration session: collector + sample buffer + optional durable log."""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.errors import ConfigError, PoeCalibrationError
from poe_calibration.session.buffer import PendingRow, SampleBuffer, SampleSink
from poe_calibration.session.collector import SampleCollector
from poe_calibration.session.config import SessionConfig
from poe_calibration.session.messages import (
    FUTURE_STAMP,
    WRONG_FRAME,
    frame_accepted,
    message_stamp,
    point_target_of,
    stamp_ahead,
)
from poe_calibration.session.window import CapturedSample


class SessionLog(SampleSink, Protocol):
    """A resumable, rotatable durable log (``io.sample_log.SampleLog`` is one)."""

    def load(self) -> Samples:
        """The samples already in the log."""

    def rotate(self) -> Path:
        """Archive the current log under a new name and start an empty one."""


@dataclass(frozen=True)
class SessionStatus:
    """Counters for a status message or log line."""

    samples: int
    rejected: dict[str, int]
    joint_states: int
    poses: int
    armed: bool
    time_offset: float
    clock_jumps: int = 0
    receive_time_stamps: int = 0  # messages with a zero header stamp: receive time used
    unsaved_samples: int = 0  # held in memory, not (yet) in the log: it failed
    log_error: str = ""  # why the last write to the log failed ("" once one succeeds)


class CalibrationSession:
    """What the node and the bag replay drive: feed messages, get samples.

    Both feed each message's own fields through :meth:`receive_joint_state`,
    :meth:`receive_pose` and :meth:`receive_point` (the stamp and target rules of
    :mod:`.messages`, then the collector's matching and stillness), so a replay of the
    messages a node received captures the node's samples and counts its rejections.

    Args:
        joint_names: the model's joint names in model order.
        config: stillness and matching settings.
        log: durable log; its existing samples are loaded (resume) and each new sample is
            appended to it: at once (``write_through``), else by the caller
            (:meth:`log_pending`, :meth:`log_written`: the node writes outside its lock).
            A sample whose write fails stays in memory and is written with the next
            write that succeeds (:attr:`SessionStatus.unsaved_samples`, ``log_error``).
        prismatic_joints: names of prismatic joints (scaled like lengths), in addition to
            ``config.prismatic_joints``.
        on_sample: called with every sample after it is stored (auto or on demand).
        on_clock_jump: called with the stream's name when a clock jump back cleared the
            buffered streams (``SessionConfig.clock_jump_messages``).
        targets: the model's target names: a *points session* (:meth:`add_point`; the
            log takes ``marker=`` and :meth:`samples` are position-only).
        point_target: a points session's target for points whose frame_id names none of
            ``targets`` (None: such points are rejected as ``unknown_target``).
        tracker_frame: the frame tool poses must be in (``wrong_frame`` otherwise); None:
            the ``frame_id`` of the first pose accepted.
        write_through: write each sample to ``log`` as it is stored; its OSError is then
            raised from the ``receive_*`` or :meth:`capture_now` call (the sample is kept
            in memory all the same).

    Raises:
        SampleError: bad joint or target names.
        ConfigError: a ``point_target`` that is not a target (a setting: the CLI's
            ``--point-target``, the node's ``point_target``).
    """

    def __init__(self, joint_names: Sequence[str], config: SessionConfig | None = None, *,
                 log: SessionLog | None = None, prismatic_joints: Collection[str] = (),
                 on_sample: Callable[[CapturedSample], None] | None = None,
                 on_clock_jump: Callable[[str], None] | None = None,
                 targets: Sequence[str] | None = None,
                 point_target: str | None = None, tracker_frame: str | None = None,
                 write_through: bool = True) -> None:
        if point_target and (targets is None or point_target not in targets):
            raise ConfigError(f"{point_target!r} is not a target of the model "
                              f"({', '.join(targets or ()) or 'no targets'})",
                              source="CalibrationSession.point_target")
        self.point_target = point_target or None
        self.tracker_frame = tracker_frame
        self._targets = frozenset(targets or ())
        self._receive_time_stamps = 0
        self.log = log
        self.write_through = write_through
        self.log_error = ""
        self.on_sample = on_sample
        self.collector = SampleCollector(joint_names, config,
                                         prismatic_joints=prismatic_joints,
                                         on_sample=self._store, on_clock_jump=on_clock_jump,
                                         targets=targets)
        self.buffer = SampleBuffer(joint_names, sink=log, points=targets is not None)
        if log is not None:
            self.buffer.extend(log.load(), write=False)

    @property
    def time_offset(self) -> float:
        """Seconds added to pose stamps to put them on the joint clock."""
        return self.collector.time_offset

    @time_offset.setter
    def time_offset(self, value: float) -> None:
        self.collector.time_offset = float(value)

    def add_joint_state(self, stamp: float, names: Sequence[str],
                        positions: Sequence[float] | NDArray[np.float64]) -> str | None:
        """See :meth:`SampleCollector.add_joint_state`."""
        return self.collector.add_joint_state(stamp, names, positions)

    def add_pose(self, stamp: float, position: ArrayLike,
                 quaternion_xyzw: ArrayLike) -> str | None:
        """See :meth:`SampleCollector.add_pose`."""
        return self.collector.add_pose(stamp, position, quaternion_xyzw)

    def add_point(self, stamp: float, position: ArrayLike, marker: str | int) -> str | None:
        """See :meth:`SampleCollector.add_point`."""
        return self.collector.add_point(stamp, position, marker)

    def receive_joint_state(self, sec: int, nanosec: int, received_ns: int,
                            names: Sequence[str],
                            positions: Sequence[float] | NDArray[np.float64]) -> str | None:
        """Feed a received ``sensor_msgs/JointState``: header stamp ``sec``, ``nanosec``,
        receive time ``received_ns`` (ns), names and positions (rad, m). None if accepted,
        else the rejection reason (:data:`~poe_calibration.session.REJECTION_REASONS`;
        the rules: :mod:`.messages`)."""
        stamp = self._stamp(sec, nanosec, received_ns)
        if stamp_ahead(stamp, received_ns, self.collector.config.max_stamp_lead):
            return self.collector.reject(FUTURE_STAMP)
        return self.collector.add_joint_state(stamp, names, positions)

    def receive_pose(self, sec: int, nanosec: int, received_ns: int, position: ArrayLike,
                     quaternion_xyzw: ArrayLike, frame_id: str | None = None) -> str | None:
        """Feed a received ``geometry_msgs/PoseStamped`` (position m, unit quaternion x, y,
        z, w) in ``frame_id`` (None: not checked); as :meth:`receive_joint_state`. The
        first pose accepted sets :attr:`tracker_frame` when none was given."""
        stamp = self._stamp(sec, nanosec, received_ns)
        if stamp_ahead(stamp + self.time_offset, received_ns,
                       self.collector.config.max_stamp_lead):
            return self.collector.reject(FUTURE_STAMP)
        if frame_id is not None and not frame_accepted(frame_id, self.tracker_frame):
            return self.collector.reject(WRONG_FRAME)
        reason = self.collector.add_pose(stamp, position, quaternion_xyzw)
        if reason is None and frame_id is not None and self.tracker_frame is None:
            self.tracker_frame = frame_id
        return reason

    def receive_point(self, sec: int, nanosec: int, received_ns: int, position: ArrayLike,
                      frame_id: str) -> str | None:
        """Feed a received ``geometry_msgs/PointStamped`` (position m) whose ``frame_id``
        names the target (or not: :func:`~.messages.point_target_of`); as
        :meth:`receive_joint_state`."""
        marker = point_target_of(frame_id, self._targets, self.point_target)
        stamp = self._stamp(sec, nanosec, received_ns)
        if stamp_ahead(stamp + self.time_offset, received_ns,
                       self.collector.config.max_stamp_lead):
            return self.collector.reject(FUTURE_STAMP)
        return self.collector.add_point(stamp, position, marker)

    def _stamp(self, sec: int, nanosec: int, received_ns: int) -> float:
        stamp, received = message_stamp(sec, nanosec, received_ns)
        self._receive_time_stamps += received
        return stamp

    def capture_now(self) -> CapturedSample:
        """Capture, store and return one sample now (see :meth:`SampleCollector.capture_now`)."""
        sample = self.collector.capture_now()
        self._store(sample)
        return sample

    def samples(self, start: int = 0, stop: int | None = None) -> Samples:
        """Every stored sample (resumed and new), or those in ``start:stop``; position-only
        (``Samples.of_points``, with markers) for a points session."""
        return self.buffer.to_samples(start, stop)

    def reset(self) -> Path | None:
        """Start a new sample set: archive the log (never deleted), clear the buffer, re-arm.

        Returns the archived log's path, if there is a log.

        Raises:
            OSError: a pending sample could not be written or the log not archived:
                nothing changed.
        """
        self.buffer.save()
        archived = self.log.rotate() if self.log is not None else None
        self.forget(len(self.buffer))
        return archived

    def forget(self, count: int) -> None:
        """Drop the first ``count`` samples from memory (after their log was archived:
        :meth:`reset` in steps) and re-arm; later samples stay, pending for the log."""
        self.buffer.drop_first(count)
        self.collector.rearm()

    # -- the log, written by the caller (write_through False) ---------------------------

    def log_pending(self) -> tuple[int, int, list[PendingRow]]:
        """``(generation, start, rows)`` of the samples not in the log yet
        (:meth:`SampleBuffer.pending`): the caller writes them with :func:`write_rows`
        and reports with :meth:`log_written`."""
        return self.buffer.pending()

    def log_written(self, generation: int, start: int, count: int,
                    error: BaseException | None = None) -> None:
        """``count`` pending rows were written; ``error``: why the next one was not."""
        self.buffer.written(generation, start, count)
        if error is not None:
            self.log_error = str(error)
        elif count:
            self.log_error = ""

    def reconfigure(self, config: SessionConfig) -> None:
        """New stillness and matching settings from now on (see
        :meth:`SampleCollector.reconfigure`)."""
        self.collector.reconfigure(config)

    def status(self) -> SessionStatus:
        """Current counters."""
        joint_states, poses = self.collector.accepted
        return SessionStatus(samples=len(self.buffer), rejected=dict(self.collector.rejected),
                             joint_states=joint_states, poses=poses,
                             armed=self.collector.armed, time_offset=self.time_offset,
                             clock_jumps=self.collector.clock_jumps,
                             receive_time_stamps=self._receive_time_stamps,
                             unsaved_samples=self.buffer.unsaved, log_error=self.log_error)

    def _store(self, sample: CapturedSample) -> None:
        self.buffer.add(sample)
        if self.on_sample is not None:
            self.on_sample(sample)
        if self.write_through and self.log is not None:
            try:
                self.buffer.save()
            except (OSError, PoeCalibrationError) as exc:
                self.log_error = str(exc)
                raise
            self.log_error = ""
