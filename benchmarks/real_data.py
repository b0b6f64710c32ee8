"""Validation on real measured data (read in place from ../shared/datasets/).

Two data sets measured by other projects (credit and licences: benchmarks/REAL_DATA.md
and the datasets' README):

- two_axis_positioner (ROS-Industrial industrial_calibration, Apache-2.0): a 2-joint
  positioner carrying a target seen by a fixed camera. Measurement frame: the camera;
  tool: the target. Nominal: the example's standard-DH rows and initial guesses.
- franka_fr3_wrist_camera (PhilNad/robot-arm-kinematic-calibration, MIT): a Franka FR3
  with a wrist camera looking at a fixed board. Measurement frame: the board; tool: the
  camera. Nominal: the published modified-DH table, flange 0.107 m, camera-mount guess.

Procedure, the same for both: a fixed split (every fourth sample, index % 4 == 3, held
out); base and tool frames estimated on the training samples (core.frames: closed form,
then polished); free identification, whitened with camera-level noise chosen before
looking at results (1 mm, 0.005 rad); held-out mean/max position (mm) and orientation
(deg) errors of nominal+frames and of the calibrated model.

Run: .venv/bin/python benchmarks/real_data.py [--datasets DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from poe_calibration.core import se3
from poe_calibration.core.frames import apply_frames, estimate_frames
from poe_calibration.core.identify import Options, identify
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import Model
from poe_calibration.core.samples import Samples
from poe_calibration.io.dh import model_from_dh

Array = NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("POE_DATASETS", ROOT.parent / "shared" / "datasets"))
SIGMA_POSITION = 1e-3  # m: a camera's board/target pose, millimetre level
SIGMA_ORIENTATION = 5e-3  # rad (~0.3°)
PI = np.pi


@dataclass(frozen=True)
class Problem:
    name: str
    model: Model  # nominal, in the robot's base frame (metres)
    samples: Samples  # in the measurement frame
    check: dict[str, float]  # sanity checks of the nominal model, if any


@dataclass(frozen=True)
class Errors:
    """Pose errors over a sample set: position (mm) and orientation (deg)."""

    mean_position: float
    max_position: float
    mean_orientation: float
    max_orientation: float

    @staticmethod
    def of(model: Model, samples: Samples) -> Errors:
        g = Chain.from_model(model).forward(samples.theta)
        dp = np.linalg.norm(samples.poses[:, :3, 3] - g[:, :3, 3], axis=1)
        dp = dp * model.metres_per_unit * 1e3
        rel = np.einsum("mji,mjk->mik", g[:, :3, :3], samples.poses[:, :3, :3])
        ang = np.degrees(Rotation.from_matrix(rel).magnitude())
        return Errors(float(dp.mean()), float(dp.max()), float(ang.mean()), float(ang.max()))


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


def split(samples: Samples) -> tuple[Samples, Samples]:
    """(training, held-out): every fourth sample (index % 4 == 3) is held out."""
    held = np.arange(len(samples)) % 4 == 3
    return samples.subset(~held), samples.subset(held)


def run(problem: Problem, sigma_position: float = SIGMA_POSITION,
        sigma_orientation: float = SIGMA_ORIENTATION) -> dict[str, object]:
    """Frames, then free whitened identification; errors on both sets."""
    train, test = split(problem.samples)
    t0 = time.perf_counter()
    est = estimate_frames(problem.model, train, sigma_position=sigma_position,
                          sigma_orientation=sigma_orientation)
    start = apply_frames(problem.model, est)
    result = identify(start, train, Options(method="free", weighting="whiten",
                                            sigma_position=sigma_position,
                                            sigma_orientation=sigma_orientation))
    seconds = time.perf_counter() - t0
    return {
        "name": problem.name, "samples": len(problem.samples), "train": len(train),
        "test": len(test), "joints": problem.model.n, "parameters": result.parameters,
        "rank": result.rank, "iterations": result.iterations, "converged": result.converged,
        "seconds": seconds, "check": problem.check,
        "nominal_train": Errors.of(problem.model, train),
        "frames_train": Errors.of(start, train), "frames_test": Errors.of(start, test),
        "calibrated_train": Errors.of(result.model, train),
        "calibrated_test": Errors.of(result.model, test),
        "model": result.model,
    }


def _row(label: str, e: Errors) -> str:
    return (f"| {label} | {e.mean_position:.3f} | {e.max_position:.3f} | "
            f"{e.mean_orientation:.4f} | {e.max_orientation:.4f} |")


def report(results: list[dict[str, object]]) -> str:
    """Markdown tables of the runs."""
    lines = [f"Machine: {platform.machine()} {platform.system()} {platform.release()}, "
             f"Python {sys.version.split()[0]}, numpy {np.__version__}; date "
             f"{time.strftime('%Y-%m-%d')}.", "",
             f"Split: every fourth sample held out (index % 4 == 3, samples in file order"
             f" / capture-stamp order). Noise for whitening: {SIGMA_POSITION * 1e3:g} mm, "
             f"{SIGMA_ORIENTATION:g} rad.", ""]
    for r in results:
        lines += [f"### {r['name']}", "",
                  f"{r['samples']} samples ({r['train']} train, {r['test']} held out), "
                  f"{r['joints']} joints, {r['parameters']} parameters (rank {r['rank']}), "
                  f"{r['iterations']} LM iterations, converged {r['converged']}, "
                  f"{r['seconds']:.2f} s (frames + identification).", "",
                  "| model | mean pos (mm) | max pos (mm) | mean rot (deg) | max rot (deg) |",
                  "|---|---|---|---|---|",
                  _row("nominal as given (train)", r["nominal_train"]),  # type: ignore[arg-type]
                  _row("nominal + frames (train)", r["frames_train"]),  # type: ignore[arg-type]
                  _row("calibrated (train)", r["calibrated_train"]),  # type: ignore[arg-type]
                  _row("**nominal + frames (held out)**", r["frames_test"]),  # type: ignore[arg-type]
                  _row("**calibrated (held out)**", r["calibrated_test"]),  # type: ignore[arg-type]
                  ""]
        if r["check"]:
            lines += ["Nominal check: " + ", ".join(f"{k} = {v:.4g}" for k, v in
                                                     r["check"].items()), ""]  # type: ignore[union-attr]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", type=Path, default=DATASETS)
    args = parser.parse_args(argv)
    if not args.datasets.is_dir():
        print(f"datasets folder {args.datasets} not found", file=sys.stderr)
        return 2
    print(report([run(positioner(args.datasets)), run(franka(args.datasets))]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
