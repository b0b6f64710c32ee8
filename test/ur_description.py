"""ur_description's UR5e, composed here as its xacro composes it, for the export tests.

``DEFAULT_UR5E`` holds the numbers of Universal Robots' ur_description 2.4.5,
config/ur5e/default_kinematics.yaml (the nominal UR5e: its published DH parameters as
ur_description's joint origins). :func:`link_frames` composes every link frame in
base_link from such a file as urdf/ur_macro.xacro does: base_link →
base_link_inertia (fixed, rpy 0 0 π), each joint's ``<origin xyz rpy>`` from the file's
segment followed by its rotation about z (``<axis xyz="0 0 1"/>``), wrist_3_link →
flange (rpy 0 −π/2 −π/2) → tool0 (rpy π/2 0 π/2). Written from that description of the
composition, with this package's own URDF conventions (``se3.pose_rpy``); nothing of
ur_description is copied here.

:func:`urdf` writes the same chain as a URDF (link and joint names of ur_description,
the links' masses and centres of mass of its UR5e physical parameters, published by
Universal Robots), the robot description a user would give as ``--template``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
         "wrist_2_link", "wrist_3_link")
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")


def _seg(x: float, y: float, z: float, roll: float, pitch: float,
         yaw: float) -> dict[str, float]:
    return {"x": x, "y": y, "z": z, "roll": roll, "pitch": pitch, "yaw": yaw}


# ur_description 2.4.5, config/ur5e/default_kinematics.yaml (m, rad)
DEFAULT_UR5E: dict[str, Any] = {"kinematics": {
    "shoulder": _seg(0, 0, 0.1625, 0, 0, 0),
    "upper_arm": _seg(0, 0, 0, 1.570796327, 0, 0),
    "forearm": _seg(-0.425, 0, 0, 0, 0, 0),
    "wrist_1": _seg(-0.3922, 0, 0.1333, 0, 0, 0),
    "wrist_2": _seg(0, -0.0997, -2.044881182297852e-11, 1.570796327, 0, 0),
    "wrist_3": _seg(0, 0.09959999999999999, -2.042830148012698e-11, 1.570796326589793,
                    3.141592653589793, 3.141592653589793),
    "hash": "calib_12788084448423163542"}}
# UR5e link masses (kg) and centres of mass in each link frame (m), as ur_description's
# physical parameters give them (Universal Robots' published dynamics)
MASSES = {"shoulder_link": (3.761, (0.0, -0.00193, -0.02561)),
          "upper_arm_link": (8.058, (-0.2125, 0.0, 0.11336)),
          "forearm_link": (2.846, (-0.2422, 0.0, 0.0265)),
          "wrist_1_link": (1.37, (0.0, -0.01634, -0.0018)),
          "wrist_2_link": (1.3, (0.0, 0.01634, -0.0018)),
          "wrist_3_link": (0.365, (0.0, 0.0, -0.001159))}
BASE_INERTIA = se3.pose_rpy([0.0, 0, 0], [0.0, 0, np.pi])
FLANGE = se3.pose_rpy([0.0, 0, 0], [0.0, -np.pi / 2, -np.pi / 2])
TOOL0 = se3.pose_rpy([0.0, 0, 0], [np.pi / 2, 0, np.pi / 2])


def origins(kinematics: dict[str, Any]) -> list[Array]:
    """The six joint ``<origin>`` transforms of a kinematics file (its ``kinematics``)."""
    kin = kinematics["kinematics"]
    return [se3.pose_rpy([kin[s]["x"], kin[s]["y"], kin[s]["z"]],
                         [kin[s]["roll"], kin[s]["pitch"], kin[s]["yaw"]]) for s in SEGMENTS]


def link_frames(kinematics: dict[str, Any], theta: Array | None = None) -> dict[str, Array]:
    """Every link frame (4x4, m) in base_link at joints ``theta`` (default zero), as
    ur_macro.xacro composes the file."""
    q = np.zeros(6) if theta is None else np.asarray(theta, dtype=float)
    g = BASE_INERTIA
    out = {"base_link": np.eye(4), "base_link_inertia": g}
    for link, origin, angle in zip(LINKS, origins(kinematics), q, strict=True):
        g = g @ origin @ se3.pose_rpy([0.0, 0, 0], [0.0, 0, angle])
        out[link] = g
    out["flange"] = g @ FLANGE
    out["tool0"] = out["flange"] @ TOOL0
    return out


def _xyz(v: Array) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def urdf(kinematics: dict[str, Any] = DEFAULT_UR5E, masses: bool = True) -> str:
    """ur_description's UR5e chain as a URDF: base_link … tool0, joint limits ±2π."""
    def fixed(name: str, parent: str, child: str, g: Array) -> str:
        return (f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child '
                f'link="{child}"/><origin xyz="{_xyz(g[:3, 3])}" '
                f'rpy="{_xyz(se3.rpy(g[:3, :3]))}"/></joint>')

    def link(name: str) -> str:
        if not masses or name not in MASSES:
            return f'<link name="{name}"/>'
        mass, com = MASSES[name]
        return (f'<link name="{name}"><inertial><mass value="{mass}"/><origin '
                f'xyz="{_xyz(np.array(com))}"/><inertia ixx="0.01" ixy="0" ixz="0" '
                f'iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')

    parts = ['<?xml version="1.0"?>', '<robot name="ur5e">']
    parts += [link(n) for n in ("base_link", "base_link_inertia", *LINKS, "flange", "tool0")]
    parts.append(fixed("base_link-base_link_inertia", "base_link", "base_link_inertia",
                       BASE_INERTIA))
    parent = "base_link_inertia"
    for joint, child, g in zip(JOINTS, LINKS, origins(kinematics), strict=True):
        parts.append(f'<joint name="{joint}" type="revolute"><parent link="{parent}"/>'
                     f'<child link="{child}"/><origin xyz="{_xyz(g[:3, 3])}" '
                     f'rpy="{_xyz(se3.rpy(g[:3, :3]))}"/><axis xyz="0 0 1"/><limit '
                     f'lower="-6.283185307179586" upper="6.283185307179586" effort="150" '
                     f'velocity="3.14"/></joint>')
        parent = child
    parts.append(fixed("wrist_3-flange", "wrist_3_link", "flange", FLANGE))
    parts.append(fixed("flange-tool0", "flange", "tool0", TOOL0))
    return "\n".join([*parts, "</robot>"]) + "\n"


def frame_offsets(a: dict[str, Array], b: dict[str, Array]) -> dict[str, tuple[float, float]]:
    """Per link: distance (m) and angle (rad) between the link frames of ``a`` and ``b``."""
    out = {}
    for name, g in a.items():
        h = b[name]
        out[name] = (float(np.linalg.norm(g[:3, 3] - h[:3, 3])),
                     float(se3.rotation_angle(g[:3, :3].T @ h[:3, :3])))
    return out
