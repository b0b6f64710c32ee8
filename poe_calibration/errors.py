"""Typed errors shared by every layer.

Each error names where the bad input is (file, line, field, sample or message) and what
was expected; the CLI turns them into exit code 2, the node into a logged, counted
rejection.
"""

from __future__ import annotations


class PoeCalibrationError(Exception):
    """Base of every error this package raises on purpose."""

    def __init__(self, message: str, *, source: str | None = None) -> None:
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)


class ModelError(PoeCalibrationError):
    """A model (file or object) is malformed or self-contradictory."""


class SampleError(PoeCalibrationError):
    """A sample (file row, message or array entry) is malformed."""


class InsufficientDataError(PoeCalibrationError):
    """Too few or too poorly spread samples for the requested identification."""

    def __init__(self, message: str, *, needed: int = 0, have: int = 0,
                 source: str | None = None) -> None:
        self.needed = needed
        self.have = have
        super().__init__(message, source=source)


class BagError(PoeCalibrationError):
    """A recorded bag cannot be read or lacks what the replay needs."""


class ConfigError(PoeCalibrationError):
    """A node parameter, or a file or package a parameter names, is unusable; the message
    names the parameter and what is expected (the node exits with code 2)."""
