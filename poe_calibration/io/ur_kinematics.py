"""ur_description's kinematics file (``kinematics_params_file``) from a model: ``--to ur``.

ur_description builds a UR arm as base_link → base_link_inertia (a fixed turn of π about
z) → six revolute joints, each ``<origin>`` read from the file's segment (x, y, z in m,
roll, pitch, yaw in rad) and turning about its frame's z → wrist_3_link → flange → tool0
(two fixed rotations). Every link's meshes, collision shapes and inertia hang off those
joint frames, so a file that reproduces the forward kinematics but slides a joint frame
along its axis moves that link's geometry with it: RViz shows a broken arm and MoveIt
checks the wrong shapes.

The frames are therefore placed at a *reference*, ur_description's own default frames:
each joint frame is the point of the model's (calibrated) axis nearest the reference
joint's origin, z along the axis, x the reference's x made normal to it
(``se3.frame_on_axis``), so a nominal model gives back the reference and a calibrated
one moves each link by the size of its calibration. The reference is the robot's
``default_kinematics.yaml`` of ur_description (``--template``), or, without one, the
frames ur_description's defaults are built on, placed on the model's own axes (its DH
frames: each joint on its common normal with the next axis, parallel neighbours on the
normal through the previous joint frame, the last one at the foot of tool0, so the
model's tool must be tool0 for that).

What the file cannot hold, the difference between the model's tool and the tool0 those
joints give (a calibrated tool offset, a measured TCP), is ``tool0_correction`` (and
``tcp``, the controller's form of it): the model is base_link → tool0 times it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ModelError
from poe_calibration.io.atomic import write_atomic

Array = NDArray[np.float64]
UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
             "wrist_2_joint", "wrist_3_joint")
_POSE_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
# ur_description's fixed frames around the six joints: base_link → base_link_inertia,
# wrist_3_link → flange → tool0
BASE_INERTIA = se3.pose_rpy([0.0, 0, 0], [0.0, 0, np.pi])
FLANGE_TOOL0 = (se3.pose_rpy([0.0, 0, 0], [0.0, -np.pi / 2, -np.pi / 2])
                @ se3.pose_rpy([0.0, 0, 0], [np.pi / 2, 0, np.pi / 2]))
PARALLEL_SIN = 1e-2  # consecutive axes this close to parallel share the normal convention
# a calibrated axis farther than this from the reference joint is another robot (type)
REFERENCE_SHIFT_M = 0.01
REFERENCE_TURN_RAD = float(np.radians(1.0))


def _pose(entry: Any, field: str, source: str) -> Array:
    """One segment of a kinematics file as a transform; ModelError naming the field."""
    if not isinstance(entry, dict):
        raise ModelError(f"field {field}: expected a mapping of {', '.join(_POSE_KEYS)}",
                         source=source)
    values = []
    for key in _POSE_KEYS:
        value = entry.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(
                value):
            raise ModelError(f"field {field}.{key}: expected a number (m or rad), got "
                             f"{value!r}", source=source)
        values.append(float(value))
    return se3.pose_rpy(values[:3], values[3:])


def read_reference(path: str | Path) -> list[Array]:
    """The six joint frames (4x4, m, in base_link) of a ur_description kinematics file
    (``config/<type>/default_kinematics.yaml``, or one ur_calibration wrote)."""
    source = str(path)
    try:
        raw = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ModelError(f"cannot read the UR kinematics file: {exc.strerror}",
                         source=source) from exc
    except yaml.YAMLError as exc:
        raise ModelError(f"not valid YAML: {exc}", source=source) from exc
    kin = raw.get("kinematics") if isinstance(raw, dict) else None
    if not isinstance(kin, dict):
        raise ModelError("field kinematics: expected ur_description's kinematics mapping "
                         f"({', '.join(UR_SEGMENTS)}), as in its "
                         "config/<type>/default_kinematics.yaml", source=source)
    frames, g = [], BASE_INERTIA
    for name in UR_SEGMENTS:
        g = g @ _pose(kin.get(name), f"kinematics.{name}", source)
        frames.append(g)
    return frames


def _normal_frame(prev: Array, w: Array, p: Array, w_next: Array, p_next: Array) -> Array:
    """The DH-style frame on axis (w, p): at its common normal with the next axis (x
    along it, signed as ``prev``'s x), or, the two parallel, at the foot of ``prev``."""
    c = se3.cross(w, w_next)
    s = float(np.linalg.norm(c))
    if s < PARALLEL_SIN:
        return se3.frame_on_axis(w, p, prev)
    t = float(se3.cross(p_next - p, w_next) @ c) / (s * s)  # foot on (w, p)
    x = c / s if c @ prev[:3, 0] >= 0 else -c / s
    ref = np.eye(4)
    ref[:3, 0], ref[:3, 3] = x, p + t * w
    return se3.frame_on_axis(w, p, ref)


def model_reference(model: Model) -> list[Array]:
    """ur_description's placement of the default frames on the model's own axes (see
    the module docstring); metres, in the model's base frame (base_link)."""
    scale = model.metres_per_unit
    axes, points = se3.twist_axis(np.array([j.twist for j in model.joints]), False)
    points = points * scale
    tool = np.array(model.tool, dtype=float)
    tool[:3, 3] *= scale
    frames, prev = [], BASE_INERTIA
    for k in range(6):
        if k == 5:
            prev = se3.frame_on_axis(axes[k], points[k], tool @ se3.inverse(FLANGE_TOOL0))
        else:
            prev = _normal_frame(prev, axes[k], points[k], axes[k + 1], points[k + 1])
        frames.append(prev)
    return frames


def ur_joint_frames(model: Model, reference: list[Array] | None = None
                    ) -> tuple[list[Array], Array]:
    """base_link_inertia and the six joint frames (4x4, m, base_link) at zero, and the
    tool correction (4x4, m, in tool0): the model is base_link → tool0 times it.

    Raises:
        ModelError: not six revolute joints, or a model axis farther from the reference
            joint than REFERENCE_SHIFT_M / REFERENCE_TURN_RAD (another UR type, or a
            model not in base_link).
    """
    if model.n != 6 or any(j.type != "revolute" for j in model.joints):
        raise ModelError("a UR kinematics file describes six revolute joints; this model "
                         f"has {', '.join(j.type for j in model.joints)}")
    ref = model_reference(model) if reference is None else reference
    scale = model.metres_per_unit
    axes, points = se3.twist_axis(np.array([j.twist for j in model.joints]), False)
    frames = [BASE_INERTIA]
    for k, (w, point) in enumerate(zip(axes, points * scale, strict=True)):
        off = ref[k][:3, 3] - se3.foot_on_axis(point, w, ref[k][:3, 3])
        turn = float(np.arctan2(np.linalg.norm(se3.cross(ref[k][:3, 2], w)),
                                ref[k][:3, 2] @ w))
        if np.linalg.norm(off) > REFERENCE_SHIFT_M or turn > REFERENCE_TURN_RAD:
            raise ModelError(
                f"joint {k + 1} ({model.joint_names[k]}, ur_description's {UR_JOINTS[k]}): "
                f"the model's axis is {np.linalg.norm(off) * 1e3:.4g} mm and "
                f"{np.degrees(turn):.3g} deg from the reference joint frame (more than "
                f"{REFERENCE_SHIFT_M * 1e3:g} mm or {np.degrees(REFERENCE_TURN_RAD):g} deg): "
                "a kinematics file of another UR type, or a model not given in "
                "ur_description's base_link (a model from UR's DH table is in "
                "base_link_inertia, turned by pi about z)")
        frames.append(se3.frame_on_axis(w, point, ref[k]))
    tool = np.array(model.tool, dtype=float)
    tool[:3, 3] *= scale
    correction = se3.inverse(frames[-1] @ FLANGE_TOOL0) @ tool
    return frames, correction


def _pose_dict(g: Array) -> dict[str, float]:
    roll, pitch, yaw = (float(a) for a in se3.rpy(g[:3, :3]))
    return {"x": float(g[0, 3]), "y": float(g[1, 3]), "z": float(g[2, 3]),
            "roll": roll, "pitch": pitch, "yaw": yaw}


def tcp_pose(correction: Array) -> list[float]:
    """The correction as the controller's TCP: [x, y, z] (m) and the rotation vector
    [rx, ry, rz] (rad) of the tool flange → TCP transform (URScript ``set_tcp(p[...])``)."""
    return [float(x) for x in correction[:3, 3]] + [float(x) for x in se3.log(correction)[3:]]


def ur_kinematics(model: Model, reference: list[Array] | None = None) -> dict[str, Any]:
    """The ``kinematics`` mapping ur_description reads (per segment x, y, z in m, roll,
    pitch, yaw in rad, and a ``hash``); beside it ``tool0_correction`` (the tool
    correction in tool0, URDF-style) and ``tcp`` (the same for the controller)."""
    return _kinematics(*ur_joint_frames(model, reference))


def _kinematics(frames: list[Array], correction: Array) -> dict[str, Any]:
    out: dict[str, Any] = {name: _pose_dict(se3.inverse(parent) @ child)
                           for name, parent, child in zip(UR_SEGMENTS, frames[:-1],
                                                          frames[1:], strict=True)}
    digest = hashlib.sha256(yaml.safe_dump(out, sort_keys=True).encode()).hexdigest()
    out["hash"] = f"calib_{int(digest[:16], 16)}"  # never the robot's checksum: see README
    return {"kinematics": out, "tool0_correction": _pose_dict(correction),
            "tcp": {"pose": tcp_pose(correction),
                    "note": "tool0 -> calibrated tool: x, y, z (m), rotation vector rx, ry, "
                            "rz (rad), as URScript set_tcp(p[...]) and the pendant's TCP "
                            "take it (the pendant in mm)"}}


def save_ur_kinematics(path: Path, model: Model,
                       reference: list[Array] | None = None) -> Array:
    """Write ``model`` as a UR kinematics file; returns the tool correction (4x4, m)."""
    frames, correction = ur_joint_frames(model, reference)
    data = _kinematics(frames, correction)
    header = (f"# Calibrated kinematics of {model.name} for ur_description "
              "(kinematics_params_file): poe-calibrate convert --to ur.\n# Frames in m and "
              "rad, base_link of ur_description; tool0_correction: the model's tool in "
              "tool0.\n")
    write_atomic(path, header + yaml.safe_dump(data, sort_keys=False))
    return correction
