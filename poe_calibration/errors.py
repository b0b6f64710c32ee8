"""The package's errors, for users: ``from poe_calibration.errors import ModelError``.

Each layer defines its own: the base and the core's classes in
:mod:`poe_calibration.core.errors` (so the core imports nothing above it),
:class:`~poe_calibration.session.errors.SettingError` and
:class:`~poe_calibration.session.errors.RecordingError` in the session layer,
:class:`~poe_calibration.io.errors.BagError` in the io layer. This module re-exports
them all; the session's and the io layer's are loaded on first use (their modules import
only the error modules below them: no numpy, no rosbags).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from poe_calibration.core.errors import (
    ConfigError,
    IdentificationError,
    InsufficientDataError,
    ModelError,
    PoeCalibrationError,
    SampleError,
)

if TYPE_CHECKING:
    from poe_calibration.io.errors import BagError
    from poe_calibration.session.errors import RecordingError, SettingError

__all__ = [
    "BagError",
    "ConfigError",
    "IdentificationError",
    "InsufficientDataError",
    "ModelError",
    "PoeCalibrationError",
    "RecordingError",
    "SampleError",
    "SettingError",
]

_LAYER_ERRORS = {  # name -> the module above the core that defines it
    "BagError": "poe_calibration.io.errors",
    "RecordingError": "poe_calibration.session.errors",
    "SettingError": "poe_calibration.session.errors",
}


def _layer_error(name: str) -> Any:
    """A session or io error, imported only when asked for."""
    module = _LAYER_ERRORS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # found directly from now on
    return value


if not TYPE_CHECKING:  # the checkers see the imports above
    __getattr__ = _layer_error
