"""Turning live or recorded streams into calibration samples (pure numpy/scipy).

Everything that decides what a sample is lives here, once, and the ROS node and the
offline replay call it identically: each message's own fields go to one
:class:`CalibrationSession` (``receive_joint_state``, ``receive_pose``,
``receive_point``).

* :mod:`.messages`: a message's time (a zero stamp falls back to the receive time; a
  stamp ahead of the receiver's clock is dropped), a pose's frame, a target point's
  target, and every reason a message is dropped for;
* :mod:`.collector`: stream matching, stillness and the capture rule, with
  :mod:`.window` (coverage, stillness and the averaged sample of the common window),
  :mod:`.stillness` (the spreads, the reasons, the tolerances from the noise) and
  :mod:`.config` (the settings and their validation, :meth:`SessionConfig.for_model`);
* :mod:`.session`: collector + sample buffer + durable log;
* :mod:`.replay`: recorded streams through a session (the bag replay's loop), with
  :mod:`.dwells` (dwells that gave no sample, and the collector's reason why);
* :mod:`.clock`: the clock offset between two streams;
* :mod:`.errors`: the layer's errors (:class:`SettingError`, :class:`RecordingError`).

What users import from here is the ``if TYPE_CHECKING:`` block of imports below,
which is also ``__all__``; each name loads its module on first use. (The replay itself
is ``poe_calibration.session.replay.replay``: the function has its module's name.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from poe_calibration._exports import lazy_exports

if TYPE_CHECKING:
    from poe_calibration.session.buffer import SampleBuffer as SampleBuffer
    from poe_calibration.session.buffer import SampleSink as SampleSink
    from poe_calibration.session.clock import estimate_time_offset as estimate_time_offset
    from poe_calibration.session.collector import SampleCollector as SampleCollector
    from poe_calibration.session.config import SessionConfig as SessionConfig
    from poe_calibration.session.dwells import DwellMonitor as DwellMonitor
    from poe_calibration.session.dwells import MissedDwell as MissedDwell
    from poe_calibration.session.errors import RecordingError as RecordingError
    from poe_calibration.session.errors import SettingError as SettingError
    from poe_calibration.session.messages import REJECTION_REASONS as REJECTION_REASONS
    from poe_calibration.session.messages import message_stamp as message_stamp
    from poe_calibration.session.messages import point_target_of as point_target_of
    from poe_calibration.session.replay import ReplayOutcome as ReplayOutcome
    from poe_calibration.session.replay import ReplayStats as ReplayStats
    from poe_calibration.session.session import CalibrationSession as CalibrationSession
    from poe_calibration.session.session import SessionLog as SessionLog
    from poe_calibration.session.session import SessionStatus as SessionStatus
    from poe_calibration.session.window import CapturedSample as CapturedSample

if not TYPE_CHECKING:  # __all__ and the lazy loading: the imports above, read once
    __getattr__, __dir__, __all__ = lazy_exports(__name__)
