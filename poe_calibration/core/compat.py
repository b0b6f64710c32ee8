"""Version-specific numpy and scipy code, in one place.

The package supports Ubuntu 24.04's libraries (numpy 1.26.4, scipy 1.11.4: what ROS 2
Jazzy users have) as well as the newest releases; anything that exists in only some of
them is chosen here, once, and the rest of the package imports it from here.

Importing this module imports numpy only: scipy.spatial is loaded by the first
:func:`rotation_from_matrix` (the commands that never need it do not wait for it:
benchmarks/STARTUP.md).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

__all__ = ["HAS_NUMPY_VECDOT", "einsum_vecdot", "from_matrix_assumes_valid",
           "rotation_from_matrix", "trapezoid", "vecdot"]


def einsum_vecdot(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """a·b over the last axis with ``np.einsum``: numpy 1.26's way to write ``np.vecdot``
    (added in numpy 2.0), for real arrays."""
    return np.einsum("...i,...i->...", np.asarray(a), np.asarray(b))


HAS_NUMPY_VECDOT: bool = hasattr(np, "vecdot")
"""Whether numpy has ``vecdot`` (numpy >= 2.0)."""

# numpy 2's vecdot costs about half of einsum on the small batches of the hot paths
vecdot: Callable[[ArrayLike, ArrayLike], NDArray[np.float64]] = (
    np.vecdot if HAS_NUMPY_VECDOT else einsum_vecdot)
"""a·b over the last axis: ``np.vecdot`` where numpy has it, else :func:`einsum_vecdot`."""

# numpy 2.0 renamed trapz to trapezoid (and 2.4 removed trapz); scipy.integrate's would
# import scipy.optimize, scipy.sparse and scipy.linalg with it, for one sum
# (looked up by a computed name: each numpy lacks one of the two, and the type check runs
# on either)
trapezoid: Callable[..., Any] = getattr(np, "trapezoid" if hasattr(np, "trapezoid") else "trapz")
"""The trapezoidal rule: ``np.trapezoid`` (numpy >= 2.0), else ``np.trapz``."""


@cache
def from_matrix_assumes_valid() -> bool:
    """Whether ``Rotation.from_matrix`` takes ``assume_valid`` (newer SciPy); asked once,
    when first needed."""
    from scipy.spatial.transform import Rotation

    try:
        Rotation.from_matrix(np.eye(3), assume_valid=True)
    except TypeError:  # SciPy before assume_valid (e.g. 1.11)
        return False
    return True


def rotation_from_matrix(matrix: ArrayLike) -> Rotation:
    """``Rotation.from_matrix`` of matrices known to be rotations: without re-orthogonalising
    them where SciPy can skip it (``assume_valid=True``), else SciPy's plain call (the same
    rotations, a little slower)."""
    from scipy.spatial.transform import Rotation

    if from_matrix_assumes_valid():
        return Rotation.from_matrix(matrix, assume_valid=True)
    return Rotation.from_matrix(matrix)
