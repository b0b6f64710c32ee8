"""Run the core's small dense algebra on one BLAS thread.

The core's matrices are thin (6m × p with p ≈ 30): OpenBLAS spreads even a 600 × 60
product over every core, and on a busy machine its threads wait for each other, many
times longer than one thread takes for the whole product. threadpoolctl limits the BLAS
pool around a call and restores it afterwards, so a user's own numpy keeps its threads.

threadpoolctl is an accelerator, not a requirement: without it (it has no rosdep key, so
a rosdep-only install may lack it) the functions run unchanged on the BLAS pool as it is
(``OPENBLAS_NUM_THREADS=1`` then gives the same effect for the whole process).
"""

from __future__ import annotations

import functools
import importlib.util
import sys
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

# threadpoolctl is optional (see above); it is imported at the first limited call, since
# its import takes longer than a small identification
HAS_THREADPOOLCTL: bool = importlib.util.find_spec("threadpoolctl") is not None

P = ParamSpec("P")
R = TypeVar("R")
_blas: list[Any] | None = None  # threadpoolctl's controllers of the loaded BLAS libraries
_with_scipy = False  # whether scipy's own BLAS was loaded when they were listed


def _controllers() -> list[Any]:
    """The BLAS libraries' controllers, listed at the first call (threadpoolctl is slow
    to import) and again once scipy.linalg, with its own OpenBLAS, has been imported."""
    global _blas, _with_scipy
    scipy_loaded = "scipy.linalg" in sys.modules
    if _blas is None or (scipy_loaded and not _with_scipy):
        from threadpoolctl import ThreadpoolController

        _blas = ThreadpoolController().select(user_api="blas").lib_controllers
        _with_scipy = scipy_loaded
    return _blas


def single_blas_thread(func: Callable[P, R]) -> Callable[P, R]:
    """Decorate ``func`` to run with the BLAS pool limited to one thread. The libraries'
    own controllers are set directly: ``ThreadpoolController.limit`` re-inspects them
    at every call, a cost that shows beside a millisecond identification. Without
    threadpoolctl ``func`` is returned as it is."""
    if not HAS_THREADPOOLCTL:
        return func

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        blas = _controllers()
        before = [lib.num_threads for lib in blas]
        for lib, threads in zip(blas, before, strict=True):
            if threads != 1:
                lib.set_num_threads(1)
        try:
            return func(*args, **kwargs)
        finally:
            for lib, threads in zip(blas, before, strict=True):
                if threads != 1:
                    lib.set_num_threads(threads)

    return wrapper
