"""Conversions between ROS messages and the package's numbers, at the SI edge (REP 103).

ROS messages carry metres and radians whatever unit the model file uses; every length
is converted here and nowhere else:

- a revolute or helical joint's twist linear part v (= -ω × q + h ω) is a length per
  radian: scaled by the model's ``metres_per_unit``;
- a prismatic joint's v is a unit direction: not scaled;
- tool position, pitches (length per radian) and the RMS position residual: scaled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, Pose, PoseStamped, Quaternion, Twist, Vector3
from numpy.typing import NDArray
from poe_calibration_msgs.msg import CalibratedModel
from sensor_msgs.msg import JointState

from poe_calibration.core.model.model import Joint, Model, Target
from poe_calibration.core.spatial import se3

if TYPE_CHECKING:
    from poe_calibration.core.choice.result import Result
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.compliance import Compliance

Array = NDArray[np.float64]


def msg_type_name(msg_type: type) -> str:
    """``pkg/msg/Name`` of a generated message class (as bags and ``ros2 topic`` name it)."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


# -- time ------------------------------------------------------------------------------

def stamp_to_seconds(stamp: Time) -> float:
    """A ``builtin_interfaces/Time`` as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    """Float seconds (>= 0) as a ``builtin_interfaces/Time``."""
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=int(nanosec))


def seconds_to_duration(seconds: float) -> Any:
    """Float seconds (>= 0) as a ``builtin_interfaces/Duration``."""
    from builtin_interfaces.msg import Duration

    stamp = seconds_to_stamp(seconds)
    return Duration(sec=stamp.sec, nanosec=stamp.nanosec)


# -- incoming streams ------------------------------------------------------------------

def pose_fields(msg: PoseStamped) -> tuple[float, tuple[float, float, float],
                                          tuple[float, float, float, float]]:
    """(stamp s, position m, quaternion x, y, z, w) of a PoseStamped, for the session."""
    p, q = msg.pose.position, msg.pose.orientation
    return stamp_to_seconds(msg.header.stamp), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)


def point_fields(msg: PointStamped) -> tuple[float, tuple[float, float, float], str]:
    """(stamp s, position m, frame_id) of a PointStamped, for the session."""
    p = msg.point
    return stamp_to_seconds(msg.header.stamp), (p.x, p.y, p.z), msg.header.frame_id


# -- outgoing streams (simulator, tests) -----------------------------------------------

def joint_state_msg(stamp: float, names: Sequence[str],
                    positions: Sequence[float] | Array) -> JointState:
    """A JointState with positions in SI (rad, m)."""
    msg = JointState()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.name = list(names)
    msg.position = [float(x) for x in positions]
    return msg


def point_stamped_msg(stamp: float, frame_id: str, position_si: Array) -> PointStamped:
    """A PointStamped of a position in m (``frame_id``: the target's name)."""
    msg = PointStamped()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.header.frame_id = frame_id
    msg.point = Point(x=float(position_si[0]), y=float(position_si[1]),
                      z=float(position_si[2]))
    return msg


def matrix_to_pose(g_si: Array) -> Pose:
    """A 4x4 pose with translation in m as a ``geometry_msgs/Pose``."""
    position, quat = se3.to_pose(np.asarray(g_si, dtype=float))
    return Pose(position=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                orientation=Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                       w=float(quat[3])))


def pose_to_matrix(pose: Pose) -> Array:
    """A ``geometry_msgs/Pose`` as a 4x4 pose (translation in m)."""
    p, q = pose.position, pose.orientation
    return se3.from_pose([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])


def pose_stamped_msg(stamp: float, frame_id: str, g_si: Array) -> PoseStamped:
    """A PoseStamped of a 4x4 pose in m."""
    msg = PoseStamped()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.header.frame_id = frame_id
    msg.pose = matrix_to_pose(g_si)
    return msg


# -- models ----------------------------------------------------------------------------

def _vector3(v: Array) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def twist_to_si(joint: Joint, metres_per_unit: float) -> Array:
    """A joint's twist [v; ω] in SI: v scaled unless the joint is prismatic."""
    twist = np.array(joint.twist, dtype=float)
    if joint.type != "prismatic":
        twist[:3] *= metres_per_unit
    return twist


def model_to_msg(model: Model, result: Result | None = None, *, frame_id: str = "",
                 stamp: Time | None = None) -> CalibratedModel:
    """A model (and, if given, the identification that produced it) as a CalibratedModel
    in SI units."""
    scale = model.metres_per_unit
    msg = CalibratedModel()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.joint_names = list(model.joint_names)
    for joint in model.joints:
        t = twist_to_si(joint, scale)
        msg.twists.append(Twist(linear=_vector3(t[:3]), angular=_vector3(t[3:])))
    tool = np.array(model.tool, dtype=float)
    tool[:3, 3] *= scale
    msg.tool = matrix_to_pose(tool)
    msg.target_names = [t.name for t in model.targets]
    msg.targets = [Point(x=float(t.position[0] * scale), y=float(t.position[1] * scale),
                         z=float(t.position[2] * scale)) for t in model.targets]
    msg.reduction_ratios = [float(j.ratio) for j in model.joints]
    msg.pitches = [float(j.pitch * scale) for j in model.joints]
    if model.compliance is not None:
        _compliance_to_msg(model.compliance.in_metres(), msg)
    if result is not None:
        from poe_calibration.core.choice.result import compliance_decision

        msg.compliance_decision = str(compliance_decision(result).get("reason", ""))
        msg.method = result.method
        msg.weighting = result.weighting
        msg.samples_used = int(result.samples_used)
        msg.rank = int(result.rank)
        msg.expected_rank = int(result.parameters)
        msg.iterations = int(result.iterations)
        msg.rms_position = float(result.after.rms_position * scale)
        msg.rms_orientation = float(result.after.rms_orientation)
    return msg


def _compliance_to_msg(comp: Compliance, msg: CalibratedModel) -> None:
    """The compliance fields of ``msg`` from a term in metres."""
    msg.compliance_source = comp.source
    msg.compliance_gravity = _vector3(comp.gravity)
    msg.compliance_mass_names = [m.name for m in comp.masses]
    msg.compliance_mass_links = [int(m.link) for m in comp.masses]
    msg.compliance_mass_positions = [Point(x=float(m.position[0]), y=float(m.position[1]),
                                           z=float(m.position[2])) for m in comp.masses]
    msg.compliance_masses = [float(m.mass) for m in comp.masses]
    msg.compliance_term_joints = [int(t.joint) for t in comp.terms]
    msg.compliance_term_masses = ["+".join(comp.masses[i].name for i in t.masses)
                                  for t in comp.terms]
    msg.compliance_coefficients = [float(b) for b in comp.coefficients]
    msg.compliance_sigmas = ([float("nan")] * comp.size if comp.sigma is None
                             else [float(s) for s in comp.sigma])
    msg.compliance_reference_twists = [Twist(linear=_vector3(t[:3]), angular=_vector3(t[3:]))
                                       for t in comp.reference]


def compliance_from_msg(msg: CalibratedModel, ratios: Array) -> Compliance | None:
    """The term of a CalibratedModel (lengths in m), None when it has none."""
    from poe_calibration.core.model.compliance import Compliance, PointMass, Term

    if not msg.compliance_source:
        return None
    names = list(msg.compliance_mass_names)
    masses = tuple(PointMass(n, int(k), np.array([p.x, p.y, p.z]), float(m)) for n, k, p, m
                   in zip(names, msg.compliance_mass_links, msg.compliance_mass_positions,
                          msg.compliance_masses, strict=True))
    terms = tuple(Term(int(j), tuple(names.index(x) for x in s.split("+")))
                  for j, s in zip(msg.compliance_term_joints, msg.compliance_term_masses,
                                  strict=True))
    sigma = np.array(msg.compliance_sigmas, dtype=float)
    g = msg.compliance_gravity
    return Compliance(source="masses" if msg.compliance_source == "masses" else "geometry",
                      gravity=np.array([g.x, g.y, g.z]), masses=masses, terms=terms,
                      reference=np.array([[t.linear.x, t.linear.y, t.linear.z, t.angular.x,
                                           t.angular.y, t.angular.z]
                                          for t in msg.compliance_reference_twists]),
                      ratios=np.asarray(ratios, dtype=float), metres_per_unit=1.0,
                      coefficients=np.array(msg.compliance_coefficients, dtype=float),
                      sigma=None if np.all(np.isnan(sigma)) else sigma)


def msg_to_model(msg: CalibratedModel, template: Model) -> Model:
    """A CalibratedModel back as a Model in metres, with the joint types, limits and
    relations of ``template`` (the message carries only the numbers). Prismatic joint
    limits are converted to m; the tool and every length are taken from the message."""
    if tuple(msg.joint_names) != template.joint_names:
        raise ValueError(f"message joints {list(msg.joint_names)} differ from the model's "
                         f"{list(template.joint_names)}")
    scale = template.metres_per_unit
    joints = []
    for joint, twist, ratio in zip(template.joints, msg.twists, msg.reduction_ratios,
                                   strict=True):
        xi = np.array([twist.linear.x, twist.linear.y, twist.linear.z,
                       twist.angular.x, twist.angular.y, twist.angular.z])
        limits = joint.limits
        if joint.type == "prismatic" and limits is not None:
            limits = (limits[0] * scale, limits[1] * scale)
        joints.append(Joint(name=joint.name, type=joint.type, twist=xi, ratio=float(ratio),
                            limits=limits, screw_axis=joint.screw_axis))
    measurement = template.default_measurement()
    targets = tuple(Target(name, np.array([p.x, p.y, p.z]))
                    for name, p in zip(msg.target_names, msg.targets, strict=True))
    return Model(name=template.name, joints=tuple(joints), tool=pose_to_matrix(msg.tool),
                 length_unit="m", constraints=template.constraints,
                 calibrate_ratios=template.calibrate_ratios,
                 measurement=measurement.scaled(scale), targets=targets,
                 compliance=compliance_from_msg(msg, np.array(msg.reduction_ratios)))


def model_in_metres(model: Model) -> Model:
    """The same model with every length in m (for comparisons in SI)."""
    scale = model.metres_per_unit
    joints = []
    for joint in model.joints:
        limits = joint.limits
        if joint.type == "prismatic" and limits is not None:
            limits = (limits[0] * scale, limits[1] * scale)
        joints.append(Joint(name=joint.name, type=joint.type,
                            twist=twist_to_si(joint, scale), ratio=joint.ratio, limits=limits,
                            screw_axis=joint.screw_axis))
    tool = np.array(model.tool, dtype=float)
    tool[:3, 3] *= scale
    meas = model.default_measurement()
    return Model(name=model.name, joints=tuple(joints), tool=tool, length_unit="m",
                 constraints=model.constraints, calibrate_ratios=model.calibrate_ratios,
                 measurement=meas.scaled(scale),
                 extra=dict(model.extra),
                 targets=tuple(replace(t, position=np.asarray(t.position) * scale)
                               for t in model.targets),
                 compliance=None if model.compliance is None else model.compliance.in_metres())


def empty_plan_result() -> Any:
    """A ``RunPlan`` result with every error NaN (not measured)."""
    from poe_calibration_msgs.action import RunPlan

    result = RunPlan.Result()
    for name in ("calibration", "verification"):
        for what in ("position", "orientation"):
            for when in ("before", "after"):
                setattr(result, f"{name}_rms_{what}_{when}", math.nan)
    return result


def plan_errors(result: Any, name: str, nominal: Model, calibrated: Model,
                samples: Samples) -> None:
    """Set ``result``'s ``<name>_rms_{position,orientation}_{before,after}`` (m, rad):
    the nominal and the calibrated model's RMS errors on ``samples`` (none: left NaN)."""
    from poe_calibration.core.analysis.metrics import evaluate

    if not len(samples):
        return
    for when, model in (("before", nominal), ("after", calibrated)):
        e = evaluate(model, samples)
        setattr(result, f"{name}_rms_position_{when}", e.rms_position * nominal.metres_per_unit)
        setattr(result, f"{name}_rms_orientation_{when}", e.rms_orientation)
