"""Stillness: the spreads a window is judged by, why a window is not still, and the
tolerances from the tracker's measurement noise.

The spreads and reasons below are the only ones: the collector's auto capture and
``capture_now`` and the replay's dwell diagnosis (:mod:`.dwells`) all use them.

The collector calls a window *moving* when a spread (max - min) of the readings in it
exceeds a tolerance. Noise alone has a spread that grows with the number of readings N
in the window: a Gaussian's expected max - min grows like ``2 sigma sqrt(2 ln N)``
(about 3.9 sigma for N = 25, 6.5 sigma for N = 1000), and its upper tail is what matters,
since every evaluation of a still window is a chance to call it moving (a false re-arm
gives a duplicate sample in a long dwell) and a tolerance at the typical spread misses
about half the windows.

The rule: a tolerance is the spread that a *still* window of N readings with the given
noise exceeds with probability ``false_motion`` (default 1e-7 per evaluation), computed
from the exact distribution of the noise spread:

* position: each of the 3 coordinates independently N(0, sigma^2); the range R of N
  samples has ``P(R <= r) = N int phi(x) (Phi(x + r) - Phi(x))^(N-1) dx`` and the window
  is still when all 3 ranges are within the tolerance;
* orientation: each reading is the true orientation composed with a rotation vector
  N(0, sigma^2 I3) (sigma per axis, the model's ``sigma_orientation``); the criterion is
  the largest angle between a reading and the newest one, ``max_i |n_i - n_N|``
  (small-angle), whose distribution given ``|n_N| = s`` is a noncentral chi with 3 degrees
  of freedom, integrated over s ~ chi_3.

In sigmas the tolerance is about 9.1 (N = 25) to 10.3 (N = 500) for position and 9.2 to
9.8 for orientation at 1e-7: it depends only weakly (like ``sqrt(ln N)``) on the tracker
rate, so assuming a fast tracker costs little. Motion is still rejected: a tool drift of
v m/s over the window spreads the readings by ``v * window``, so with the paper's noise
(0.02 mm, 0.2 mrad) and a 0.5 s window a drift of about 0.4 mm/s or 4 mrad/s (and any joint
motion above ``joint_still_tol``) is seen as motion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.compat import trapezoid
from poe_calibration.core.spatial.se3 import quaternion_angle

if TYPE_CHECKING:
    from poe_calibration.session.config import SessionConfig

_X = np.linspace(-9.0, 9.0, 3601)  # standard-normal grid for the range integral
_PHI = np.exp(-0.5 * _X**2) / np.sqrt(2.0 * np.pi)
_S = np.linspace(0.0, 10.0, 2001)  # chi_3 grid for the orientation integral
_CHI3 = np.sqrt(2.0 / np.pi) * _S**2 * np.exp(-0.5 * _S**2)
_SQRT_HALF = math.sqrt(0.5)


def normal_upper_tail(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Q(x) = 1 - Φ(x) = ½ erfc(x / √2) of the standard normal, elementwise, with the C
    library's erfc (``math.erfc``; numpy has none): the value of
    ``scipy.special.ndtr(-x)`` to a few ulp in the bulk (the test compares them), without
    importing scipy.special, which takes longer than the rest of a replay's start-up
    (benchmarks/STARTUP.md)."""
    erfc = math.erfc
    return 0.5 * np.array([erfc(v) for v in (np.asarray(x, dtype=float) * _SQRT_HALF).tolist()])


@lru_cache(maxsize=1)
def _phi_x() -> NDArray[np.float64]:
    """Φ on the range grid ``_X`` (computed once, at the first tolerance)."""
    return normal_upper_tail(-_X)


def position_spread_tail(k: float, n: int) -> float:
    """P(any of 3 coordinates' max - min over n N(0, 1) samples > k)."""
    if n < 2:
        return 0.0
    inside = n * trapezoid(_PHI * (normal_upper_tail(-(_X + k)) - _phi_x()) ** (n - 1), _X)
    return float(1.0 - min(1.0, inside) ** 3)


def chi3_cdf(k: float, s: NDArray[np.float64]) -> NDArray[np.float64]:
    """P(|z + μ| <= k) for z ~ N(0, I3) and |μ| = s (…,): the noncentral chi distribution
    with 3 degrees of freedom, in closed form,
    ``1 - Q(k - s) - Q(k + s) - (φ(k - s) - φ(k + s)) / s`` (``1 - 2 Q(k) - 2 k φ(k)`` at
    s = 0): ``scipy.special.chndtr(k**2, 3, s**2)`` to about 1e-15 (the test compares
    them)."""
    s = np.asarray(s, dtype=float)
    positive = s > 0
    density = np.exp(-0.5 * (k - s) ** 2) - np.exp(-0.5 * (k + s) ** 2)
    ratio = np.divide(density, s, out=np.full(s.shape, 2.0 * k * math.exp(-0.5 * k * k)),
                      where=positive) / math.sqrt(2.0 * math.pi)
    return 1.0 - (normal_upper_tail(k - s) + normal_upper_tail(k + s) + ratio)


def orientation_spread_tail(k: float, n: int) -> float:
    """P(max_i |n_i - n_last| > k) for n rotation vectors N(0, I3) (small angles)."""
    if n < 2:
        return 0.0
    inside = trapezoid(_CHI3 * chi3_cdf(k, _S) ** (n - 1), _S)
    return float(1.0 - min(1.0, inside))


@lru_cache(maxsize=64)
def _solve(which: str, n: int, false_motion: float) -> float:
    """The k in [0, 40] where the tail falls to ``false_motion``: regula falsi, Illinois
    variant (an end kept twice has its value halved), on sqrt(-log false_motion) -
    sqrt(-log tail), bisecting while the upper end's tail is 0. A Gaussian-like tail has
    -log tail close to k²/2, so that difference is nearly linear in k, and about 9 tail
    evaluations reach k to 1e-10 relative, below the tails' rounding (bisection took 50).
    The tails decrease in k, from 1 at k = 0."""
    tail = position_spread_tail if which == "position" else orientation_spread_tail
    target = math.sqrt(-math.log(false_motion))

    def f(k: float) -> float:
        t = tail(k, n)
        return target - math.sqrt(max(-math.log(t), 0.0)) if t > 0.0 else -math.inf

    lo, hi, f_lo, f_hi = 0.0, 40.0, target, -math.inf
    kept = 0  # +1: lo moved last, -1: hi moved last
    for _ in range(200):
        if hi - lo <= 1e-10 * hi:
            break
        if math.isinf(f_hi):
            mid = 0.5 * (lo + hi)
        else:
            mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
            if not lo < mid < hi:
                mid = 0.5 * (lo + hi)
        f_mid = f(mid)
        if f_mid == 0.0:
            return mid
        if f_mid > 0.0:
            lo, f_lo = mid, f_mid
            if kept == 1:
                f_hi *= 0.5
            kept = 1
        else:
            hi, f_hi = mid, f_mid
            if kept == -1:
                f_lo *= 0.5
            kept = -1
    return hi


def still_sigmas(n: int, false_motion: float = 1e-7) -> tuple[float, float]:
    """(position, orientation) tolerances in noise sigmas for a window of n readings.

    Args:
        n: readings per window (``window * tracker rate``).
        false_motion: probability that a still window is called moving at one evaluation.
    """
    if not 0.0 < false_motion < 1.0:
        raise ValueError(f"false_motion must be in (0, 1), got {false_motion!r}")
    n = max(int(n), 2)
    return _solve("position", n, false_motion), _solve("orientation", n, false_motion)


# -- spreads and reasons (the collector's rule; see SessionConfig) --------------------


def joint_spreads(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each joint's spread (max - min) over a window of joint rows (m, n), SI."""
    return values.max(axis=0) - values.min(axis=0)


def position_spread(xyz: NDArray[np.float64]) -> float:
    """The largest tool position coordinate spread (max - min) over a window (m, 3)."""
    return float((xyz.max(axis=0) - xyz.min(axis=0)).max())


def orientation_spread(quats: NDArray[np.float64]) -> float:
    """The largest angle (rad) between a tool orientation in the window (m, 4 unit
    quaternions x, y, z, w) and the newest one. The angle decreases in ``|q_i·q_newest|``,
    so only the reading with the smallest one is measured (``se3.quaternion_angle``)."""
    worst = int(np.argmin(np.abs(quats @ quats[-1])))
    return float(quaternion_angle(quats[worst], quats[-1]))


def joint_reason(config: SessionConfig, names: Sequence[str],
                 values: NDArray[np.float64]) -> str:
    """Why joint rows (m, n) over a window are not still ('' when they are)."""
    spread = joint_spreads(values)
    worst = int(np.argmax(spread))
    if spread[worst] <= config.joint_still_tol:
        return ""
    return (f"joint {names[worst]!r} spread {spread[worst]:.3g} > joint_still_tol "
            f"{config.joint_still_tol:g}")


def tracker_reason(config: SessionConfig, position: float, orientation: float = 0.0, *,
                   several_targets: bool = False) -> str:
    """Why tracker readings with these spreads (m, rad) over a window are not still ('' when
    they are); ``several_targets``: target points of more than one target."""
    if position > config.pose_still_tol_position:
        return (f"tool position spread {position:.3g} m > pose_still_tol_position "
                f"{config.pose_still_tol_position:g} m")
    if several_targets:
        return "the window holds points of more than one target"
    if orientation > config.pose_still_tol_orientation:
        return (f"tool orientation spread {orientation:.3g} rad > "
                f"pose_still_tol_orientation {config.pose_still_tol_orientation:g} rad")
    return ""
