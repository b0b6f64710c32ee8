"""The calibration session: collector + sample buffer + optional durable log."""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.samples import Samples
from poe_calibration.session.buffer import SampleBuffer
from poe_calibration.session.collector import CapturedSample, SampleCollector
from poe_calibration.session.config import SessionConfig


class SessionLog(Protocol):
    """A resumable, rotatable durable log (``io.samples_csv.SampleLog`` is one)."""

    def append(self, theta: ArrayLike, pose: ArrayLike, stamp: float = ...) -> None:
        """Write one sample durably."""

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


class CalibrationSession:
    """What the node and the bag replay drive: feed messages, get samples.

    Args:
        joint_names: the model's joint names in model order.
        config: stillness and matching settings.
        log: durable log; its existing samples are loaded (resume) and each new sample is
            appended to it.
        prismatic_joints: names of prismatic joints (scaled like lengths), in addition to
            ``config.prismatic_joints``.
        on_sample: called with every sample after it is stored (auto or on demand).
        on_clock_jump: called with the stream's name when a clock jump back cleared the
            buffered streams (``SessionConfig.clock_jump_messages``).
        targets: the model's target names: a *points session* (:meth:`add_point`; the
            log takes ``marker=`` and :meth:`samples` are position-only).
    """

    def __init__(self, joint_names: Sequence[str], config: SessionConfig | None = None, *,
                 log: SessionLog | None = None, prismatic_joints: Collection[str] = (),
                 on_sample: Callable[[CapturedSample], None] | None = None,
                 on_clock_jump: Callable[[str], None] | None = None,
                 targets: Sequence[str] | None = None) -> None:
        self.log = log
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

    def capture_now(self, now: float | None = None) -> CapturedSample:
        """Capture, store and return one sample now (see :meth:`SampleCollector.capture_now`)."""
        sample = self.collector.capture_now(now)
        self._store(sample)
        return sample

    def samples(self, start: int = 0, stop: int | None = None) -> Samples:
        """Every stored sample (resumed and new), or those in ``start:stop``; position-only
        (``Samples.of_points``, with markers) for a points session."""
        return self.buffer.to_samples(start, stop)

    def reset(self) -> Path | None:
        """Start a new sample set: archive the log (never deleted), clear the buffer, re-arm.

        Returns the archived log's path, if there is a log.
        """
        archived = self.log.rotate() if self.log is not None else None
        self.buffer.clear()
        self.collector.rearm()
        return archived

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
                             clock_jumps=self.collector.clock_jumps)

    def _store(self, sample: CapturedSample) -> None:
        self.buffer.add(sample)
        if self.on_sample is not None:
            self.on_sample(sample)
