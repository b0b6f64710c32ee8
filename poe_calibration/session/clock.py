"""Estimating a constant clock offset between the joint and the pose streams."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.errors import InsufficientDataError, SampleError

_CLIP = 0.02  # activity saturates at this fraction of the 95th-percentile speed


def estimate_time_offset(joint_stamps: ArrayLike, joint_positions: ArrayLike,
                         pose_stamps: ArrayLike, pose_positions: ArrayLike, *,
                         max_offset: float = 0.5, resolution: float = 0.002,
                         smoothing: float = 0.02) -> float:
    """The offset (s) to add to pose stamps so that they agree with the joint clock.

    Motion starts and stops at the same true instants on both streams. Each stream's
    activity is its smoothed speed (joint-space norm, tool speed), clipped at a small
    fraction of its typical moving speed so that it is a soft moving/still indicator
    (robust to the pose-dependent ratio of tool to joint speed), then normalised. The
    offset maximises the cross-correlation of the two activities (parabolic sub-grid
    peak), and a second pass on the aligned streams refines it. It needs recordings with
    several starts and stops (e.g. move/dwell sequences); on the synthetic tests it is
    within 0.5 ms.

    Args:
        joint_stamps: (m,) increasing joint-state stamps (s).
        joint_positions: (m, n) joint coordinates.
        pose_stamps: (k,) increasing pose stamps (s), on the other clock.
        pose_positions: (k, 3) tool positions (any length unit).
        max_offset: the largest |offset| searched (s).
        resolution: grid step (s) of the resampled activity signals.
        smoothing: moving-average width (s) applied before differentiating.

    Raises:
        SampleError: malformed arrays. InsufficientDataError: too little overlap or no
        motion on a stream.
    """
    t_j, x_j = _checked(joint_stamps, joint_positions, "joint")
    t_p, x_p = _checked(pose_stamps, pose_positions, "pose")
    coarse = _correlation_peak(t_j, x_j, t_p, x_p, max_offset, resolution, smoothing)
    refine = max(10 * resolution, 2 * smoothing)
    return coarse + _correlation_peak(t_j, x_j, t_p + coarse, x_p, refine, resolution,
                                      smoothing)


def _correlation_peak(t_j: NDArray[np.float64], x_j: NDArray[np.float64],
                      t_p: NDArray[np.float64], x_p: NDArray[np.float64], max_offset: float,
                      resolution: float, smoothing: float) -> float:
    """The lag (s) in [-max_offset, max_offset] maximising the activity correlation."""
    from scipy.signal import correlate  # scipy.signal is slow to import: only here

    start = max(t_j[0], t_p[0])
    end = min(t_j[-1], t_p[-1])
    if end - start < 4 * max_offset:
        raise InsufficientDataError(f"streams overlap for {max(end - start, 0):.3g} s; need at "
                                    f"least 4 * max_offset = {4 * max_offset:g} s",
                                    source="estimate_time_offset")
    grid = np.arange(start, end, resolution)
    width = max(1, round(smoothing / resolution))
    a_j = _activity(grid, t_j, x_j, width, resolution, "joint")
    a_p = _activity(grid, t_p, x_p, width, resolution, "pose")
    corr = correlate(a_j, a_p, mode="full", method="fft")
    lags = np.arange(-(len(a_p) - 1), len(a_j))
    inside = np.abs(lags) <= round(max_offset / resolution)
    corr, lags = corr[inside], lags[inside]
    peak = int(np.argmax(corr))
    return float((lags[peak] + _parabola_vertex(corr, peak)) * resolution)


def _checked(stamps: ArrayLike, positions: ArrayLike,
             name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = np.asarray(stamps, dtype=float)
    x = np.asarray(positions, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if t.ndim != 1 or x.shape[0] != t.shape[0] or t.shape[0] < 4:
        raise SampleError(f"{name} stamps {t.shape} and positions {x.shape} must be (m,) and "
                          "(m, d) with m >= 4", source="estimate_time_offset")
    if not (np.isfinite(t).all() and np.isfinite(x).all()) or np.any(np.diff(t) < 0):
        raise SampleError(f"{name} stamps must be finite and non-decreasing, positions "
                          "finite", source="estimate_time_offset")
    return t, x


def _activity(grid: NDArray[np.float64], t: NDArray[np.float64], x: NDArray[np.float64],
              width: int, step: float, name: str) -> NDArray[np.float64]:
    """Normalised (zero mean, unit variance) smoothed speed on ``grid``."""
    from scipy.ndimage import uniform_filter1d

    resampled = np.column_stack([np.interp(grid, t, column) for column in x.T])
    smooth = uniform_filter1d(resampled, width, axis=0, mode="nearest")  # no edge spikes
    speed = np.linalg.norm(np.gradient(smooth, step, axis=0), axis=1)
    # Clip: a soft moving/still indicator. Joint and tool speeds differ by a pose-dependent
    # gain (the Jacobian), which skews raw speed profiles; their starts and stops agree.
    speed = np.minimum(speed, _CLIP * np.percentile(speed, 95))
    speed -= speed.mean()
    scale = speed.std()
    if not scale > 0:
        raise InsufficientDataError(f"no motion on the {name} stream",
                                    source="estimate_time_offset")
    return speed / scale


def _parabola_vertex(values: NDArray[np.float64], peak: int) -> float:
    """Sub-sample position of the maximum, from the parabola through three points."""
    if peak == 0 or peak == len(values) - 1:
        return 0.0
    left, mid, right = values[peak - 1], values[peak], values[peak + 1]
    denom = left - 2 * mid + right
    return float(0.5 * (left - right) / denom) if denom < 0 else 0.0
