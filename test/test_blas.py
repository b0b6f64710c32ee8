"""The core's linear algebra runs on one BLAS thread and leaves the user's setting."""

from __future__ import annotations

import subprocess
import sys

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


def test_a_blas_loaded_after_the_first_call_is_limited_too() -> None:
    """scipy.linalg brings its own OpenBLAS; the core no longer imports it, so it can
    appear after the first limited call and must be limited from then on."""
    code = (
        "import sys, numpy as np\n"
        "from threadpoolctl import threadpool_info, threadpool_limits\n"
        "from poe_calibration.core.blas import single_blas_thread\n"
        "def threads():\n"
        "    return sorted((lib['filepath'], lib['num_threads']) for lib in threadpool_info()\n"
        "                  if lib['user_api'] == 'blas')\n"
        "inside = single_blas_thread(threads)\n"
        "assert 'scipy.linalg' not in sys.modules\n"
        "with threadpool_limits(limits=2, user_api='blas'):\n"
        "    first = inside()\n"
        "    import scipy.linalg\n"
        "    with threadpool_limits(limits=2, user_api='blas'):\n"
        "        second, after = inside(), threads()\n"
        "print(len(first), len(second))\n"
        "assert all(n == 1 for _, n in first) and all(n == 1 for _, n in second), second\n"
        "assert len(second) > len(first) and all(n == 2 for _, n in after), after\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr


def test_the_core_runs_without_threadpoolctl() -> None:
    """threadpoolctl is optional (no rosdep key): the decorator then changes nothing."""
    code = ("import sys; sys.modules['threadpoolctl'] = None\n"
            "import numpy as np\n"
            "from poe_calibration.core import blas\n"
            "assert not blas.HAS_THREADPOOLCTL\n"
            "f = blas.single_blas_thread(lambda a: a @ a)\n"
            "assert (f(np.eye(3)) == np.eye(3)).all()\n"
            "from poe_calibration.core.choice.identify import identify\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
