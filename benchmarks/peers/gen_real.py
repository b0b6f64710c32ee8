"""Write the real-data pose set every adapter reads (run with our venv).

two_axis_positioner (ROS-Industrial industrial_calibration, Apache-2.0), read in
place from ../shared/datasets/ with benchmarks/real_data.py's loader (not copied
into this repository). Same procedure as benchmarks/real_data.py: the fixed split
(index % 4 == 3 held out), the camera and target frames estimated in closed form
(+ polish) on the training samples by core.measurement.frames; that model (nominal DH +
our frames) is every tool's starting nominal. Written in mm like the synthetic
sets (twists' v and the tool translation × 1000), with the held-out *measured*
poses as the verification set and the start model's FK on 50 random joint
vectors as the 1e-9 conversion check (computed in metres, then scaled).

Noise for whitening: the camera-level σ of benchmarks/real_data.py (1 mm,
0.005 rad), chosen there before looking at results.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # benchmarks/ (real_data.py)
import real_data  # noqa: E402

sys.path.insert(0, str(HERE))
import common  # noqa: E402

from poe_calibration.core.measurement.frames import apply_frames, estimate_frames  # noqa: E402
from poe_calibration.core.model.kinematics import Chain  # noqa: E402
from poe_calibration.core.model.model import Model  # noqa: E402

NAME = "two_axis_positioner"
MM_PER_M = 1000.0
N_CHECK = 50


def to_mm(model: Model) -> Model:
    """The same model in mm (revolute twists: v = −ω × p scales with length)."""
    assert model.length_unit == "m"
    joints = []
    for j in model.joints:
        if j.type != "revolute":
            raise ValueError("only revolute joints are scaled here")
        tw = np.array(j.twist, float)
        tw[:3] *= MM_PER_M
        joints.append(replace(j, twist=tw))
    tool = np.array(model.tool, float)
    tool[:3, 3] *= MM_PER_M
    return replace(model, joints=tuple(joints), tool=tool, length_unit="mm", measurement=None)


def scaled(g: np.ndarray) -> np.ndarray:
    g = np.array(g, float)
    g[..., :3, 3] *= MM_PER_M
    return g


def generate(datasets: Path, out: Path) -> Path:
    problem = real_data.positioner(datasets)
    train, test = real_data.split(problem.samples)
    t = time.perf_counter()
    est = estimate_frames(problem.model, train, sigma_position=real_data.SIGMA_POSITION,
                          sigma_orientation=real_data.SIGMA_ORIENTATION)
    frames_s = time.perf_counter() - t
    start = apply_frames(problem.model, est)
    start_mm = to_mm(start)
    lo = np.array([j.limits[0] for j in start.joints])
    hi = np.array([j.limits[1] for j in start.joints])
    rng = np.random.default_rng(20240611)
    c_theta = rng.uniform(lo, hi, (N_CHECK, start.n))
    check = scaled(Chain.from_model(start).forward(c_theta))
    # the mm model reproduces the metre model (our own conversion, checked here too)
    dev = np.abs(Chain.from_model(start_mm).forward(c_theta) - check).max()
    assert dev < 1e-9, dev
    held = scaled(Chain.from_model(start).forward(test.theta))
    base = {f"start_{k}": v for k, v in common.accuracy(scaled(test.poses), held).items()}
    path = out / f"{NAME}.npz"
    np.savez(
        path, robot=NAME, seed=0, n=len(train), kind="real",
        sigma_p=real_data.SIGMA_POSITION * MM_PER_M, sigma_o=real_data.SIGMA_ORIENTATION,
        joint_names=np.array(start.joint_names), limits=np.stack([lo, hi]),
        theta=train.theta, poses=scaled(train.poses),
        verify_theta=test.theta, verify_poses=scaled(test.poses),
        check_theta=c_theta, check_poses=check, frames_s=frames_s,
        nominal_twists=np.array([j.twist for j in start_mm.joints]),
        nominal_tool=np.array(start_mm.tool),
        nominal_ratios=np.array([j.ratio for j in start_mm.joints]),
        nominal_types=np.array([j.type for j in start_mm.joints]),
        **base,  # the start model (nominal + frames) on the held-out poses, uncalibrated
    )
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", type=Path, default=real_data.DATASETS)
    ap.add_argument("--out", type=Path, default=HERE / "data")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    print(generate(a.datasets, a.out))


if __name__ == "__main__":
    main()
