"""``convert --to joint-origins``: each joint's origin and axis, checked by rebuilding the
forward kinematics from the YAML alone (origin · rotation about the axis, chained) and
comparing with the model's POE forward kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from poe_calibration.cli.main import main
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import random_theta
from poe_calibration.io.model_yaml import load_model

CONFIG = Path(__file__).resolve().parent.parent / "config"


def _forward(data: dict, theta: np.ndarray) -> np.ndarray:
    """base -> tip from the joint origins (URDF semantics), one pose."""
    g = np.eye(4)
    k = 0
    for joint in data["joints"].values():
        origin = np.eye(4)
        origin[:3, :3] = Rotation.from_euler("xyz", joint["rpy"]).as_matrix()
        origin[:3, 3] = joint["xyz"]
        motion = np.eye(4)
        axis = np.array(joint["axis"])
        if joint["type"] == "revolute":
            motion[:3, :3] = Rotation.from_rotvec(axis * theta[k]).as_matrix()
            k += 1
        elif joint["type"] == "prismatic":
            motion[:3, 3] = axis * theta[k]
            k += 1
        g = g @ origin @ motion
    assert k == len(theta)
    return g


def test_joint_origins_reproduce_the_model(tmp_path: Path) -> None:
    for name in ("paper_6dof/strict.yaml", "paper_6dof/nominal.yaml"):
        model = load_model(CONFIG / name)
        out = tmp_path / f"{model.name}_joints.yaml"
        assert main(["convert", str(CONFIG / name), str(out), "--to", "joint-origins"]) == 0
        data = yaml.safe_load(out.read_text())
        assert data["base_link"] == "base_link" and data["tip_link"] == "tool0"
        moving = [j for j in data["joints"].values() if j["type"] != "fixed"]
        assert len(moving) == model.n
        theta = random_theta(model, 20, np.random.default_rng(4))
        si = model.joint_si_scale
        truth = Chain.from_model(model).forward(theta)
        for q, g in zip(theta, truth, strict=True):
            ours = _forward(data, q * si)
            np.testing.assert_allclose(ours[:3, :3], g[:3, :3], atol=1e-9)
            np.testing.assert_allclose(ours[:3, 3], g[:3, 3] * model.metres_per_unit,
                                       atol=1e-9)


def test_a_screw_joint_is_refused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "joints.yaml"
    assert main(["convert", str(CONFIG / "paper_scara" / "strict.yaml"), str(out),
                 "--to", "joint-origins"]) == 2
    assert "helical" in capsys.readouterr().err and not out.exists()
