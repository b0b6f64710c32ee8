"""The io layer's error: a recorded bag (a rosbag2 folder or a bare ``.mcap``).

A bag is a recording, so :class:`BagError` subclasses the session layer's
:class:`~poe_calibration.session.errors.RecordingError`: ``except RecordingError``
catches both what the replay finds in the streams and what the reader finds in the file.
This module imports only the error modules below it (no numpy, no rosbags).
"""

from __future__ import annotations

from poe_calibration.session.errors import RecordingError

__all__ = ["BagError"]


class BagError(RecordingError):
    """A recorded bag cannot be read, written or lacks what the replay needs; the
    source names the bag."""
