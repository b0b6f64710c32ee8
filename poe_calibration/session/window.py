"""The common window of the two streams: coverage, stillness and the averaged sample.

Pure functions of the buffered data and the :class:`SessionConfig`, used by
:class:`~poe_calibration.session.collector.SampleCollector` (whose docstring states the
matching and capture rule); the collector keeps the state (buffers, arming, counters).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.spatial.se3 import (
    quaternion_angle,
    quaternion_mean,
    rotation_from_quaternion,
)
from poe_calibration.session.config import SessionConfig
from poe_calibration.session.stillness import (
    joint_reason,
    joint_spreads,
    orientation_spread,
    position_spread,
    tracker_reason,
)
from poe_calibration.session.stream import StreamBuffer


@dataclass(frozen=True)
class CapturedSample:
    """One averaged calibration sample.

    Attributes:
        theta: (n,) mean joint coordinates in model order (rad; prismatic joints in the
            model length unit).
        pose: (4, 4) mean measured tool pose, translation in the model length unit (for a
            target point: identity rotation, the mean point as translation).
        stamp: capture time on the joint clock (s): midpoint of the averaged data.
        joint_spread: largest joint spread over the window (SI: rad or m).
        pose_spread: (position spread in m, orientation spread in rad) over the window.
        n_joint_states: joint-state messages averaged.
        n_poses: pose (or point) messages averaged.
        marker: index of the target seen (target points only; None for poses).
    """

    theta: NDArray[np.float64]
    pose: NDArray[np.float64]
    stamp: float
    joint_spread: float
    pose_spread: tuple[float, float]
    n_joint_states: int = 0
    n_poses: int = 0
    marker: int | None = None


@dataclass
class WindowStats:
    """Stillness of one stream over the common window."""

    stamps: NDArray[np.float64]
    values: NDArray[np.float64]
    spreads: tuple[float, ...]
    moving: bool


@dataclass
class LastCapture:
    theta_si: NDArray[np.float64]
    position_si: NDArray[np.float64]
    quat: NDArray[np.float64] | None
    marker: int | None = None


def coverage(cfg: SessionConfig, stamps: NDArray[np.float64], t_end: float) -> str:
    """Why ``stamps`` do not cover the window ending at ``t_end`` ('' if they do)."""
    half = 0.5 * cfg.max_time_offset
    if len(stamps) < 2:
        return f"{len(stamps)} message(s) in the window"
    if stamps[0] > t_end - cfg.window + half:
        return f"data start {t_end - stamps[0]:.3g} s before the window end"
    if stamps[-1] < t_end - half:
        return f"data end {t_end - stamps[-1]:.3g} s before the window end"
    gap = float(np.max(np.diff(stamps)))
    if gap > cfg.max_gap:
        return f"a {gap:.3g} s gap (max_gap {cfg.max_gap} s)"
    return ""


def joint_stats(cfg: SessionConfig, joints: StreamBuffer, t_end: float) -> WindowStats:
    """Joint-state window stats (the largest joint spread)."""
    stamps, values = joints.window(t_end - cfg.window, t_end)
    spread = float(joint_spreads(values).max()) if len(stamps) else 0.0
    return WindowStats(stamps, values, (spread,), spread > cfg.joint_still_tol)


def pose_stats(cfg: SessionConfig, poses: StreamBuffer, t_end: float, offset: float,
               points: bool, lazy: bool = False) -> WindowStats:
    """Pose window stats; ``lazy``: orientation not computed (nan) if position moved."""
    stamps, values = poses.window(t_end - cfg.window - offset, t_end - offset)
    if offset:
        stamps = stamps + offset
    position = orientation = 0.0
    if len(stamps):
        position = position_spread(values[:, :3])
        if lazy and position > cfg.pose_still_tol_position:
            return WindowStats(stamps, values, (position, math.nan), True)
        if points:  # (position spread, 1 if the window holds another target)
            other = float(np.any(values[:, 3] != values[-1, 3]))
            return WindowStats(stamps, values, (position, other),
                               position > cfg.pose_still_tol_position or bool(other))
        orientation = orientation_spread(values[:, 3:])
    moving = (position > cfg.pose_still_tol_position
              or orientation > cfg.pose_still_tol_orientation)
    return WindowStats(stamps, values, (position, orientation), moving)


def uncovered(cfg: SessionConfig, tracker_name: str, joints: WindowStats,
              poses: WindowStats, t_end: float) -> str:
    """Why the two windows are not covered ('' when both are)."""
    for name, stats in (("joint-state", joints), (tracker_name, poses)):
        why_not = coverage(cfg, stats.stamps, t_end)
        if why_not:
            return (f"{name} stream does not cover the last {cfg.window} s: "
                    f"{why_not}")
    return ""


def moved_since(cfg: SessionConfig, joint_names: Sequence[str], points: bool,
                joint_buffer: StreamBuffer, pose_buffer: StreamBuffer, offset: float,
                t_end: float) -> str:
    """Why the streams are not still from the window's start through each one's newest
    message ('' when they are): a sample must be of the pose reported now."""
    start = t_end - cfg.window
    _, joint_values = joint_buffer.window(start, joint_buffer.last_stamp)
    reason = joint_reason(cfg, joint_names, joint_values)
    if not reason:
        _, values = pose_buffer.window(start - offset, pose_buffer.last_stamp)
        several = points and bool(np.any(values[:, 3] != values[-1, 3]))
        orientation = 0.0 if points else orientation_spread(values[:, 3:])
        reason = tracker_reason(cfg, position_spread(values[:, :3]), orientation,
                                several_targets=several)
    return f"{reason} (moved after the common window)" if reason else ""


def not_still_reason(cfg: SessionConfig, joint_names: Sequence[str], points: bool,
                     joints: WindowStats, poses: WindowStats) -> str:
    """Why the two windows are not still ('' when they are)."""
    if joints.moving:
        return joint_reason(cfg, joint_names, joints.values)
    position, other = poses.spreads
    if points:
        return tracker_reason(cfg, position, several_targets=bool(other))
    return tracker_reason(cfg, position, other)


def differs_from_last(cfg: SessionConfig, last: LastCapture | None, points: bool,
                      joints: WindowStats, poses: WindowStats) -> bool:
    """Whether the still data is somewhere else than the last sample (motion unseen)."""
    if last is None:
        return True
    moved = bool(np.max(np.abs(joints.values[-1] - last.theta_si)) > cfg.joint_still_tol
                 or np.max(np.abs(poses.values[-1, :3] - last.position_si))
                 > cfg.pose_still_tol_position)
    if points or last.quat is None:
        return moved or int(poses.values[-1, 3]) != last.marker
    angle = float(quaternion_angle(poses.values[-1, 3:], last.quat))
    return moved or angle > cfg.pose_still_tol_orientation


def average(cfg: SessionConfig, joint_scale: NDArray[np.float64], points: bool,
            joints: WindowStats, poses: WindowStats) -> tuple[CapturedSample, LastCapture]:
    """Both windows averaged into a sample, and what the collector remembers of it."""
    theta_si = joints.values.mean(axis=0)
    position_si = poses.values[:, :3].mean(axis=0)
    pose = np.eye(4)
    marker: int | None = None
    quat: NDArray[np.float64] | None = None
    if points:
        marker = int(poses.values[-1, 3])  # a still window holds one target
    else:
        quat = quaternion_mean(poses.values[:, 3:])
        pose[:3, :3] = rotation_from_quaternion(quat, normalise=False)
    pose[:3, 3] = position_si / cfg.length_scale
    start = max(joints.stamps[0], poses.stamps[0])
    end = min(joints.stamps[-1], poses.stamps[-1])
    sample = CapturedSample(theta=theta_si / joint_scale, pose=pose,
                            stamp=0.5 * (start + end), joint_spread=joints.spreads[0],
                            pose_spread=(poses.spreads[0], poses.spreads[1]),
                            n_joint_states=len(joints.stamps), n_poses=len(poses.stamps),
                            marker=marker)
    return sample, LastCapture(theta_si, position_si, quat, marker)
