"""Error metrics of section III.E: the paper's four tool points, and residual RMS.

The error of a model at a pose is the largest distance, over the tool-frame points
(0, 0, 0), (100, 0, 0), (0, 100, 0), (0, 0, 100) mm, between where two models (or a
model and a measurement) put them. The 100 mm arm is expressed in the model's unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.residuals import ResidualStats
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
POINT_ARM_M = 0.1  # the paper's 100 mm


def tool_points(arm: float) -> Array:
    """The four points (4, 3) in the tool frame."""
    return np.vstack([np.zeros(3), arm * np.eye(3)])


def four_point_error(poses_a: Array, poses_b: Array, arm: float) -> Array:
    """Per pose (m,) the largest distance of the four tool points between a and b.

    The point ``arm`` along tool axis j sits at t + arm R[:, j]: its displacement is
    the origin's plus ``arm`` times the difference of the rotations' column j."""
    origin = poses_a[:, :3, 3] - poses_b[:, :3, 3]
    axes = arm * (poses_a[:, :3, :3] - poses_b[:, :3, :3]) + origin[:, :, None]
    squared = np.maximum(np.einsum("mi,mi->m", origin, origin),
                         np.einsum("mij,mij->mj", axes, axes).max(axis=1))
    return np.sqrt(squared)


def arm_of(model: Model) -> float:
    """100 mm in the model's length unit."""
    return POINT_ARM_M / model.metres_per_unit


def model_error(model: Model, truth: Model, theta: Array) -> Array:
    """Four-point error (m,) of ``model`` against ``truth`` at joints ``theta``."""
    return four_point_error(Chain.from_model(model).forward(theta),
                            Chain.from_model(truth).forward(theta), arm_of(model))


@dataclass(frozen=True)
class TargetErrors:
    """Errors of the predicted against the measured positions of one target."""

    samples: int
    max_error: float
    mean_error: float
    rms_error: float

    @staticmethod
    def of(err: Array) -> TargetErrors:
        return TargetErrors(int(err.size), float(err.max()), float(err.mean()),
                            float(np.sqrt(np.mean(err ** 2))))


@dataclass(frozen=True)
class Evaluation:
    """A model on held-out measured samples (model units, rad).

    ``max_error``/``mean_error``: the four-point error of full poses, the distance of
    measured and predicted target for target positions; ``targets``: per target."""

    samples: int
    max_error: float
    mean_error: float
    rms_position: float
    rms_orientation: float
    targets: dict[str, TargetErrors] = field(default_factory=dict)
    max_position: float = float("nan")  # largest position residual (model units)
    max_orientation: float = float("nan")  # largest orientation residual (rad)

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {k: v for k, v in self.__dict__.items() if k != "targets"}
        if self.targets:
            out["targets"] = {name: dict(t.__dict__) for name, t in self.targets.items()}
        return out


def sample_errors(model: Model, samples: Samples) -> tuple[Array, Array]:
    """Per sample: the position error |p_meas - p| (model units) and the angle of the
    rotation between measured and predicted orientation (rad, ``se3.rotation_angle``)."""
    g = Chain.from_model(model).forward(samples.theta)
    dp = np.linalg.norm(samples.poses[:, :3, 3] - g[:, :3, 3], axis=1)
    rel = np.swapaxes(g[:, :3, :3], 1, 2) @ samples.poses[:, :3, :3]
    return dp, se3.rotation_angle(rel)


def evaluate(model: Model, samples: Samples) -> Evaluation:
    """Errors of ``model`` on measured ``samples``. For target positions the error of
    a sample is the distance between the measured and the predicted target, also given
    per target (check targets included)."""
    chain = Chain.from_model(model)
    if samples.position_only:
        x, _ = chain.points(samples.theta, samples.target_index)
        err = np.linalg.norm(samples.positions - x, axis=1)
        per = {t.name: TargetErrors.of(err[samples.markers == i])
               for i, t in enumerate(model.targets) if np.any(samples.markers == i)}
        return Evaluation(len(samples), float(err.max()), float(err.mean()),
                          float(np.sqrt(np.mean(err**2))), float("nan"), per,
                          max_position=float(err.max()))
    g = chain.forward(samples.theta)
    err = four_point_error(g, samples.poses, arm_of(model))
    stats = ResidualStats.of(samples.poses, g)
    return Evaluation(len(samples), float(err.max()), float(err.mean()), stats.rms_position,
                      stats.rms_orientation, max_position=stats.max_position,
                      max_orientation=stats.max_orientation)
