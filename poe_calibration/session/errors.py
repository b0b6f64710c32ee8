"""The session layer's errors: a bad session setting, a recording the replay cannot use.

Both subclass the core's hierarchy (:mod:`poe_calibration.core.errors`). This module
imports nothing but that, so :mod:`poe_calibration.errors` and the io layer's
:class:`~poe_calibration.io.errors.BagError` can load it without numpy.
"""

from __future__ import annotations

from poe_calibration.core.errors import ConfigError, PoeCalibrationError

__all__ = ["RecordingError", "SettingError"]


class SettingError(ConfigError):
    """A session setting is out of range: :attr:`setting` names it (the node maps it to its
    parameter of the same name, the CLI to its option)."""

    def __init__(self, setting: str, message: str) -> None:
        self.setting = setting
        super().__init__(message, source=f"SessionConfig.{setting}")


class RecordingError(PoeCalibrationError):
    """Recorded streams the replay cannot use: a point recording for a model without
    targets, joint states that lack a model joint. The session knows a recording only
    as :class:`~poe_calibration.session.replay.RecordedStreams`; a bag's own failures
    (unreadable, missing topic) are its subclass
    :class:`~poe_calibration.io.errors.BagError`."""
