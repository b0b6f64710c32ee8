"""The calibration sample set: joint coordinates and measured tool poses.

Data crosses layers as this small record, never as ROS messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import SampleError


@dataclass(frozen=True)
class Samples:
    """m samples of an n-joint robot.

    Attributes:
        joint_names: the n joint names, in model order.
        theta: (m, n) joint coordinates as the controller reports them (rad for
            revolute and helical joints, model length unit for prismatic ones;
            motor-side when the model has reduction ratios, eq. (33)).
        poses: (m, 4, 4) measured tool poses g_meas in the measurement frame,
            translations in the model's length unit.
        stamps: (m,) optional capture times in seconds (NaN when unknown).
        markers: (m,) for position-only samples (a laser tracker's targets), the index
            of the target seen; then only the translation of ``poses`` is measured.
        covariance: (m, d, d) optional per-sample covariance of the measurement noise
            in the noise frame (``core.measurement.noise``): d = 6 for poses, [x, y, z, rx, ry, rz]
            (model length unit², rad²), d = 3 for target positions.
    """

    joint_names: tuple[str, ...]
    theta: NDArray[np.float64]
    poses: NDArray[np.float64]
    # None (no stamps) is accepted and __post_init__ replaces it by NaN: the attribute
    # is always an array, as typed
    stamps: NDArray[np.float64] = field(default=None)  # type: ignore[arg-type]
    markers: NDArray[np.int_] | None = None
    covariance: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        theta = np.asarray(self.theta, dtype=float)
        poses = np.asarray(self.poses, dtype=float)
        if theta.ndim != 2 or theta.shape[1] != len(self.joint_names):
            raise SampleError(
                f"theta must be (m, {len(self.joint_names)}), got {theta.shape}")
        if poses.shape != (theta.shape[0], 4, 4):
            raise SampleError(f"poses must be ({theta.shape[0]}, 4, 4), got {poses.shape}")
        stamps = (np.full(theta.shape[0], np.nan) if self.stamps is None
                  else np.asarray(self.stamps, dtype=float))
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "stamps", stamps)
        if self.markers is not None:
            markers = np.asarray(self.markers, dtype=int)
            if markers.shape != (theta.shape[0],):
                raise SampleError(f"markers must be ({theta.shape[0]},), got {markers.shape}")
            object.__setattr__(self, "markers", markers)
        if self.covariance is not None:
            d = 3 if self.markers is not None else 6
            cov = np.asarray(self.covariance, dtype=float)
            if cov.shape != (theta.shape[0], d, d):
                raise SampleError(f"covariance must be ({theta.shape[0]}, {d}, {d}), got "
                                  f"{cov.shape}")
            object.__setattr__(self, "covariance", cov)

    @property
    def position_only(self) -> bool:
        """True when the samples are target positions, not tool poses."""
        return self.markers is not None

    @property
    def target_index(self) -> NDArray[np.int_]:
        """(m,) the target each position-only sample saw (``markers``, never None);
        a :class:`SampleError` for tool poses, which have none."""
        if self.markers is None:
            raise SampleError("these samples are tool poses: they have no target index")
        return self.markers

    @property
    def positions(self) -> NDArray[np.float64]:
        """(m, 3) measured positions (tool origin or target)."""
        return self.poses[:, :3, 3]

    @staticmethod
    def of_points(joint_names: tuple[str, ...], theta: NDArray[np.float64],
                  points: NDArray[np.float64], markers: NDArray[np.int_],
                  stamps: NDArray[np.float64] | None = None,
                  covariance: NDArray[np.float64] | None = None) -> Samples:
        """Position-only samples: target ``markers`` seen at ``points`` (m, 3)."""
        poses = np.broadcast_to(np.eye(4), (len(points), 4, 4)).copy()
        poses[:, :3, 3] = points
        stamps = np.full(len(points), np.nan) if stamps is None else stamps
        return Samples(joint_names, theta, poses, stamps, markers, covariance)

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def subset(self, index: NDArray[np.int_] | NDArray[np.bool_] | slice) -> Samples:
        """The samples at ``index`` (an index array, boolean mask or slice)."""
        return Samples(self.joint_names, self.theta[index], self.poses[index],
                       self.stamps[index],
                       None if self.markers is None else self.markers[index],
                       None if self.covariance is None else self.covariance[index])

    @staticmethod
    def concatenate(parts: list[Samples]) -> Samples:
        """All samples of ``parts`` in order; the joint names must agree."""
        names = parts[0].joint_names
        for part in parts[1:]:
            if part.joint_names != names:
                raise SampleError(f"joint names differ: {names} vs {part.joint_names}")
        kinds = {p.position_only for p in parts}
        if len(kinds) > 1:
            raise SampleError("cannot mix position-only and full-pose samples")
        markers = (np.concatenate([p.target_index for p in parts])
                   if kinds == {True} else None)
        with_cov = {p.covariance is not None for p in parts}
        if len(with_cov) > 1:
            raise SampleError("cannot mix samples with and without covariances")
        covs = [p.covariance for p in parts if p.covariance is not None]
        cov = np.concatenate(covs) if with_cov == {True} else None
        return Samples(names, np.concatenate([p.theta for p in parts]),
                       np.concatenate([p.poses for p in parts]),
                       np.concatenate([p.stamps for p in parts]), markers, cov)
