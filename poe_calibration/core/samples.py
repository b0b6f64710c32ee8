"""The calibration sample set: joint coordinates and measured tool poses.

Data crosses layers as this small record, never as ROS messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from poe_calibration.errors import SampleError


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
    """

    joint_names: tuple[str, ...]
    theta: NDArray[np.float64]
    poses: NDArray[np.float64]
    stamps: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]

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

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def subset(self, index: NDArray[np.int_] | slice) -> Samples:
        """The samples at ``index`` (an index array, boolean mask or slice)."""
        return Samples(self.joint_names, self.theta[index], self.poses[index],
                       self.stamps[index])

    @staticmethod
    def concatenate(parts: list[Samples]) -> Samples:
        """All samples of ``parts`` in order; the joint names must agree."""
        names = parts[0].joint_names
        for part in parts[1:]:
            if part.joint_names != names:
                raise SampleError(f"joint names differ: {names} vs {part.joint_names}")
        return Samples(names, np.concatenate([p.theta for p in parts]),
                       np.concatenate([p.poses for p in parts]),
                       np.concatenate([p.stamps for p in parts]))
