"""The package's errors, for users: ``from poe_calibration.errors import ModelError``.

The hierarchy (one base, :class:`PoeCalibrationError`) is defined in
:mod:`poe_calibration.core.errors`, so the core imports nothing above it; this module
re-exports it, with :class:`~poe_calibration.session.config.SettingError` of the session
layer (loaded on first use).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from poe_calibration.core.errors import (
    BagError,
    ConfigError,
    IdentificationError,
    InsufficientDataError,
    ModelError,
    PoeCalibrationError,
    SampleError,
)

if TYPE_CHECKING:
    from poe_calibration.session.config import SettingError

__all__ = [
    "BagError",
    "ConfigError",
    "IdentificationError",
    "InsufficientDataError",
    "ModelError",
    "PoeCalibrationError",
    "SampleError",
    "SettingError",
]


def _session_error(name: str) -> Any:
    if name == "SettingError":  # the session layer's, imported only when asked for
        from poe_calibration.session.config import SettingError
        return SettingError
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if not TYPE_CHECKING:  # the checkers see the import above
    __getattr__ = _session_error
