"""Generate the shared pose sets every adapter reads (run with our venv).

For each robot, seed and N: N noisy calibration poses of the *true* robot (the
paper table row, config/<robot>/strict.yaml) and noise-free verification poses,
plus the nominal model (config/<robot>/nominal.yaml) as numbers, and a nominal
forward-kinematics check set that each adapter compares its converted nominal
model against (to 1e-9 mm / rad) before calibrating.

Noise as in the paper: position N(0, 0.02 mm) per axis; orientation
R_meas = R_true exp([w]x), w ~ N(0, 0.0002 rad) per axis.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parents[2]
SIGMA_P, SIGMA_O = 0.02, 0.0002  # mm, rad
N_VERIFY = 1000
N_CHECK = 50


def so3_exp(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w, axis=1)[:, None, None]
    k = np.zeros((len(w), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k -= np.transpose(k, (0, 2, 1))
    th = np.maximum(th, 1e-300)
    return np.eye(3) + np.sin(th) / th * k + (1 - np.cos(th)) / th**2 * (k @ k)


def model_arrays(model, prefix: str) -> dict[str, np.ndarray]:
    return {
        f"{prefix}_twists": np.array([j.twist for j in model.joints]),
        f"{prefix}_tool": np.array(model.tool),
        f"{prefix}_ratios": np.array([j.ratio for j in model.joints]),
        f"{prefix}_types": np.array([j.type for j in model.joints]),
    }


def generate(robot: str, seed: int, n: int, out: Path) -> Path:
    nominal = load_model(ROOT / "config" / robot / "nominal.yaml")
    true = load_model(ROOT / "config" / robot / "strict.yaml")
    rng = np.random.default_rng([seed, n, 20240611])
    theta = random_theta(true, n, rng)
    g = Chain.from_model(true).forward(theta)
    meas = g.copy()
    meas[:, :3, 3] += rng.normal(0.0, SIGMA_P, (n, 3))
    meas[:, :3, :3] = g[:, :3, :3] @ so3_exp(rng.normal(0.0, SIGMA_O, (n, 3)))
    vrng = np.random.default_rng([seed, 999, 20240611])  # same verification set for every N
    v_theta = random_theta(true, N_VERIFY, vrng)
    c_theta = random_theta(true, N_CHECK, vrng)
    lo = np.array([j.limits[0] if j.limits else -np.pi for j in nominal.joints])
    hi = np.array([j.limits[1] if j.limits else np.pi for j in nominal.joints])
    path = out / f"{robot}_s{seed}_n{n}.npz"
    np.savez(
        path, robot=robot, seed=seed, n=n, sigma_p=SIGMA_P, sigma_o=SIGMA_O,
        joint_names=np.array(nominal.joint_names), limits=np.stack([lo, hi]),
        theta=theta, poses=meas,
        verify_theta=v_theta, verify_poses=Chain.from_model(true).forward(v_theta),
        check_theta=c_theta, check_poses=Chain.from_model(nominal).forward(c_theta),
        **model_arrays(nominal, "nominal"),
    )
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", nargs="+", default=["paper_6dof"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--sizes", nargs="+", type=int, default=[100, 1000, 10000])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "data")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    for robot in a.robots:
        for seed in a.seeds:
            for n in a.sizes:
                print(generate(robot, seed, n, a.out))


if __name__ == "__main__":
    main()
