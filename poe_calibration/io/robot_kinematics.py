"""A model as each joint's origin and axis, for a robot description to load.

``--to ur`` writes the kinematics file ur_description reads (``kinematics_params_file``,
the format ur_calibration writes) from a six-revolute model whose base frame is
ur_description's ``base_link`` (:func:`ur_kinematics`). A RESULT.yaml is in the
measurement frame: it must first be expressed in base_link (the measurement → base
transform, e.g. the one the node puts on /tf_static, taken out); this module does not
do that. The joint frames it places reproduce the model's forward kinematics exactly
but are not ur_description's own placement of the default files (a joint's offset
along its axis may sit in the next segment); a calibrated tool offset, which the file
cannot hold, is written beside it as ``tool0_correction`` (for the controller's TCP).

``poe-calibrate convert RESULT.yaml joints.yaml --to joint-origins`` writes, for the
URDF the model converts to (the ``--template`` rewritten, or one generated from the
model: :mod:`.urdf`), every joint of the base → tip chain with its parent and child
link, type, origin (``xyz`` in m, ``rpy`` in rad: URDF's fixed-axis roll-pitch-yaw) and
unit ``axis`` in the joint frame, in chain order. A xacro loads it with
``xacro.load_yaml`` and sets ``<origin xyz=... rpy=...>`` and ``<axis xyz=...>`` of
each joint from it; the forward kinematics are the model's (checked by the converter).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3
from poe_calibration.io.atomic import write_atomic
from poe_calibration.io.urdf import _chain, _parse

FORMAT = "poe_calibration/joint_origins"
VERSION = 1


def _rpy(rot: np.ndarray) -> list[float]:
    """URDF rpy of a rotation (R = Rz(y) Ry(p) Rx(r))."""
    from scipy.spatial.transform import Rotation

    return [float(x) for x in Rotation.from_matrix(rot).as_euler("xyz")]


def joint_origins(urdf: str | Path, base_link: str, tip_link: str) -> dict[str, Any]:
    """The joints of ``urdf`` from ``base_link`` to ``tip_link`` as a dict (see module)."""
    root, src, _ = _parse(urdf, None)
    joints: dict[str, Any] = {}
    for j in _chain(root, base_link, tip_link, src):
        parent, child = j.element.find("parent"), j.element.find("child")
        joints[j.name] = {
            "parent": parent.get("link") if parent is not None else "",
            "child": child.get("link") if child is not None else "",
            "type": j.type,
            "xyz": [float(x) for x in j.origin[:3, 3]],
            "rpy": _rpy(j.origin[:3, :3]),
            "axis": [float(x) for x in j.axis],
        }
    return {"format": FORMAT, "version": VERSION, "base_link": base_link,
            "tip_link": tip_link, "joints": joints}


def save_joint_origins(path: Path, model: Model, urdf: str, base_link: str,
                       tip_link: str) -> None:
    """Write the joint origins of ``urdf`` (the model's URDF) to ``path``."""
    data = joint_origins(urdf, base_link, tip_link)
    header = (f"# Joint origins (m, rad) and axes of {model.name}, base {base_link} -> tip "
              f"{tip_link}: poe-calibrate convert --to joint-origins.\n")
    write_atomic(path, header + yaml.safe_dump(data, sort_keys=False))


# -- ur_description's kinematics_params_file ----------------------------------------------

UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
# fixed frames of ur_description around the six joints (URDF rpy): base_link ->
# base_link_inertia before the shoulder, wrist_3_link -> flange -> tool0 after the wrist
UR_BASE_RPY = (0.0, 0.0, np.pi)
UR_FLANGE_RPY = ((0.0, -np.pi / 2, -np.pi / 2), (np.pi / 2, 0.0, np.pi / 2))


def _rot(rpy: tuple[float, float, float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    g = np.eye(4)
    g[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    return g


def ur_joint_frames(model: Model) -> tuple[list[np.ndarray], np.ndarray]:
    """The frames (4x4, m, in the model's base frame = ur_description's base_link) of
    base_link_inertia and of the six joints at zero, each joint's z along its axis, and
    the tool correction (4x4, m, in tool0) the file cannot hold.

    Each joint frame lies on its axis nearest the previous frame's origin, x the previous
    x made normal to the axis (the previous y if that vanishes); the last one nearest the
    tool frame moved back through ur_description's fixed flange and tool0 frames, x from
    its x. What is left between that and the model's tool (a calibrated tool offset) is
    the correction: the model is the file's base_link -> tool0 times it.

    Raises:
        ModelError: not six revolute joints.
    """
    from poe_calibration.errors import ModelError

    if model.n != 6 or any(j.type != "revolute" for j in model.joints):
        raise ModelError("a UR kinematics file describes six revolute joints; this model "
                         f"has {', '.join(j.type for j in model.joints)}")
    scale = model.metres_per_unit
    flange = _rot(UR_FLANGE_RPY[0]) @ _rot(UR_FLANGE_RPY[1])
    tool = np.array(model.tool, dtype=float)
    tool[:3, 3] *= scale
    last = tool @ np.linalg.inv(flange)  # where wrist_3_link would be for this tool
    frames = [_rot(UR_BASE_RPY)]
    axes, points = se3.twist_axis(np.array([j.twist for j in model.joints]), False)
    for k, (w, point) in enumerate(zip(axes, points * scale, strict=True)):
        frames.append(se3.frame_on_axis(w, point, last if k == 5 else frames[-1]))
    correction = np.linalg.inv(flange) @ np.linalg.inv(frames[-1]) @ last @ flange
    return frames, correction


def _pose_dict(g: np.ndarray) -> dict[str, float]:
    roll, pitch, yaw = _rpy(g[:3, :3])
    return {"x": float(g[0, 3]), "y": float(g[1, 3]), "z": float(g[2, 3]),
            "roll": roll, "pitch": pitch, "yaw": yaw}


def ur_kinematics(model: Model) -> dict[str, Any]:
    """The ``kinematics`` mapping ur_description reads (``kinematics_params_file``, the
    format ur_calibration writes): per segment x, y, z (m), roll, pitch, yaw (rad) of
    each joint's origin in its parent link, and a hash; beside it ``tool0_correction``,
    the tool correction in tool0 (ur_description ignores it: give it to the controller
    as the TCP)."""
    import hashlib

    frames, correction = ur_joint_frames(model)
    out: dict[str, Any] = {name: _pose_dict(np.linalg.inv(parent) @ child)
                           for name, parent, child in zip(UR_SEGMENTS, frames[:-1],
                                                          frames[1:], strict=True)}
    digest = hashlib.sha256(yaml.safe_dump(out, sort_keys=True).encode()).hexdigest()
    out["hash"] = f"calib_{digest[:20]}"
    return {"kinematics": out, "tool0_correction": _pose_dict(correction)}


def save_ur_kinematics(path: Path, model: Model) -> None:
    """Write ``model`` as a UR kinematics file (ur_description's kinematics_params)."""
    header = (f"# Calibrated kinematics of {model.name} for ur_description "
              "(kinematics_params_file): poe-calibrate convert --to ur.\n")
    write_atomic(path, header + yaml.safe_dump(ur_kinematics(model), sort_keys=False))
