"""A one-line progress bar on stderr, drawn only when the stream is a terminal.

The terminal is the CLI's: the layers below report progress through a ``(done, total)``
callback (``core.planning.simulate.monte_carlo``, ``session.replay.replay``), and the long-running
commands (``replay``, ``simulate``) pass a :class:`Progress` as that callback. It is
redrawn at most ten times a second, so it costs nothing in a hot loop.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``bar(done, total)`` (or ``bar.update(done)``) redraws; ``close()`` ends the line.

    A call with ``done == 0`` restarts the clock: work before it (a replay's clock-offset
    pass) does not count in the elapsed time and the estimate of what is left.
    """

    def __init__(self, label: str, total: int = 0, stream: TextIO | None = None,
                 unit: str = "") -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.label, self.total, self.unit = label, total, unit
        self._t0 = time.perf_counter()
        self._next = 0.0
        self._drawn = False

    def __call__(self, done: int, total: int) -> None:
        self.total = total
        if done == 0:
            self._t0 = time.perf_counter()
        self.update(done)

    def update(self, done: int) -> None:
        if not self.enabled or self.total <= 0:
            return
        now = time.perf_counter()
        if now < self._next and done < self.total:
            return
        self._next = now + 0.1
        frac = min(1.0, done / self.total)
        elapsed = now - self._t0
        eta = elapsed / frac * (1 - frac) if frac > 0 else 0.0
        self.stream.write(f"\r{self.label} [{'#' * int(30 * frac):<30}] {100 * frac:5.1f}% "
                          f"{done}/{self.total}{self.unit} {elapsed:6.1f} s (eta {eta:4.0f} s)")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
