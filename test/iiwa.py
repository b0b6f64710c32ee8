"""A KUKA LBR iiwa 14 R820-like 7R arm as a URDF, written here from its published
geometry (joint heights 0.1575, 0.2025, 0.2045, 0.2155, 0.1845, 0.2155, 0.081 m, a
0.045 m flange: 1.306 m upright; alternating perpendicular axes, each joint frame turned
as the common open descriptions turn them), for the export tests.

The links are named ``iiwa_link_0`` … ``iiwa_link_7`` and ``iiwa_link_ee``, with a visual
mesh reference and a mass each, so a template keeps something to check.
"""

from __future__ import annotations

import numpy as np

PI = np.pi
# (joint, xyz, rpy) of each joint's <origin> in its parent link (m, rad)
JOINTS = (("iiwa_joint_1", (0, 0, 0.1575), (0, 0, 0)),
          ("iiwa_joint_2", (0, 0, 0.2025), (PI / 2, 0, PI)),
          ("iiwa_joint_3", (0, 0.2045, 0), (PI / 2, 0, PI)),
          ("iiwa_joint_4", (0, 0, 0.2155), (PI / 2, 0, 0)),
          ("iiwa_joint_5", (0, 0.1845, 0), (-PI / 2, PI, 0)),
          ("iiwa_joint_6", (0, 0, 0.2155), (PI / 2, 0, 0)),
          ("iiwa_joint_7", (0, 0.081, 0), (-PI / 2, PI, 0)))
LIMITS = (2.967, 2.094, 2.967, 2.094, 2.967, 2.094, 3.054)  # ±rad
MASSES = (4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3)  # kg, links 1..7


def urdf() -> str:
    """The arm's URDF, base ``iiwa_link_0``, tip ``iiwa_link_ee``."""
    def f(v: tuple[float, ...]) -> str:
        return " ".join(f"{float(x):.17g}" for x in v)

    parts = ['<?xml version="1.0"?>', '<robot name="iiwa14">',
             '<link name="iiwa_link_0"><visual><geometry><mesh '
             'filename="package://iiwa_description/meshes/link_0.stl"/></geometry></visual>'
             '</link>']
    for k, (name, xyz, rpy) in enumerate(JOINTS):
        link = f"iiwa_link_{k + 1}"
        parts.append(f'<link name="{link}"><inertial><origin xyz="0 -0.03 0.12"/><mass '
                     f'value="{MASSES[k]}"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" '
                     f'iyz="0" izz="0.1"/></inertial><visual><geometry><mesh filename='
                     f'"package://iiwa_description/meshes/link_{k + 1}.stl"/></geometry>'
                     '</visual></link>')
        parts.append(f'<joint name="{name}" type="revolute"><parent link="iiwa_link_{k}"/>'
                     f'<child link="{link}"/><origin xyz="{f(xyz)}" rpy="{f(rpy)}"/>'
                     f'<axis xyz="0 0 1"/><limit lower="{-LIMITS[k]}" upper="{LIMITS[k]}" '
                     'effort="300" velocity="1.48"/></joint>')
    parts.append('<link name="iiwa_link_ee"/>')
    parts.append('<joint name="iiwa_joint_ee" type="fixed"><parent link="iiwa_link_7"/>'
                 '<child link="iiwa_link_ee"/><origin xyz="0 0 0.045" rpy="0 0 0"/></joint>')
    return "\n".join([*parts, "</robot>"]) + "\n"
