"""What an export hands to ROS beside the robot description: static transforms and the
calibrated TCP.

- ``OUT.tf_static.yaml``: the transforms to publish on ``/tf_static`` (parent, child,
  translation in m, rotation as a quaternion x, y, z, w and as URDF rpy), each with the
  ``static_transform_publisher`` command of tf2_ros that publishes it: the measurement
  → base_link transform a result was re-expressed with (so the tracker's data and the
  robot's TF tree meet), and for ``--to ur`` tool0 → the calibrated tool.
- ``OUT.tcp.xacro``: the calibrated tool as a fixed joint from tool0, a xacro macro
  (``calibrated_tcp``, with ur_description's ``tf_prefix``) to include in the robot's
  description, so RViz and MoveIt see the tool where it was measured.

Every file is written by :func:`save_text`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from poe_calibration.core.spatial import se3
from poe_calibration.io.atomic import write_atomic

Array = NDArray[np.float64]


def save_text(path: str | Path, text: str) -> None:
    """Write an export's text file (one place, so that every export is written alike)."""
    write_atomic(path, text)


def beside(out: Path, suffix: str) -> Path:
    """OUT.<suffix> next to the export ``out`` (its extension replaced)."""
    return out.with_name(f"{out.stem}.{suffix}")


def _num(x: float) -> str:
    return f"{float(x) + 0.0:.17g}"


def static_transform(parent: str, child: str, g: Array, what: str) -> dict[str, Any]:
    """One ``/tf_static`` entry (``g``: child in parent, 4x4, m)."""
    q = se3.quaternion_from_rotation(g[:3, :3])
    args = [f"--{k} {_num(v)}" for k, v in zip(("x", "y", "z"), g[:3, 3], strict=True)]
    args += [f"--{k} {_num(v)}" for k, v in zip(("qx", "qy", "qz", "qw"), q, strict=True)]
    return {"parent": parent, "child": child,
            "translation": [float(x) for x in g[:3, 3]],
            "rotation": [float(x) for x in q],
            "rpy": [float(x) for x in se3.rpy(g[:3, :3])],
            "what": what,
            "command": "ros2 run tf2_ros static_transform_publisher " + " ".join(args)
                       + f" --frame-id {parent} --child-frame-id {child}"}


def save_static_transforms(path: Path, entries: list[dict[str, Any]], export: Path) -> None:
    """Write ``OUT.tf_static.yaml`` (see the module docstring)."""
    header = (f"# Static transforms to publish on /tf_static beside {export.name} "
              "(poe-calibrate convert).\n# translation in m; rotation a quaternion [x, y, z, "
              "w]; rpy URDF roll-pitch-yaw (rad);\n# command: tf2_ros' "
              "static_transform_publisher publishing it.\n")
    save_text(path, header + yaml.safe_dump({"transforms": entries}, sort_keys=False,
                                            width=1000))


def tcp_xacro(correction: Array, model: str, parent: str = "tool0",
              child: str = "tool0_calibrated") -> str:
    """The xacro macro ``calibrated_tcp``: link ``child`` fixed to ``parent`` at the
    calibrated tool (``correction``: the tool in ``parent``, 4x4, m)."""
    xyz = " ".join(_num(v) for v in correction[:3, 3])
    rpy = " ".join(_num(v) for v in se3.rpy(correction[:3, :3]))
    name = model.replace("--", "- -")  # no double hyphen inside an XML comment
    return f"""<?xml version="1.0"?>
<!-- Calibrated tool of {name} (poe-calibrate convert, to ur): the model's tool in
     {parent}, which ur_description's kinematics file cannot hold (tool0_correction).
     Include it in the description that includes ur_description's ur_macro.xacro and
     call it after the arm: <xacro:calibrated_tcp tf_prefix="${{tf_prefix}}"/>. -->
<robot xmlns:xacro="http://wiki.ros.org/xacro">
  <xacro:macro name="calibrated_tcp" params="tf_prefix:='' parent:={parent} name:={child}">
    <link name="${{tf_prefix}}${{name}}"/>
    <joint name="${{tf_prefix}}${{parent}}-${{name}}" type="fixed">
      <parent link="${{tf_prefix}}${{parent}}"/>
      <child link="${{tf_prefix}}${{name}}"/>
      <origin xyz="{xyz}" rpy="{rpy}"/>
    </joint>
  </xacro:macro>
</robot>
"""
