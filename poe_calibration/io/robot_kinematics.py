"""A model as each joint's origin and axis, for a robot description to load.

(ur_description's own kinematics file, ``--to ur``, is :mod:`.ur_kinematics`.)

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
    """URDF rpy of a rotation (R = Rz(y) Ry(p) Rx(r)), exact at gimbal lock too."""
    return [float(x) for x in se3.rpy(rot)]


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
