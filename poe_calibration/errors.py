"""The package's errors, for users: ``from poe_calibration.errors import ModelError``.

Each layer defines its own: the base and the core's classes in
:mod:`poe_calibration.core.errors` (so the core imports nothing above it),
:class:`~poe_calibration.session.errors.SettingError` and
:class:`~poe_calibration.session.errors.RecordingError` in the session layer,
:class:`~poe_calibration.io.errors.BagError` in the io layer. This module re-exports
them all, each loaded on first use (the error modules import only the ones below them:
no numpy, no rosbags), from its one list below (``poe_calibration._exports``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from poe_calibration._exports import lazy_exports

if TYPE_CHECKING:
    from poe_calibration.core.errors import ConfigError as ConfigError
    from poe_calibration.core.errors import IdentificationError as IdentificationError
    from poe_calibration.core.errors import InsufficientDataError as InsufficientDataError
    from poe_calibration.core.errors import ModelError as ModelError
    from poe_calibration.core.errors import PoeCalibrationError as PoeCalibrationError
    from poe_calibration.core.errors import SampleError as SampleError
    from poe_calibration.io.errors import BagError as BagError
    from poe_calibration.session.errors import RecordingError as RecordingError
    from poe_calibration.session.errors import SettingError as SettingError

if not TYPE_CHECKING:  # __all__ and the lazy loading: the imports above, read once
    __getattr__, __dir__, __all__ = lazy_exports(__name__)
