"""``convert --to joint-origins``: each joint's origin and axis, checked by rebuilding the
forward kinematics from the YAML alone (origin · rotation about the axis, chained) and
comparing with the model's POE forward kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from poe_calibration.cli.main import main
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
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


UR5E_DH = {  # the UR5e's published DH parameters (m, rad)
    "d": [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996],
    "a": [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0],
    "alpha": [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0],
}


def _ur_model(rng: np.random.Generator | None = None):
    """A UR5e as a POE model from its DH table, perturbed like a calibrated one."""
    from poe_calibration.io.dh import dh_from_dict

    jitter = (lambda: 0.0) if rng is None else (lambda: float(rng.normal(0, 1e-3)))
    rows = [{"name": name, "type": "revolute", "d": UR5E_DH["d"][k] + jitter(),
             "theta": jitter(), "a": UR5E_DH["a"][k] + jitter(),
             "alpha": UR5E_DH["alpha"][k] + jitter(), "limits": [-6.28, 6.28]}
            for k, name in enumerate(("shoulder_pan_joint", "shoulder_lift_joint",
                                      "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                                      "wrist_3_joint"))]
    return dh_from_dict({"name": "ur5e", "convention": "dh", "units": {"length": "m"},
                         "joints": rows}).to_model()


def _ur_forward(kin: dict, theta: np.ndarray) -> np.ndarray:
    """base_link -> tool0 as ur_description's ur_macro.xacro builds it from the file."""
    def origin(xyz, rpy) -> np.ndarray:
        g = np.eye(4)
        g[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        g[:3, 3] = xyz
        return g

    g = origin([0, 0, 0], [0, 0, np.pi])  # base_link -> base_link_inertia
    for q, seg in zip(theta, ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2",
                              "wrist_3"), strict=True):
        s = kin[seg]
        g = g @ origin([s["x"], s["y"], s["z"]], [s["roll"], s["pitch"], s["yaw"]])
        g = g @ origin([0, 0, 0], [0, 0, q])  # <axis xyz="0 0 1"/>
    g = g @ origin([0, 0, 0], [0, -np.pi / 2, -np.pi / 2])  # wrist_3_link -> flange
    return g @ origin([0, 0, 0], [np.pi / 2, 0, np.pi / 2])  # flange -> tool0


def test_ur_kinematics_file_reproduces_the_model(tmp_path: Path) -> None:
    from poe_calibration.io.model_yaml import save_model

    for model in (_ur_model(), _ur_model(np.random.default_rng(3))):
        source = tmp_path / "ur.yaml"
        save_model(source, model)
        out = tmp_path / "ur_kinematics.yaml"
        assert main(["convert", str(source), str(out), "--to", "ur"]) == 0
        data = yaml.safe_load(out.read_text())
        kin, fix = data["kinematics"], data["tool0_correction"]
        assert set(kin) == {"shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2",
                            "wrist_3", "hash"}
        correction = np.eye(4)
        correction[:3, :3] = Rotation.from_euler(
            "xyz", [fix["roll"], fix["pitch"], fix["yaw"]]).as_matrix()
        correction[:3, 3] = [fix["x"], fix["y"], fix["z"]]
        theta = random_theta(model, 20, np.random.default_rng(1))
        for q, g in zip(theta, Chain.from_model(model).forward(theta), strict=True):
            np.testing.assert_allclose(_ur_forward(kin, q) @ correction, g, atol=1e-9)


def test_ur_kinematics_of_the_nominal_dh_has_no_tool_correction(tmp_path: Path) -> None:
    from poe_calibration.io.ur_kinematics import ur_kinematics

    fix = ur_kinematics(_ur_model())["tool0_correction"]
    assert max(abs(v) for v in fix.values()) < 1e-9, fix


def test_ur_kinematics_refuses_other_joints(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ur_kinematics.yaml"
    assert main(["convert", str(CONFIG / "paper_scara" / "strict.yaml"), str(out),
                 "--to", "ur"]) == 2
    assert "six revolute joints" in capsys.readouterr().err and not out.exists()
