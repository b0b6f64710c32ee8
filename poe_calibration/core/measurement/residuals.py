"""Residual statistics of a model against samples: position and orientation RMS and
maxima, in the model's units (orientation NaN for target positions)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ResidualStats:
    """Position and orientation residuals of a model against samples (model units)."""

    rms_position: float
    rms_orientation: float
    max_position: float
    max_orientation: float

    @staticmethod
    def of(measured: Array, model_poses: Array) -> ResidualStats:
        d = measured[:, :3, 3] - model_poses[:, :3, 3]
        rot = np.swapaxes(model_poses[:, :3, :3], 1, 2) @ measured[:, :3, :3]
        return ResidualStats.of_squares(se3.dot(d, d), se3.rotation_angle(rot) ** 2)

    @staticmethod
    def of_squares(position: Array, orientation: Array | None) -> ResidualStats:
        """From squared position and orientation errors per sample (m,); orientation
        NaN when None (target positions)."""
        a2 = np.full(1, np.nan) if orientation is None else orientation
        return ResidualStats(math.sqrt(position.mean()), math.sqrt(a2.mean()),
                             math.sqrt(position.max()), math.sqrt(a2.max()))


def residual_stats(chain: Chain, samples: Samples) -> ResidualStats:
    """Residuals of a chain on samples; orientation is NaN for target positions."""
    if not samples.position_only:
        return ResidualStats.of(samples.poses, chain.forward(samples.theta))
    x = chain.points(samples.theta, samples.target_index)[0]
    d = samples.positions - x
    return ResidualStats.of_squares(se3.dot(d, d), None)


