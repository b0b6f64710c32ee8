"""The one locked interface to the node's calibration session.

The stream pump, the executor's callbacks (``~/capture``, ``~/reset``, the status and
markers timers), the identify worker and the ``~/run_plan`` thread all reach the
session through :class:`SessionAccess`, and only through it: every method takes the
session lock, and none hands out a live reference into the session (samples, rows and
statuses are copies).

- The sample log is written *outside* the session lock (an ``fsync`` takes milliseconds,
  the streams must not wait for it): a captured sample goes to memory under the lock;
  :meth:`SessionAccess.write_log` then copies the rows not yet logged under the lock and
  writes them under a lock of its own. A write that fails (a full disk) leaves them in
  memory, pending; they are written with the next sample, or retried every
  :data:`RETRY_S`, and ``log_error`` in the status says why meanwhile.
- The newest successful identification is kept here (:meth:`SessionAccess.calibrated`)
  with a serial number, for ``~/markers``.
- :meth:`SessionAccess.wait_until` waits on the session's condition, notified on every
  accepted message and sample and by :meth:`SessionAccess.wake`, instead of polling.

Lock order: the log lock, then the session lock (never the other way round).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from poe_calibration.session.buffer import write_rows

if TYPE_CHECKING:
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Model
    from poe_calibration.io.sample_log import SampleLog
    from poe_calibration.session import CalibrationSession, SessionConfig, SessionStatus
    from poe_calibration.session.window import CapturedSample

RETRY_S = 1.0  # a failed log write is tried again at least this often (s)


class SessionAccess:
    """The calibration ``session`` and its sample ``log`` behind their locks.

    ``session`` must have been made with ``write_through=False`` (the log is written
    here, outside the lock), and its ``on_sample`` must call :meth:`sample_stored`.
    ``on_written(count)`` is called (under the log lock only, in the order written) when
    ``count`` more samples are in the log: a sample is announced once it is durable.
    ``on_log_error(error, unsaved)`` is called (no lock held) after a log write failed.
    """

    def __init__(self, session: CalibrationSession, log: SampleLog | None, *,
                 on_written: Callable[[int], None] | None = None,
                 on_log_error: Callable[[str, int], None] | None = None) -> None:
        self._session = session
        self._log = log
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._log_lock = threading.Lock()
        self._dirty = False  # a sample was stored since the last log write
        self._retry_at = 0.0
        self._generation = 0  # sample sets: reset() starts the next
        self._calibrated: Model | None = None
        self._serial = 0  # successful identifications so far
        self.on_written = on_written
        self.on_log_error = on_log_error

    # -- the streams (the pump thread, or the executor without the pump) ----------------

    def receive_joint_state(self, sec: int, nanosec: int, received_ns: int,
                            names: Any, positions: Any) -> str | None:
        """``CalibrationSession.receive_joint_state`` under the lock; the log written
        after."""
        with self._lock:
            reason = self._session.receive_joint_state(sec, nanosec, received_ns, names,
                                                       positions)
            if reason is None:
                self._changed.notify_all()
        self.write_log()
        return reason

    def receive_pose(self, sec: int, nanosec: int, received_ns: int, position: Any,
                     quaternion: Any, frame_id: str) -> str | None:
        """``CalibrationSession.receive_pose`` (frame checked) under the lock."""
        with self._lock:
            reason = self._session.receive_pose(sec, nanosec, received_ns, position,
                                                quaternion, frame_id)
            if reason is None:
                self._changed.notify_all()
        self.write_log()
        return reason

    def receive_point(self, sec: int, nanosec: int, received_ns: int, position: Any,
                      frame_id: str) -> str | None:
        """``CalibrationSession.receive_point`` under the lock."""
        with self._lock:
            reason = self._session.receive_point(sec, nanosec, received_ns, position,
                                                 frame_id)
            if reason is None:
                self._changed.notify_all()
        self.write_log()
        return reason

    def sample_stored(self, _sample: CapturedSample) -> None:
        """The session stored a sample (called under the lock, by the session)."""
        self._dirty = True
        self._changed.notify_all()

    # -- the log --------------------------------------------------------------------------

    def write_log(self) -> str:
        """Write the samples not yet in the log (nothing to do: returns at once); the
        error of a write that failed ("" when none). Never under the session lock."""
        if self._log is None or not (self._dirty or (
                self._retry_at and time.monotonic() >= self._retry_at)):
            return ""
        with self._log_lock:
            error = self._write_pending()
        if error and self.on_log_error is not None:
            self.on_log_error(error, self.status().unsaved_samples)
        return error

    def _write_pending(self) -> str:
        """Write the pending rows (the log lock held)."""
        assert self._log is not None
        with self._lock:
            self._dirty = False
            generation, start, rows = self._session.log_pending()
        if not rows:
            self._retry_at = 0.0
            return ""
        written, error = write_rows(self._log, rows)  # fsync'd: outside the session lock
        with self._lock:
            self._session.log_written(generation, start, written, error)
        if written and self.on_written is not None:
            self.on_written(written)
        self._retry_at = time.monotonic() + RETRY_S if error is not None else 0.0
        return "" if error is None else str(error)

    def reset(self) -> Path | None:
        """Archive the log (never deleted) and start a new sample set; the archived
        file. Every sample held is written to the log first; if that fails nothing
        changes (OSError: a reset would lose them). Samples captured while the log is
        archived stay, in the new set."""
        with self._log_lock:
            error = self._write_pending() if self._log is not None else ""
            with self._lock:
                unsaved, count = self._session.buffer.unsaved, len(self._session.buffer)
            if unsaved:
                raise OSError(f"{unsaved} samples are not in the sample log yet ({error}): "
                              "a reset now would lose them; free the disk and try again")
            archived = self._log.rotate() if self._log is not None else None
            with self._lock:
                self._session.forget(count)
                self._generation += 1
                self._dirty = True  # what came meanwhile goes to the new log
                self._changed.notify_all()
            if self._log is not None:
                self._write_pending()
        return archived

    def log_problem(self) -> str:
        """What is wrong with the log ("" when every sample held is in it)."""
        with self._lock:
            status = self._session.status()
        if not status.unsaved_samples:
            return ""
        return (f"sample log {self._log.path if self._log else ''} cannot be written "
                f"({status.log_error}): {status.unsaved_samples} samples held in memory "
                "only (kept, and written once the log can be written again)")

    def close_log(self) -> None:
        """Write what is pending (once more) and close the log."""
        if self._log is None:
            return
        with self._log_lock:
            self._write_pending()
            self._log.close()

    # -- capture and settings ---------------------------------------------------------------

    def capture_now(self) -> tuple[CapturedSample, int]:
        """A sample of the newest common window now, and the samples held after it.

        Raises:
            PoeCalibrationError: the streams are not still or not covered (why)."""
        with self._lock:
            sample = self._session.capture_now()
            count = len(self._session.buffer)
        self.write_log()
        return sample, count

    def configure(self, *, time_offset: float | None = None,
                  point_target: str | None = None, config: SessionConfig | None = None,
                  tracker_frame: str | None = None) -> None:
        """New settings from the node's parameters (None: unchanged; ``tracker_frame``
        "" : taken from the next pose)."""
        with self._lock:
            if time_offset is not None:
                self._session.time_offset = time_offset
            if point_target is not None:
                self._session.point_target = point_target or None
            if config is not None:
                self._session.reconfigure(config)
            if tracker_frame is not None:
                self._session.tracker_frame = tracker_frame or None

    # -- reading --------------------------------------------------------------------------

    def samples(self, start: int = 0, stop: int | None = None) -> Samples:
        """A copy of the samples held (or those in ``start:stop``)."""
        with self._lock:
            return self._session.samples(start, stop)

    def snapshot(self, start: int, stop: int | None) -> tuple[int, int, Samples]:
        """(the sample set's generation, samples held, a copy of ``start:stop``)."""
        with self._lock:
            return self._generation, len(self._session.buffer), self._session.samples(start,
                                                                                      stop)

    def count(self) -> tuple[int, int]:
        """(the sample set's generation, samples held)."""
        with self._lock:
            return self._generation, len(self._session.buffer)

    def status(self) -> SessionStatus:
        """The session's counters (a copy)."""
        with self._lock:
            return self._session.status()

    def accepted(self) -> tuple[int, int]:
        """(joint-state messages, tracker messages) accepted so far."""
        with self._lock:
            return self._session.collector.accepted

    def latest_joints(self) -> NDArray[np.float64] | None:
        """A copy of the newest joint positions (SI, model order); None before any."""
        with self._lock:
            joints = self._session.collector.buffers[0]
            return joints.latest().copy() if len(joints) else None

    def why_not_captured(self) -> str:
        """Why the window ending at the newest joint state is not a sample."""
        with self._lock:
            collector = self._session.collector
            return collector.why_not_captured(collector.last_joint_stamp)

    @property
    def tracker_frame(self) -> str:
        """The frame the tool poses are in ("" before the first)."""
        with self._lock:
            return self._session.tracker_frame or ""

    # -- identifications --------------------------------------------------------------------

    def calibrated_with(self, model: Model) -> None:
        """``model`` is the newest successful identification."""
        with self._lock:
            self._calibrated = model
            self._serial += 1

    def calibrated(self) -> tuple[int, Model | None]:
        """(how many identifications succeeded so far, the newest one's model)."""
        with self._lock:
            return self._serial, self._calibrated

    # -- waiting ------------------------------------------------------------------------------

    def wait_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``done()`` (evaluated under the session lock: it may call this
        object's methods) or ``timeout`` s passed; ``done()`` at the end. Woken by every
        accepted message and sample and by :meth:`wake`."""
        with self._changed:
            return bool(self._changed.wait_for(done, timeout=max(timeout, 0.0)))

    def wake(self) -> None:
        """Wake every :meth:`wait_until` to look at its condition again."""
        with self._changed:
            self._changed.notify_all()

