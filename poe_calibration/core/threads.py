"""Run the core's small dense algebra on one BLAS thread.

The core's matrices are thin (6m × p with p ≈ 30): OpenBLAS spreads even a 600 × 60
product over every core, and on a busy two-core machine its threads wait for each
other, measured at 40× slower (3 ms instead of 70 µs). threadpoolctl limits the BLAS
pool around a call and restores it afterwards, so a user's own numpy keeps its threads.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

from threadpoolctl import ThreadpoolController

P = ParamSpec("P")
R = TypeVar("R")
_controller: ThreadpoolController | None = None


def single_blas_thread(func: Callable[P, R]) -> Callable[P, R]:
    """Decorate ``func`` to run with the BLAS pool limited to one thread."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        global _controller
        if _controller is None:
            _controller = ThreadpoolController()
        with _controller.limit(limits=1, user_api="blas"):
            return func(*args, **kwargs)

    return wrapper
