"""Turning live or recorded streams into calibration samples (pure numpy/scipy).

The ROS node and the offline bag replay both feed plain numbers (stamps in s, SI
positions) to one :class:`CalibrationSession`; see :mod:`.collector` for the stillness,
matching and capture rule.
"""

from poe_calibration.session.buffer import SampleBuffer, SampleSink
from poe_calibration.session.clock import estimate_time_offset
from poe_calibration.session.collector import (
    REJECTION_REASONS,
    CapturedSample,
    SampleCollector,
)
from poe_calibration.session.config import SessionConfig
from poe_calibration.session.session import CalibrationSession, SessionLog, SessionStatus

__all__ = [
    "REJECTION_REASONS",
    "CalibrationSession",
    "CapturedSample",
    "SampleBuffer",
    "SampleCollector",
    "SampleSink",
    "SessionConfig",
    "SessionLog",
    "SessionStatus",
    "estimate_time_offset",
]
