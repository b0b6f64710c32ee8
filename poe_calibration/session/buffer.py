"""Captured samples held in memory and, optionally, written to a durable log."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.errors import SampleError
from poe_calibration.session.window import CapturedSample


class SampleSink(Protocol):
    """Where each captured sample is durably written (e.g. ``io.sample_log.SampleLog``).

    The session layer sits below ``io``, so it only knows this interface.
    """

    def append(self, theta: ArrayLike, pose: ArrayLike, stamp: float = ..., *,
               marker: int | None = ...) -> None:
        """Write one sample durably (a target point's with its ``marker``)."""


class SampleBuffer:
    """The captured samples of one calibration session, in capture order.

    Args:
        joint_names: the model's joint names in model order.
        sink: if given, every added sample is written to it first (so what is in memory
            is always also on disk).
        points: the samples are target points (each with a marker; the sink's
            ``append`` then takes ``marker=``).
    """

    def __init__(self, joint_names: Sequence[str], sink: SampleSink | None = None, *,
                 points: bool = False) -> None:
        self.joint_names = tuple(joint_names)
        self.sink = sink
        self.points = points
        self._markers: list[int] = []
        self._theta: list[NDArray[np.float64]] = []
        self._poses: list[NDArray[np.float64]] = []
        self._stamps: list[float] = []

    def __len__(self) -> int:
        return len(self._theta)

    def add(self, sample: CapturedSample) -> None:
        """Append one captured sample (to the sink first, if any)."""
        self.add_values(sample.theta, sample.pose, sample.stamp, marker=sample.marker)

    def add_values(self, theta: ArrayLike, pose: ArrayLike, stamp: float = float("nan"),
                   *, write: bool = True, marker: int | None = None) -> None:
        """Append one sample given as arrays; ``write=False`` skips the sink. A target
        point needs its ``marker`` (and a pose none)."""
        theta_arr = np.array(theta, dtype=float)
        pose_arr = np.array(pose, dtype=float)
        if theta_arr.shape != (len(self.joint_names),) or pose_arr.shape != (4, 4):
            raise SampleError(f"sample must be theta ({len(self.joint_names)},) and a 4x4 "
                              f"pose, got {theta_arr.shape} and {pose_arr.shape}",
                              source="SampleBuffer")
        if (marker is None) == self.points:
            raise SampleError("a target point needs its marker, a pose none" if self.points
                              else "this buffer holds poses: no marker", source="SampleBuffer")
        if write and self.sink is not None:
            if self.points:
                self.sink.append(theta_arr, pose_arr, float(stamp), marker=marker)
            else:
                self.sink.append(theta_arr, pose_arr, float(stamp))
        if marker is not None:
            self._markers.append(int(marker))
        self._theta.append(theta_arr)
        self._poses.append(pose_arr)
        self._stamps.append(float(stamp))

    def extend(self, samples: Samples, *, write: bool = False) -> None:
        """Append a whole sample set (resume: ``write=False``, it is already logged)."""
        if samples.joint_names != self.joint_names:
            raise SampleError(f"joint names {samples.joint_names} differ from "
                              f"{self.joint_names}", source="SampleBuffer")
        if samples.position_only != self.points:
            raise SampleError("cannot mix target points and poses", source="SampleBuffer")
        markers = samples.markers if samples.markers is not None else [None] * len(samples)
        for theta, pose, stamp, marker in zip(samples.theta, samples.poses, samples.stamps,
                                              markers, strict=True):
            self.add_values(theta, pose, stamp, write=write,
                            marker=None if marker is None else int(marker))

    def to_samples(self, start: int = 0, stop: int | None = None) -> Samples:
        """The samples ``start:stop`` (default: all) as a :class:`Samples` record (copies)."""
        n = len(self.joint_names)
        part = slice(start, stop)
        theta = np.array(self._theta[part]).reshape(-1, n)
        poses = np.array(self._poses[part]).reshape(-1, 4, 4)
        stamps = np.array(self._stamps[part], dtype=float)
        if self.points:
            return Samples(self.joint_names, theta, poses, stamps,
                           np.array(self._markers[part], dtype=int))
        return Samples(self.joint_names, theta, poses, stamps)

    def clear(self) -> None:
        """Forget the samples held in memory (the sink is untouched)."""
        self._theta.clear()
        self._poses.clear()
        self._stamps.clear()
        self._markers.clear()
