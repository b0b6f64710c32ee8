# poe_calibration model. Lengths in mm, angles in rad; twists are [v; ω] at the zero configuration in the measurement frame.
# Written by make_examples.py.
name: paper_6dof_reflectors
description: paper_6dof nominal with three reflectors on the tool (targets), measured by a laser tracker
units: {length: mm, angle: rad}
joints:
- name: joint_1
  type: revolute
  twist: [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
  limits: [-3.141592653589793, 3.141592653589793]
- name: joint_2
  type: revolute
  twist: [-450.0, 0.0, 150.0, 0.0, 1.0, 0.0]
  limits: [-1.2, 1.2]
- name: joint_3
  type: revolute
  twist: [-1020.0, 0.0, 150.0, 0.0, 1.0, 0.0]
  limits: [-1.2, 1.2]
- name: joint_4
  type: revolute
  twist: [0.0, 1170.0, 0.0, 1.0, 0.0, 0.0]
  limits: [-3.141592653589793, 3.141592653589793]
- name: joint_5
  type: revolute
  twist: [-1170.0, 0.0, 800.0, 0.0, 1.0, 0.0]
  limits: [-2.0, 2.0]
- name: joint_6
  type: revolute
  twist: [0.0, 1170.0, 0.0, 1.0, 0.0, 0.0]
  limits: [-3.141592653589793, 3.141592653589793]
tool:
  pose:
    position: [850.0, 0.0, 1170.0]
    quaternion: [0.0, 0.0, 0.0, 1.0]
constraints:
- type: perpendicular
  joints: [joint_1, joint_2]
- type: parallel
  joints: [joint_2, joint_3]
- type: perpendicular
  joints: [joint_3, joint_4]
- type: perpendicular
  joints: [joint_4, joint_5]
- type: perpendicular
  joints: [joint_5, joint_6]
- type: intersecting
  joints: [joint_4, joint_5, joint_6]
measurement: {sigma_position: 0.02}
targets:
- name: T1
  position: [0.0, 60.0, 40.0]
- name: T2
  position: [0.0, -60.0, 40.0]
- name: T3
  position: [80.0, 0.0, 20.0]
