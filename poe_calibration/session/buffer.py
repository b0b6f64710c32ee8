"""Captured samples held in memory and, optionally, written to a durable log.

A sample is in memory first; what is not yet in the log is *pending*
(:meth:`SampleBuffer.pending`). A single-threaded caller writes it at once
(:meth:`SampleBuffer.save`); the node copies the pending rows under its session lock,
writes them outside it (an ``fsync`` never holds the lock) and marks them written
(:meth:`SampleBuffer.written`). A write that fails keeps the samples in memory and
pending, so they are written with the next one that succeeds: nothing measured is lost
while the disk is full.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.errors import PoeCalibrationError, SampleError
from poe_calibration.session.window import CapturedSample


class SampleSink(Protocol):
    """Where each captured sample is durably written (e.g. ``io.sample_log.SampleLog``).

    The session layer sits below ``io``, so it only knows this interface.
    """

    def append(self, theta: ArrayLike, pose: ArrayLike, stamp: float = ..., *,
               marker: int | None = ...) -> None:
        """Write one sample durably (a target point's with its ``marker``)."""


PendingRow = tuple[NDArray[np.float64], NDArray[np.float64], float, int | None]
"""One sample to write: joint coordinates, 4x4 pose, stamp, marker (None for a pose)."""


class SampleBuffer:
    """The captured samples of one calibration session, in capture order.

    Args:
        joint_names: the model's joint names in model order.
        sink: the durable log the samples are written to (see :meth:`save`).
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
        self._saved = 0  # samples [0, _saved) are in the sink
        self._generation = 0  # bumped when samples leave memory (pending starts shift)

    def __len__(self) -> int:
        return len(self._theta)

    def add(self, sample: CapturedSample) -> None:
        """Append one captured sample (pending for the sink, if any)."""
        self.add_values(sample.theta, sample.pose, sample.stamp, marker=sample.marker)

    def add_values(self, theta: ArrayLike, pose: ArrayLike, stamp: float = float("nan"),
                   *, write: bool = True, marker: int | None = None) -> None:
        """Append one sample given as arrays, pending for the sink; ``write=False``: it
        is in the sink already (a resumed log; only before any pending sample). A
        target point needs its ``marker`` (and a pose none)."""
        theta_arr = np.array(theta, dtype=float)
        pose_arr = np.array(pose, dtype=float)
        if theta_arr.shape != (len(self.joint_names),) or pose_arr.shape != (4, 4):
            raise SampleError(f"sample must be theta ({len(self.joint_names)},) and a 4x4 "
                              f"pose, got {theta_arr.shape} and {pose_arr.shape}",
                              source="SampleBuffer")
        if (marker is None) == self.points:
            raise SampleError("a target point needs its marker, a pose none" if self.points
                              else "this buffer holds poses: no marker", source="SampleBuffer")
        if not write and self._saved != len(self):
            raise SampleError("a sample already in the sink cannot follow pending ones",
                              source="SampleBuffer")
        if marker is not None:
            self._markers.append(int(marker))
        self._theta.append(theta_arr)
        self._poses.append(pose_arr)
        self._stamps.append(float(stamp))
        if not write:
            self._saved += 1

    # -- the sink ---------------------------------------------------------------------

    @property
    def unsaved(self) -> int:
        """Samples not yet in the sink (0 without one)."""
        return 0 if self.sink is None else len(self) - self._saved

    def pending(self) -> tuple[int, int, list[PendingRow]]:
        """``(generation, start, rows)``: the samples from index ``start`` on that are
        not in the sink yet (none without a sink), for :meth:`written`."""
        if self.sink is None:
            return self._generation, self._saved, []
        start = self._saved
        markers: list[int | None] = (list(self._markers[start:]) if self.points
                                     else [None] * (len(self) - start))
        rows = list(zip(self._theta[start:], self._poses[start:], self._stamps[start:],
                        markers, strict=True))
        return self._generation, start, rows

    def written(self, generation: int, start: int, count: int) -> None:
        """``count`` rows of :meth:`pending` ``(generation, start, ...)`` are in the sink
        now (ignored when the buffer changed under them: a reset dropped them)."""
        if generation == self._generation and start == self._saved:
            self._saved = min(self._saved + count, len(self))

    def save(self) -> None:
        """Write every pending sample to the sink now (a single-threaded caller; the
        node writes outside its lock with :meth:`pending` and :meth:`written`).

        Raises:
            OSError: the sink could not be written (the samples stay pending); or the
                sink's own error (a closed log).
        """
        if self.sink is None:
            return
        generation, start, rows = self.pending()
        written, error = write_rows(self.sink, rows)
        self.written(generation, start, written)
        if error is not None:
            raise error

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
        self.drop_first(len(self))

    def drop_first(self, count: int) -> None:
        """Forget the first ``count`` samples held in memory (written ones: a reset
        archived them); the later ones stay, pending for the (new) sink."""
        count = min(count, len(self))
        del self._theta[:count], self._poses[:count], self._stamps[:count]
        if self.points:
            del self._markers[:count]
        self._saved = 0
        self._generation += 1


def write_rows(sink: SampleSink,
               rows: Sequence[PendingRow]) -> tuple[int, OSError | PoeCalibrationError | None]:
    """Write ``rows`` to ``sink`` in order, up to the first that fails: how many were
    written, and the failure (None when all were)."""
    for k, (theta, pose, stamp, marker) in enumerate(rows):
        try:
            if marker is None:
                sink.append(theta, pose, stamp)
            else:
                sink.append(theta, pose, stamp, marker=marker)
        except (OSError, PoeCalibrationError) as exc:
            return k, exc
    return len(rows), None
