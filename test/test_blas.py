"""The core's linear algebra runs on one BLAS thread and leaves the user's setting."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from poe_calibration.core.blas import single_blas_thread


def blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@single_blas_thread
def inside() -> list[int]:
    np.ones((4, 4)) @ np.ones((4, 4))
    return blas_threads()


@single_blas_thread
def failing() -> None:
    raise RuntimeError("in the middle")


def test_one_thread_inside_and_the_setting_restored_after() -> None:
    with threadpool_limits(limits=2, user_api="blas"):
        libraries = len(blas_threads())  # numpy's and scipy's OpenBLAS in the venv
        assert libraries >= 1
        assert inside() == [1] * libraries
        assert blas_threads() == [2] * libraries
        try:
            failing()
        except RuntimeError:
            pass
        assert blas_threads() == [2] * libraries  # restored when the call raises too


def test_the_core_runs_without_threadpoolctl() -> None:
    """threadpoolctl is optional (no rosdep key): the decorator then changes nothing."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['threadpoolctl'] = None\n"
            "import numpy as np\n"
            "from poe_calibration.core import blas\n"
            "assert blas.ThreadpoolController is None\n"
            "f = blas.single_blas_thread(lambda a: a @ a)\n"
            "assert (f(np.eye(3)) == np.eye(3)).all()\n"
            "from poe_calibration.core.identify import identify\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
