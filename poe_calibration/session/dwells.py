"""Dwells that gave no sample, and why: a diagnosis for the replay's report.

A *dwell* is a stretch in which every joint stays within ``joint_still_tol`` of the
stretch's first reading for at least one window. A dwell with no sample captured inside
it is reported with the reason the collector itself gives for the window that ends with
the dwell (:meth:`SampleCollector.why_not_captured
<poe_calibration.session.SampleCollector.why_not_captured>`: the same coverage checks,
spreads and tolerances as the capture). The collector alone decides what is captured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.session.collector import SampleCollector

__all__ = ["DwellMonitor", "MissedDwell"]

NOT_REARMED = ("still and covered, but not re-armed: no motion seen since the previous "
               "sample (the collector takes one sample per dwell)")


@dataclass(frozen=True)
class MissedDwell:
    """A stretch where the joints stood still for a window but no sample was captured."""

    start: float
    end: float
    reason: str


class DwellMonitor:
    """Finds the dwells of the joint stream that produced no sample.

    Feed it the accepted joint states (model order, SI) and the stamps of the samples
    captured, in stream order; call :meth:`finish` at the end. The reasons are asked of
    ``collector`` when a dwell ends, while its buffers still hold the dwell's data.

    Attributes:
        dwells: dwells seen (with or without a sample).
        missed: the dwells without a sample, with the collector's reason.
    """

    def __init__(self, collector: SampleCollector) -> None:
        self.collector = collector
        self.missed: list[MissedDwell] = []
        self.dwells = 0
        self._ref: NDArray[np.float64] | None = None
        self._start = self._last = 0.0
        self._captured: list[float] = []

    def sample(self, stamp: float) -> None:
        """A sample was captured at ``stamp`` (joint clock)."""
        self._captured.append(stamp)

    def joint(self, stamp: float, values: NDArray[np.float64]) -> None:
        """An accepted joint state (model order, SI)."""
        ref = self._ref
        tol = self.collector.config.joint_still_tol
        if ref is not None and float(np.max(np.abs(values - ref))) <= tol:
            self._last = stamp
            return
        self.finish()
        self._ref = values.copy()
        self._start = self._last = stamp

    def reset(self) -> None:
        """Close and forget the current stretch (a clock jump cleared the streams)."""
        self.finish()
        self._ref = None

    def finish(self) -> None:
        """Close the current still stretch (at motion or at the end of the stream)."""
        if self._ref is None or self._last - self._start < self.collector.config.window:
            return
        self.dwells += 1
        start, end = self._start, self._last
        if any(start - 1e-9 <= s <= end + 1e-9 for s in self._captured[-4:]):
            return
        reason = self.collector.why_not_captured(end) or NOT_REARMED
        self.missed.append(MissedDwell(start, end, reason))
