"""Driving a robot through planned poses: the pure part (no ROS).

- :func:`outside_limits`: which joints of a pose leave the model's joint limits;
- :func:`move_time`: the shortest time of a rest-to-rest move under a maximum joint speed
  with the cubic profile :class:`JointSpline` follows;
- :func:`order_by_travel`: an order of the poses that keeps the total move time short
  (nearest neighbour, then 2-opt);
- :func:`verification_split`: which poses of a plan are held out to verify the fit;
- :class:`JointSpline`: joint positions over time along waypoints, interpolated as
  ros2_control's joint_trajectory_controller does (linear with positions only, cubic
  Hermite with velocities).

Joint coordinates here are SI (rad, m), as on the ROS interfaces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.errors import PoeCalibrationError
from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
# A cubic rest-to-rest move over T covering d peaks at 1.5 d / T (at half time).
CUBIC_PEAK = 1.5


def joint_bounds(model: Model) -> tuple[Array, Array]:
    """Lower and upper joint limits in SI (±inf where the model gives none)."""
    si = model.joint_si_scale
    lo = np.array([j.limits[0] if j.limits else -np.inf for j in model.joints]) * si
    hi = np.array([j.limits[1] if j.limits else np.inf for j in model.joints]) * si
    return lo, hi


def outside_limits(model: Model, theta: ArrayLike, tol: float = 1e-9) -> list[str]:
    """Names of the joints of ``theta`` (SI) outside the model's limits (by more than
    ``tol``)."""
    q = np.asarray(theta, dtype=float)
    lo, hi = joint_bounds(model)
    bad = (q < lo - tol) | (q > hi + tol) | ~np.isfinite(q)
    return [name for name, b in zip(model.joint_names, bad, strict=True) if b]


def move_time(start: ArrayLike, goal: ArrayLike, max_speed: float,
              least: float = 0.0) -> float:
    """Seconds of a rest-to-rest cubic move from ``start`` to ``goal`` (SI) whose
    fastest joint peaks at ``max_speed`` (rad/s or m/s); at least ``least``."""
    if not max_speed > 0:
        raise PoeCalibrationError(f"max_speed must be positive, got {max_speed!r}")
    span = float(np.max(np.abs(np.asarray(goal, float) - np.asarray(start, float)),
                        initial=0.0))
    return max(CUBIC_PEAK * span / max_speed, least)


def _travel(theta: Array, start: Array | None) -> tuple[Array, Array]:
    """Chebyshev distances between the poses (m, m) and from ``start`` (m,)."""
    between = np.max(np.abs(theta[:, None, :] - theta[None, :, :]), axis=2)
    first = (np.zeros(len(theta)) if start is None
             else np.max(np.abs(theta - start[None, :]), axis=1))
    return between, first


def path_travel(theta: ArrayLike, order: Sequence[int], start: ArrayLike | None = None) -> float:
    """Sum of the largest joint excursion of each move along ``order`` (from ``start``
    if given): proportional to the total move time at a fixed maximum speed."""
    q = np.asarray(theta, dtype=float)[list(order)]
    total = float(np.sum(np.max(np.abs(np.diff(q, axis=0)), axis=1))) if len(q) > 1 else 0.0
    if start is not None and len(q):
        total += float(np.max(np.abs(q[0] - np.asarray(start, dtype=float))))
    return total


def order_by_travel(theta: ArrayLike, start: ArrayLike | None = None) -> list[int]:
    """An order of the rows of ``theta`` (m, n; SI) that keeps the travel short.

    The move time of a speed-limited move is set by its largest joint excursion, so the
    distance is the Chebyshev one. Nearest neighbour from ``start`` (or from the first
    row), and the given order, each improved by 2-opt reversals of the open path until
    none shortens it; the shorter of the two (never longer than the given order)."""
    q = np.asarray(theta, dtype=float)
    m = len(q)
    if m < 2:
        return list(range(m))
    between, first = _travel(q, None if start is None else np.asarray(start, dtype=float))
    order = [int(np.argmin(first)) if start is not None else 0]
    left = set(range(m)) - set(order)
    while left:
        here = order[-1]
        nxt = min(left, key=lambda j: (between[here, j], j))
        order.append(nxt)
        left.remove(nxt)
    lead = first if start is not None else None
    paths = [_two_opt(p, between, lead) for p in (order, list(range(m)))]
    origin = None if start is None else np.asarray(start, dtype=float)
    return min(paths, key=lambda p: path_travel(q, p, origin))


def _two_opt(order: list[int], d: Array, first: Array | None) -> list[int]:
    """Reverse segments of the open path while that shortens it."""
    path = list(order)
    improved = True
    while improved:
        improved = False
        for i in range(len(path) - 1):
            for k in range(i + 1, len(path)):
                # edges (prev -> path[i]) and (path[k] -> next) become
                # (prev -> path[k]) and (path[i] -> next)
                before = after = 0.0
                if i > 0:
                    before += d[path[i - 1], path[i]]
                    after += d[path[i - 1], path[k]]
                elif first is not None:  # without a start nothing leads to the first
                    before += first[path[i]]
                    after += first[path[k]]
                if k + 1 < len(path):
                    before += d[path[k], path[k + 1]]
                    after += d[path[i], path[k + 1]]
                if after < before - 1e-12:
                    path[i:k + 1] = reversed(path[i:k + 1])
                    improved = True
    return path


def verification_split(count: int, hold_out: int) -> tuple[list[int], list[int]]:
    """(calibration, verification) indices of ``count`` planned poses with ``hold_out``
    of them, spread evenly over the file, kept for verification.

    Raises:
        PoeCalibrationError: ``hold_out`` negative or leaving no pose to calibrate on.
    """
    if hold_out < 0 or (hold_out and hold_out >= count):
        raise PoeCalibrationError(f"cannot hold {hold_out} of {count} poses out for "
                                  "verification: at least one must remain to calibrate on")
    if not hold_out:
        return list(range(count)), []
    # the middle of each of hold_out equal stretches of the file
    picks = sorted({int((k + 0.5) * count / hold_out) for k in range(hold_out)})
    chosen = set(picks)
    return [i for i in range(count) if i not in chosen], picks


@dataclass(frozen=True)
class JointSpline:
    """Joint positions over time through waypoints, as joint_trajectory_controller
    samples them: from ``start`` at rest at time 0 through ``positions[k]`` at
    ``times[k]`` (s, increasing, > 0), linear between points when ``velocities`` is None,
    cubic Hermite with those velocities (and rest at the start) otherwise; held at the
    last point after the end."""

    start: Array
    times: Array
    positions: Array
    velocities: Array | None = None

    @staticmethod
    def make(start: ArrayLike, times: ArrayLike, positions: ArrayLike,
             velocities: ArrayLike | None = None) -> JointSpline:
        """Checked construction (raises PoeCalibrationError on a bad trajectory)."""
        q0 = np.asarray(start, dtype=float)
        t = np.asarray(times, dtype=float)
        p = np.asarray(positions, dtype=float).reshape(len(t), -1)
        if not len(t) or p.shape[1] != q0.size:
            raise PoeCalibrationError("a trajectory needs points with one position per joint")
        if not np.all(np.isfinite(t)) or t[0] <= 0 or np.any(np.diff(t) <= 0):
            raise PoeCalibrationError("trajectory point times must increase from above 0")
        if not np.all(np.isfinite(p)):
            raise PoeCalibrationError("trajectory positions must be finite")
        v = None
        if velocities is not None:
            v = np.asarray(velocities, dtype=float).reshape(p.shape)
            if not np.all(np.isfinite(v)):
                raise PoeCalibrationError("trajectory velocities must be finite")
        return JointSpline(q0, t, p, v)

    @property
    def duration(self) -> float:
        """Time of the last point (s)."""
        return float(self.times[-1])

    @property
    def end(self) -> Array:
        """The last point's positions."""
        return self.positions[-1]

    def at(self, t: float) -> tuple[Array, Array]:
        """Positions and velocities at ``t`` s after the start."""
        if t <= 0:
            return self.start.copy(), np.zeros_like(self.start)
        if t >= self.duration:
            return self.end.copy(), np.zeros_like(self.start)
        k = int(np.searchsorted(self.times, t, side="right"))
        t0 = 0.0 if k == 0 else float(self.times[k - 1])
        q0 = self.start if k == 0 else self.positions[k - 1]
        q1, h = self.positions[k], float(self.times[k]) - t0
        s = (t - t0) / h
        if self.velocities is None:
            return q0 + s * (q1 - q0), (q1 - q0) / h
        v0 = np.zeros_like(q0) if k == 0 else self.velocities[k - 1]
        v1 = self.velocities[k]
        h00, h10, h01, h11 = (2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s,
                              -2 * s**3 + 3 * s**2, s**3 - s**2)
        d00, d10, d01, d11 = (6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s,
                              3 * s**2 - 2 * s)
        q = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
        v = (d00 * q0 + d10 * h * v0 + d01 * q1 + d11 * h * v1) / h
        return q, v
