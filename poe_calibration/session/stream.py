"""A bounded, time-ordered buffer of one stream's messages."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

MAX_CAPACITY = 100_000


class StreamBuffer:
    """Time-stamped rows of one stream, oldest first, over a bounded time horizon.

    Rows live in preallocated arrays of twice the capacity; appending is O(1) and, when
    the arrays fill up, the rows younger than ``horizon`` are moved to the front
    (amortised O(1)). Windows are contiguous views, found by binary search. If a stream
    is faster than ``capacity / horizon`` the capacity doubles, up to ``max_capacity``
    rows; beyond that the oldest rows are dropped.
    """

    def __init__(self, width: int, horizon: float, capacity: int,
                 max_capacity: int = MAX_CAPACITY) -> None:
        self.width = width
        self.horizon = horizon
        self.max_capacity = max(max_capacity, 1)
        size = 2 * min(max(capacity, 8), self.max_capacity)
        self._stamps: NDArray[np.float64] = np.empty(size)
        self._values: NDArray[np.float64] = np.empty((size, width))
        self._start = 0
        self._end = 0
        self.last_stamp = -np.inf

    def __len__(self) -> int:
        return self._end - self._start

    @property
    def capacity(self) -> int:
        """Rows held before the oldest are dropped (at the current size)."""
        return len(self._stamps) // 2

    def append(self, stamp: float, values: NDArray[np.float64]) -> None:
        """Add one row; ``stamp`` must not be older than :attr:`last_stamp`."""
        if self._end == len(self._stamps):
            self._compact()
        self._stamps[self._end] = stamp
        self._values[self._end] = values
        self._end += 1
        self.last_stamp = stamp

    def window(self, t_from: float,
               t_to: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Views of the stamps and rows with ``t_from <= stamp <= t_to``."""
        stamps = self._stamps[self._start:self._end]
        lo = int(np.searchsorted(stamps, t_from, side="left"))
        hi = int(np.searchsorted(stamps, t_to, side="right"))
        return stamps[lo:hi], self._values[self._start + lo:self._start + hi]

    def latest(self) -> NDArray[np.float64]:
        """The newest row (a view)."""
        return self._values[self._end - 1]

    def clear(self) -> None:
        """Forget every row (e.g. after a clock jump)."""
        self._start = self._end = 0
        self.last_stamp = -np.inf

    def _compact(self) -> None:
        """Move the rows within ``horizon`` of the newest to the front, growing if needed."""
        stamps = self._stamps[self._start:self._end]
        keep = self._start + int(np.searchsorted(stamps, self.last_stamp - self.horizon))
        live = self._end - keep
        size = len(self._stamps)
        if live > size // 2:
            if size // 2 < self.max_capacity:
                self._grow(min(2 * size, 2 * self.max_capacity), keep)
                return
            keep = self._end - size // 2
            live = size // 2
        self._stamps[:live] = self._stamps[keep:self._end]
        self._values[:live] = self._values[keep:self._end]
        self._start, self._end = 0, live

    def _grow(self, size: int, keep: int) -> None:
        live = self._end - keep
        stamps = np.empty(size)
        values = np.empty((size, self.width))
        stamps[:live] = self._stamps[keep:self._end]
        values[:live] = self._values[keep:self._end]
        self._stamps, self._values = stamps, values
        self._start, self._end = 0, live
