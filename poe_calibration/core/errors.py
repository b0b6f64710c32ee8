"""The errors this package raises on purpose: one hierarchy under PoeCalibrationError.

Each error names where the bad input is (file, line, field, sample, setting or message)
and what was expected; the CLI prints the message and exits with code 2 (never the
traceback), the node logs, counts and drops the message. Where a lower-level error was
the cause (an ``OSError``, a YAML or XML parse error, a ``ValueError`` of ``float``) it
is raised ``from`` it, so ``__cause__`` keeps it for a debugger or a log.

Each layer defines the errors of its own inputs: the base and the core's classes live
here (pure Python, imported by every layer), the session's in
:mod:`poe_calibration.session.errors`, the io layer's in :mod:`poe_calibration.io.errors`,
each subclassing these; the package root re-exports them all as
:mod:`poe_calibration.errors`::

    PoeCalibrationError
    ├── ConfigError            a setting: node parameter, option, session setting
    │   └── SettingError       (session) one SessionConfig field
    ├── ModelError             a model file (YAML, URDF, DH) or model object
    ├── SampleError            a sample: CSV row, message or array entry
    ├── RecordingError         (session) recorded streams the replay cannot use
    │   └── BagError           (io) a recorded bag
    └── IdentificationError    an identification cannot be done as asked
        └── InsufficientDataError  too few or too poorly spread samples
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "IdentificationError",
    "InsufficientDataError",
    "ModelError",
    "PoeCalibrationError",
    "SampleError",
]


class PoeCalibrationError(Exception):
    """Base of every error this package raises on purpose.

    Args:
        message: what is wrong and what is expected (kept as :attr:`message`, so a layer
            above can raise its own class with the same text).
        source: where (a file, ``file:line``, a field or a message); prefixes the text.
    """

    def __init__(self, message: str, *, source: str | None = None) -> None:
        self.message = message
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)


class ConfigError(PoeCalibrationError):
    """A setting is unusable: a node parameter, a command-line option, a session setting,
    or a file or package a setting names; the message names the setting and what is
    expected (the node and the CLI exit with code 2)."""


class ModelError(PoeCalibrationError):
    """A model is malformed or self-contradictory: a model file (YAML, URDF, DH; the
    source names the file and, where known, the line) or a model object."""


class SampleError(PoeCalibrationError):
    """A sample (file row, message or array entry) is malformed."""


class IdentificationError(PoeCalibrationError):
    """The identification (or an estimate from samples) cannot be done as asked."""


class InsufficientDataError(IdentificationError):
    """Too few or too poorly spread samples for the requested identification.

    Attributes:
        needed: how many (samples, rows) it takes, 0 if not a count.
        have: how many there are.
    """

    def __init__(self, message: str, *, needed: int = 0, have: int = 0,
                 source: str | None = None) -> None:
        self.needed = needed
        self.have = have
        super().__init__(message, source=source)
