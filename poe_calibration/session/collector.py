"""Turning a joint-state stream and a tool-pose stream into calibration samples.

The collector takes plain numbers (stamps in seconds, SI positions), so the ROS node and
the offline bag replay feed the same object.

Matching and capture rule
-------------------------
* Pose stamps are moved onto the joint clock by adding :attr:`SampleCollector.time_offset`.
* The common window is ``W = [t_end - window, t_end]`` with ``t_end`` the older of the two
  streams' newest stamps: the latest span both streams have reported. Late-arriving
  messages (transport latency) therefore delay a capture but never mismatch it.
* A stream *covers* W when its messages inside W start within ``max_time_offset / 2`` of
  W's start, end within ``max_time_offset / 2`` of W's end and have no hole longer than
  ``max_gap``; the joint and pose data then overlap by at least ``window -
  max_time_offset``.
* *Still*: both streams cover W, every joint's spread (max - min) over W is at most
  ``joint_still_tol``, each tool position coordinate's spread at most
  ``pose_still_tol_position`` and every orientation within ``pose_still_tol_orientation``
  of the newest one. *Moving*: any of those spreads is above its tolerance (coverage not
  needed).
* Auto capture (evaluated at most once per ``eval_period`` of stream time while armed, per
  ``motion_check_period`` while disarmed; windows known to be moving skipped): when still and
  armed, take ONE sample: the mean joints and the mean pose (mean position, chordal mean
  orientation ``se3.quaternion_mean``) over W, stamped at the midpoint of the two streams'
  overlapping data; then disarm. The collector re-arms when it sees motion, or, if a data
  gap hid the motion, when the still data's newest values differ from the last sample by
  more than a tolerance. A long dwell gives one sample.
* Capture on demand (:meth:`SampleCollector.capture_now`): the latest common window, if
  both streams cover it and are still, and the sample is of the pose reported now: neither
  stream's newest stamp is more than a window from the other's (a stream that stopped is
  stale) and neither moved between the window and its newest message. All judged by the
  streams' own stamps, never by the time of the call (a busy machine delays a call, not
  the data).
* Clock jumps: a stamp older than its stream's newest is rejected (``out_of_order``);
  after ``clock_jump_messages`` consecutive such rejections on one stream its clock has
  jumped back (a restarted publisher, a looped recording): both streams' buffers are
  cleared (:meth:`SampleCollector.clear_streams`), :attr:`SampleCollector.clock_jumps`
  counts it and ``on_clock_jump`` is called. The node and the replay share this rule.
* Target points (a laser tracker following one reflector at a time; the collector made
  with ``targets``): :meth:`SampleCollector.add_point` takes a position and the target
  seen instead of a pose. Stillness is judged on the position alone, and a window is
  still only if every point in it is of the same target (a change of target counts as
  motion, so a new target at the same pose gives a new sample); the sample is the mean
  position and carries that target's index (:attr:`CapturedSample.marker`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.errors import ConfigError, InsufficientDataError, SampleError
from poe_calibration.session.config import SessionConfig
from poe_calibration.session.messages import (
    BAD_SHAPE,
    DUPLICATE_JOINT,
    LENGTH_MISMATCH,
    MISSING_JOINT,
    NAN,
    NO_POSITIONS,
    OUT_OF_ORDER,
    QUATERNION_TOLERANCE,
    REJECTION_REASONS,
    UNKNOWN_TARGET,
    UNNORMALISED_QUATERNION,
)
from poe_calibration.session.stream import StreamBuffer
from poe_calibration.session.window import (
    CapturedSample,
    LastCapture,
    WindowStats,
    average,
    coverage,
    differs_from_last,
    joint_stats,
    moved_since,
    not_still_reason,
    pose_stats,
    uncovered,
)

JOINT_STREAM = "joint_state"
POSE_STREAM = "pose"
_JOINT_RATE_HINT = 1000.0  # Hz, initial buffer sizing only (buffers grow when needed)
_POSE_RATE_HINT = 500.0


@dataclass
class _Counters:
    joint_states: int = 0
    poses: int = 0
    samples: int = 0
    evaluations: int = 0
    clock_jumps: int = 0
    rejected: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(REJECTION_REASONS, 0))


class SampleCollector:
    """Still-pose detection, time matching and averaging of two streams.

    Args:
        joint_names: the model's joint names in model order; messages may name them in
            any order and carry extra joints (ignored).
        config: tolerances and windows.
        prismatic_joints: names of prismatic joints (their positions are divided by
            ``config.length_scale``, like tool positions), in addition to
            ``config.prismatic_joints``.
        on_sample: called with every auto-captured sample; without it, samples queue up
            for :meth:`pop_samples`.
        on_clock_jump: called with the stream's name (``"joint_state"`` or ``"pose"``)
            after a clock jump cleared the streams (see
            ``SessionConfig.clock_jump_messages``).
        targets: the model's target names: the collector then takes target points
            (:meth:`add_point`) instead of tool poses.
    """

    def __init__(self, joint_names: Sequence[str], config: SessionConfig | None = None, *,
                 prismatic_joints: Collection[str] = (),
                 on_sample: Callable[[CapturedSample], None] | None = None,
                 on_clock_jump: Callable[[str], None] | None = None,
                 targets: Sequence[str] | None = None) -> None:
        self.joint_names = tuple(joint_names)
        self.targets = None if targets is None else tuple(targets)
        if self.targets is not None and (not self.targets
                                         or len(set(self.targets)) != len(self.targets)):
            raise SampleError(f"target names must be non-empty and unique: {self.targets}")
        self._target_index = {name: i for i, name in enumerate(self.targets or ())}
        if not self.joint_names or len(set(self.joint_names)) != len(self.joint_names):
            raise SampleError(f"joint names must be non-empty and unique: {self.joint_names}")
        self.config = config or SessionConfig()
        prismatic_joints = set(prismatic_joints) | set(self.config.prismatic_joints)
        unknown = prismatic_joints - set(self.joint_names)
        if unknown:
            raise ConfigError(f"prismatic joints {sorted(unknown)} are not model joints",
                              source="SampleCollector.prismatic_joints")
        self.on_sample = on_sample
        self.on_clock_jump = on_clock_jump
        self._time_offset = 0.0
        self.armed = True
        self._counters = _Counters()
        self._joint_scale = np.array([self.config.length_scale if name in prismatic_joints
                                      else 1.0 for name in self.joint_names])
        self._cached_names: tuple[str, ...] | None = None
        self._cached_index: NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        horizon = 2 * self.config.window + self.config.max_time_offset + 0.1
        self._joints = StreamBuffer(len(self.joint_names), horizon,
                                    math.ceil(horizon * _JOINT_RATE_HINT))
        self._poses = StreamBuffer(7 if self.targets is None else 4, horizon,
                                   math.ceil(horizon * _POSE_RATE_HINT))
        self._pending: list[CapturedSample] = []
        self._next_eval = -math.inf
        self._last_capture: LastCapture | None = None
        self._late = [0, 0]  # consecutive out-of-order stamps: joint states, poses

    @property
    def time_offset(self) -> float:
        """Seconds added to pose stamps to put them on the joint clock."""
        return self._time_offset

    @time_offset.setter
    def time_offset(self, value: float) -> None:
        self._time_offset = float(value)
        self._next_eval = -math.inf  # the common time may go back: evaluate afresh

    # -- counters -------------------------------------------------------------------------

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected messages by reason (every reason present, zero when none)."""
        return self._counters.rejected

    @property
    def accepted(self) -> tuple[int, int]:
        """(joint-state messages, pose messages) accepted."""
        return self._counters.joint_states, self._counters.poses

    @property
    def clock_jumps(self) -> int:
        """Clock jumps back detected so far (each cleared the streams)."""
        return self._counters.clock_jumps

    @property
    def evaluations(self) -> int:
        """Stillness evaluations of the auto capture so far: its cost grows with these,
        not with the messages (see ``SessionConfig.eval_period``)."""
        return self._counters.evaluations

    @property
    def buffers(self) -> tuple[StreamBuffer, StreamBuffer]:
        """The joint-state and tracker stream buffers (SI rows; for inspection only)."""
        return self._joints, self._poses

    @property
    def last_joint_stamp(self) -> float:
        """The newest accepted joint-state stamp (s; -inf before the first)."""
        return float(self._joints.last_stamp)

    @property
    def captured(self) -> int:
        """Samples captured so far (auto and on demand)."""
        return self._counters.samples

    # -- input ------------------------------------------------------------------------

    def add_joint_state(self, stamp: float, names: Sequence[str],
                        positions: Sequence[float] | NDArray[np.float64]) -> str | None:
        """Feed one joint-state message; returns None if accepted, else the reason key."""
        if len(positions) == 0:
            return self.reject(NO_POSITIONS)
        if len(names) != len(positions):
            return self.reject(LENGTH_MISMATCH)
        index = self._index_of(names)
        if isinstance(index, str):
            return self.reject(index)
        values = np.asarray(positions, dtype=float)[index]
        if not (math.isfinite(stamp) and np.isfinite(values).all()):
            return self.reject(NAN)
        if stamp < self._joints.last_stamp:
            return self._out_of_order(0)
        self._late[0] = 0
        self._joints.append(stamp, values)
        self._counters.joint_states += 1
        self._maybe_evaluate()
        return None

    @property
    def points(self) -> bool:
        """Whether this collector takes target points (else tool poses)."""
        return self.targets is not None

    def add_pose(self, stamp: float, position: ArrayLike,
                 quaternion_xyzw: ArrayLike) -> str | None:
        """Feed one tool pose (position in m, unit quaternion x,y,z,w); None if accepted."""
        if self.targets is not None:
            raise SampleError("this session takes target points (add_point), not poses")
        pos = np.asarray(position, dtype=float)
        quat = np.asarray(quaternion_xyzw, dtype=float)
        if pos.shape != (3,) or quat.shape != (4,):
            return self.reject(BAD_SHAPE)
        row = np.concatenate((pos, quat))
        if not (math.isfinite(stamp) and np.isfinite(row).all()):
            return self.reject(NAN)
        norm = math.sqrt(float(quat @ quat))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            return self.reject(UNNORMALISED_QUATERNION)
        if stamp < self._poses.last_stamp:
            return self._out_of_order(1)
        self._late[1] = 0
        row[3:] /= norm
        self._poses.append(stamp, row)
        self._counters.poses += 1
        self._maybe_evaluate()
        return None

    def add_point(self, stamp: float, position: ArrayLike, marker: str | int) -> str | None:
        """Feed one target point (position in m) of target ``marker`` (a target name or
        index); None if accepted, else the reason key (``unknown_target`` for a name or
        index not among the targets)."""
        if self.targets is None:
            raise SampleError("this session takes tool poses (add_pose); give the "
                              "targets to take points")
        index = self._target_index.get(marker) if isinstance(marker, str) else marker
        if (index is None or isinstance(index, bool) or not isinstance(index, int | np.integer)
                or not 0 <= index < len(self.targets)):
            return self.reject(UNKNOWN_TARGET)
        pos = np.asarray(position, dtype=float)
        if pos.shape != (3,):
            return self.reject(BAD_SHAPE)
        if not (math.isfinite(stamp) and np.isfinite(pos).all()):
            return self.reject(NAN)
        if stamp < self._poses.last_stamp:
            return self._out_of_order(1)
        self._late[1] = 0
        self._poses.append(stamp, np.array([pos[0], pos[1], pos[2], float(index)]))
        self._counters.poses += 1
        self._maybe_evaluate()
        return None

    # -- output -----------------------------------------------------------------------

    def pop_samples(self) -> list[CapturedSample]:
        """The auto-captured samples not yet popped (when no ``on_sample`` is set)."""
        samples, self._pending = self._pending, []
        return samples

    def capture_now(self) -> CapturedSample:
        """One sample from the latest common window, on demand.

        The sample must be of the pose both streams report now, judged by their own
        stamps (never by the time of the call): neither stream's newest stamp may be
        more than a window from the other's (a stream that stopped reporting is stale),
        the common window must be covered and still, and neither stream may have moved
        between the window and its newest message.

        Raises:
            InsufficientDataError: a stream has no data, lags the other by more than a
                window, or does not cover the window.
            SampleError: the streams are not still, or moved since the common window
                (names the stream, spread and tolerance).
        """
        t_end = self._common_end()
        self._check_lag()
        joints, poses = self._stats(t_end)
        why_not = uncovered(self.config, self._tracker_name, joints, poses, t_end)
        if why_not:
            raise InsufficientDataError(why_not, source="capture_now")
        reason = (self._not_still_reason(joints, poses)
                  or moved_since(self.config, self.joint_names, self.points, self._joints,
                                 self._poses, self._time_offset, t_end))
        if reason:
            raise SampleError(f"not still: {reason}", source="capture_now")
        return self._capture(joints, poses)

    def why_not_captured(self, t_end: float) -> str:
        """Why the window ending at ``t_end`` (joint clock) is not a sample: the coverage
        and stillness checks of the auto capture, in its order, on the buffered data
        ('' when the window is covered and still). For diagnosis (:mod:`.dwells`)."""
        if not (len(self._joints) and len(self._poses)):
            return "no buffered data of one stream (a clock jump cleared them?)"
        joints, poses = self._stats(t_end)
        return (uncovered(self.config, self._tracker_name, joints, poses, t_end)
                or self._not_still_reason(joints, poses))

    def rearm(self) -> None:
        """Allow the next still window to be captured even without motion first."""
        self.armed = True
        self._last_capture = None
        self._next_eval = -math.inf

    def reconfigure(self, config: SessionConfig) -> None:
        """Judge stillness and matching by ``config`` from now on (a node's parameters
        changed while running). The buffered messages, counters, samples and the arming
        state are kept, so the dwell the robot stands at is not captured twice; when
        ``auto_capture`` comes on, only windows ending after the newest message so far
        are captured (none from while it was off). ``length_scale`` and
        ``prismatic_joints`` come from the model and must not change.
        """
        if (config.length_scale, config.prismatic_joints) != (
                self.config.length_scale, self.config.prismatic_joints):
            raise ConfigError("length_scale and prismatic_joints are the model's: they "
                              "cannot change in a running session", source="reconfigure")
        switched_on = config.auto_capture and not self.config.auto_capture
        self.config = config
        horizon = 2 * config.window + config.max_time_offset + 0.1
        self._joints.horizon = self._poses.horizon = horizon
        newest = max(self._joints.last_stamp, self._poses.last_stamp + self._time_offset)
        self._next_eval = math.nextafter(newest, math.inf) if switched_on else -math.inf

    def clear_streams(self) -> None:
        """Forget buffered messages (after a clock jump); counters and samples are kept."""
        self._joints.clear()
        self._poses.clear()
        self._next_eval = -math.inf
        self._late = [0, 0]

    # -- matching -----------------------------------------------------------------------

    def _index_of(self, names: Sequence[str]) -> NDArray[np.intp] | str:
        """Message positions of the model joints, cached for a repeated name list; the
        reason when a model joint is missing or a name given twice (which value would
        be the joint's?)."""
        key = names if isinstance(names, tuple) else tuple(names)
        if key != self._cached_names:
            positions = {name: i for i, name in enumerate(key)}
            if len(positions) != len(key):
                return DUPLICATE_JOINT
            if any(name not in positions for name in self.joint_names):
                return MISSING_JOINT
            self._cached_names = key
            self._cached_index = np.array([positions[name] for name in self.joint_names],
                                          dtype=np.intp)
        return self._cached_index

    def reject(self, reason: str) -> str:
        """Count a message dropped for ``reason`` (one of ``REJECTION_REASONS``; the
        session's message rules reject through here too); returns ``reason``."""
        self._counters.rejected[reason] += 1
        return reason

    def _out_of_order(self, stream: int) -> str:
        """Reject a stamp older than the stream's newest; detect a clock jump back."""
        self._late[stream] += 1
        limit = self.config.clock_jump_messages
        if limit and self._late[stream] >= limit:
            self.clear_streams()
            self._counters.clock_jumps += 1
            if self.on_clock_jump is not None:
                self.on_clock_jump(POSE_STREAM if stream else JOINT_STREAM)
        return self.reject(OUT_OF_ORDER)

    def _common_end(self) -> float:
        if not len(self._joints):
            raise InsufficientDataError("no joint states received", source="capture_now")
        if not len(self._poses):
            raise InsufficientDataError("no target points received" if self.points
                                        else "no tool poses received", source="capture_now")
        return min(self._joints.last_stamp, self._poses.last_stamp + self._time_offset)

    def _check_lag(self) -> None:
        """A stream whose newest stamp is more than a window behind the other's stopped
        reporting: its data is not of the current pose."""
        lag = self._joints.last_stamp - (self._poses.last_stamp + self._time_offset)
        if abs(lag) > self.config.window:
            behind = self._tracker_name if lag > 0 else "joint-state"
            raise InsufficientDataError(f"{behind} stream is {abs(lag):.3g} s behind the "
                                        "other (no recent data)", source="capture_now")

    @property
    def _tracker_name(self) -> str:
        return "target-point" if self.points else "pose"

    def _stats(self, t_end: float) -> tuple[WindowStats, WindowStats]:
        """Both streams' statistics over the window ending at ``t_end``."""
        return (joint_stats(self.config, self._joints, t_end),
                pose_stats(self.config, self._poses, t_end, self._time_offset, self.points))

    def _not_still_reason(self, joints: WindowStats, poses: WindowStats) -> str:
        return not_still_reason(self.config, self.joint_names, self.points, joints, poses)

    def evaluate(self) -> None:
        """One auto-capture step at the streams' common end, due or not (each message
        triggers one when due); nothing without data of both streams or with
        ``auto_capture`` off. A second step at the same end captures nothing new."""
        if self.config.auto_capture and len(self._joints) and len(self._poses):
            self._evaluate(min(self._joints.last_stamp,
                               self._poses.last_stamp + self._time_offset))

    def _maybe_evaluate(self) -> None:
        if not (self.config.auto_capture and len(self._joints) and len(self._poses)):
            return
        t_end = min(self._joints.last_stamp, self._poses.last_stamp + self._time_offset)
        if t_end < self._next_eval:
            return
        self._evaluate(t_end)

    def _evaluate(self, t_end: float) -> None:
        """One auto-capture step at common time ``t_end``; schedules the next one.

        Cheap checks first: joints, then tool position, then orientation, coverage and
        capture. When armed and a window is moving because two samples of one joint (or
        tool position coordinate) differ by more than the tolerance, every later window
        holding both is moving too, so the next evaluation is skipped to when the older
        one leaves the window (exact: the same windows are captured). Disarmed (a sample
        of this dwell taken) and still over a covered window, only motion matters and is
        looked for every ``motion_check_period``.
        """
        cfg = self.config
        self._counters.evaluations += 1
        joints = joint_stats(cfg, self._joints, t_end)
        if joints.moving:
            self._moving(t_end, joints, cfg.joint_still_tol, None)
            return
        poses = pose_stats(cfg, self._poses, t_end, self._time_offset, self.points,
                           lazy=True)
        if poses.moving:
            self._moving(t_end, poses, cfg.pose_still_tol_position, 3)
            return
        self._next_eval = t_end + cfg.eval_period
        if coverage(cfg, joints.stamps, t_end) or coverage(cfg, poses.stamps, t_end):
            return
        self._next_eval = t_end + cfg.motion_check_period
        if not (self.armed
                or differs_from_last(cfg, self._last_capture, self.points, joints, poses)):
            return
        sample = self._capture(joints, poses)
        if self.on_sample is not None:
            self.on_sample(sample)
        else:
            self._pending.append(sample)

    def _moving(self, t_end: float, stats: WindowStats, tol: float,
                columns: int | None) -> None:
        """Arm, and schedule the next evaluation after the windows known to be moving."""
        self.armed = True
        next_eval = t_end + self.config.eval_period
        values = stats.values if columns is None else stats.values[:, :columns]
        away = (np.abs(values - values[-1]) > tol).any(axis=1)
        if columns is not None and self.points:  # another target: as good as motion
            away |= stats.values[:, 3] != stats.values[-1, 3]
        far = np.flatnonzero(away)
        if len(far):
            # windows ending in [t_end, stamps[far[-1]] + window] hold both rows
            next_eval = max(next_eval, float(stats.stamps[far[-1]]) + self.config.window)
        self._next_eval = next_eval

    # -- capture ------------------------------------------------------------------------

    def _capture(self, joints: WindowStats, poses: WindowStats) -> CapturedSample:
        """Average both windows into a sample, disarm and remember it."""
        sample, self._last_capture = average(self.config, self._joint_scale, self.points,
                                             joints, poses)
        self.armed = False
        self._counters.samples += 1
        return sample
