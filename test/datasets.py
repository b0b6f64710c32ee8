"""Real measured calibration data, read in place from ../shared/datasets (the tests'
and benchmarks' one loader; credit and licences: the datasets' README).

- two_axis_positioner (ROS-Industrial industrial_calibration, Apache-2.0): a 2-joint
  positioner carrying a target seen by a fixed camera. Measurement frame: the camera;
  tool: the target. Nominal: the example's standard-DH rows and initial guesses.
- franka_fr3_wrist_camera (PhilNad/robot-arm-kinematic-calibration, MIT): a Franka FR3
  with a wrist camera looking at a fixed board. Measurement frame: the board; tool: the
  camera. Nominal: the published modified-DH table, flange 0.107 m, camera-mount guess.

A fixed split holds every fourth sample out (index % 4 == 3); the nominal is moved onto
frames estimated on the training samples (closed form, then polished with camera-level
weights, 1 mm and 0.005 rad).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from poe_calibration.core.measurement.frames import apply_frames, estimate_frames
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.dh import model_from_dh
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("POE_DATASETS", ROOT.parent / "shared" / "datasets"))
SIGMA_POSITION = 1e-3  # m: a camera's board/target pose, millimetre level
SIGMA_ORIENTATION = 5e-3  # rad (~0.3°)
PI = np.pi


def need(name: str) -> None:
    """Skip the calling test, saying why, where the data set is absent (a fresh clone)."""
    import pytest

    if not (DATASETS / name).is_dir():
        pytest.skip(f"real data set {DATASETS / name} is absent (set POE_DATASETS to the "
                    "folder holding two_axis_positioner/ and franka_fr3_wrist_camera/)")


@dataclass(frozen=True)
class Problem:
    name: str
    model: Model  # nominal, in the robot's base frame (metres)
    samples: Samples  # in the measurement frame
    check: dict[str, float]  # sanity checks of the nominal model, if any


@dataclass(frozen=True)
class Errors:
    """Pose errors over a sample set: position (mm) and orientation (deg) mean, max and
    RMS, and the RMS position of the measurement frame's origin seen from the tool."""

    mean_position: float
    max_position: float
    mean_orientation: float
    max_orientation: float
    rms_position: float = float("nan")
    rms_orientation: float = float("nan")
    rms_seen_from_tool: float = float("nan")

    @staticmethod
    def of(model: Model, samples: Samples) -> Errors:
        g = Chain.from_model(model).forward(samples.theta)
        mm = model.metres_per_unit * 1e3
        dp = np.linalg.norm(samples.poses[:, :3, 3] - g[:, :3, 3], axis=1) * mm
        rel = np.einsum("mji,mjk->mik", g[:, :3, :3], samples.poses[:, :3, :3])
        ang = np.degrees(Rotation.from_matrix(rel).magnitude())
        seen = np.linalg.norm(se3.inverse(g)[:, :3, 3] - se3.inverse(samples.poses)[:, :3, 3],
                              axis=1) * mm
        return Errors(float(dp.mean()), float(dp.max()), float(ang.mean()), float(ang.max()),
                      _rms(dp), _rms(ang), _rms(seen))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def positioner(root: Path = DATASETS) -> Problem:
    """two_axis_positioner: DH rows (d, θ, r, α) = (0, 0, 0, −π/2), (−0.475, −π/2, 0, 0),
    base offset (2.2, 0, 1.6) m rotated +π/2 about x in the world; the camera's guess at
    world (2.2, 0.7, 1.075), identity; the target guess from pose_initial_guesses.yaml."""
    folder = root / "two_axis_positioner"
    raw = yaml.safe_load((folder / "measurements.yaml").read_text())
    guesses = yaml.safe_load((folder / "pose_initial_guesses.yaml").read_text())
    keys = sorted(raw)  # capture stamps: a fixed, reproducible order
    theta = np.array([raw[k]["target_joints"] for k in keys], dtype=float)
    pos = np.array([[raw[k]["pose"][c] for c in "xyz"] for k in keys], dtype=float)
    quat = np.array([[raw[k]["pose"][c] for c in ("qx", "qy", "qz", "qw")] for k in keys])
    poses = se3.from_pose(pos, quat / np.linalg.norm(quat, axis=1, keepdims=True))

    def guess(name: str) -> Array:
        g = guesses[name]
        return se3.from_pose([g["x"], g["y"], g["z"]], [g["qx"], g["qy"], g["qz"], g["qw"]])

    base = np.eye(4)
    base[:3, :3] = Rotation.from_euler("x", PI / 2).as_matrix()
    base[:3, 3] = [2.2, 0.0, 1.6]
    camera = guess("camera_mount_to_camera_guess")  # world → camera
    model = model_from_dh([(0.0, 0.0, 0.0, -PI / 2), (-0.475, -PI / 2, 0.0, 0.0)], "dh",
                          base=se3.inverse(camera) @ base,
                          tool=guess("target_mount_to_target_guess"),
                          limits=[(-PI, PI), (-2 * PI, 2 * PI)],
                          name="two_axis_positioner_nominal",
                          source="industrial_calibration example DH")
    return Problem("two_axis_positioner", model,
                   Samples(model.joint_names, theta, poses), {})


def franka(root: Path = DATASETS) -> Problem:
    """franka_fr3_wrist_camera: the published FR3 MDH table, flange 0.107 m along z7,
    camera mount guess (94.5, −9, 40.55) mm rotated 90° about z of the flange. The
    controller's own flange poses (tcp_poses) check the table."""
    with np.load(root / "franka_fr3_wrist_camera" / "calib_data.npz") as z:
        theta, cams, tcp = z["joint_positions"], z["camera_poses"], z["tcp_poses"]
    a = (0, 0, 0, 0.0825, -0.0825, 0, 0.088)
    d = (0.333, 0, 0.316, 0, 0.384, 0, 0)
    alpha = (0, -PI / 2, PI / 2, PI / 2, -PI / 2, PI / 2, PI / 2)
    flange = np.eye(4)
    flange[2, 3] = 0.107
    mount = np.eye(4)
    mount[:3, :3] = Rotation.from_euler("z", PI / 2).as_matrix()
    mount[:3, 3] = [0.0945, -0.009, 0.04055]
    rows = [(d[i], 0.0, a[i], alpha[i]) for i in range(7)]
    limits = [(-2.7437, 2.7437), (-1.7837, 1.7837), (-2.9007, 2.9007), (-3.0421, -0.1518),
              (-2.8065, 2.8065), (0.5445, 4.5169), (-3.0159, 3.0159)]
    flange_model = model_from_dh(rows, "mdh", tool=flange)
    g = Chain.from_model(flange_model).forward(theta)
    # tcp_poses: the controller's flange pose turned 45° about z (its EE convention)
    rel = se3.inverse(g) @ tcp
    check = {"tcp_vs_mdh_position_mm": float(np.abs(rel[:, :3, 3]).max() * 1e3),
             "tcp_vs_mdh_tilt_deg": float(np.degrees(np.abs(np.arccos(np.clip(
                 rel[:, 2, 2], -1, 1))).max())),
             "tcp_about_z_deg": float(np.degrees(np.median(np.arctan2(rel[:, 1, 0],
                                                                      rel[:, 0, 0]))))}
    model = model_from_dh(rows, "mdh", tool=flange @ mount, limits=limits,
                          name="franka_fr3_nominal", source="Franka FR3 published MDH")
    return Problem("franka_fr3_wrist_camera", model,
                   Samples(model.joint_names, theta, cams), check)


def split(samples: Samples, fold: int = 3) -> tuple[Samples, Samples]:
    """(training, held-out): every fourth sample (index % 4 == fold, default 3) held out."""
    held = np.arange(len(samples)) % 4 == fold
    return samples.subset(~held), samples.subset(held)


def start_model(problem: Problem, train: Samples) -> Model:
    """The nominal model moved onto the frames estimated on ``train``."""
    est = estimate_frames(problem.model, train, sigma_position=SIGMA_POSITION,
                          sigma_orientation=SIGMA_ORIENTATION)
    return apply_frames(problem.model, est)


def as_points(problem: Problem) -> Problem:
    """The set as a tracker would see it: the tool origin as a target point T0."""
    model = dataclasses.replace(problem.model, targets=(Target("T0", np.zeros(3)),))
    s = problem.samples
    return Problem(problem.name + " (positions only)", model,
                   Samples.of_points(s.joint_names, s.theta, s.positions,
                                     np.zeros(len(s), dtype=int)), {})
