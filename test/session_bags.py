"""Simulated calibration sessions written as rosbag2 MCAP bags: the writer of the
bundled bags (bags/make_bags.py), the tests' mistaken and edge-case bags and the replay
benchmark's.

Each bag (``metadata.yaml`` + ``.mcap``, zstd-compressed chunks, written with rosbags'
own Writer) records a simple simulated session:

* the robot moves between random joint targets (within 90 % of the joint limits) with a
  smooth cosine profile and dwells at each one;
* ``/joint_states`` (sensor_msgs/JointState) at ``joint_rate`` Hz: the true joint
  coordinates as the controller reports them (motor side when the model has ratios),
  noise-free, SI units (rad; m for prismatic joints);
* ``/tracker/pose`` (geometry_msgs/PoseStamped) at ``pose_rate`` Hz: the true model's
  tool pose in the tracker frame, in m, with Gaussian noise (0.02 mm per position
  coordinate, 0.0002 rad per rotation axis, applied as ``R exp([w])``), stamped on a
  tracker clock that may be offset from the robot clock (``clock_offset``: tracker stamp
  = robot time + offset);
* log times (the receive times) are the true times plus a small transport latency.

Everything is deterministic for a given seed.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
START_TIME = 1_767_225_600.0  # 2026-01-01T00:00:00Z, robot clock (s)


@dataclass(frozen=True)
class SimSpec:
    """What to simulate.

    Attributes:
        dwells: number of dwell poses (one calibration sample each).
        seed: random seed (targets and noise).
        joint_rate, pose_rate: stream rates (Hz).
        move, dwell: durations (s) of each move and each dwell.
        sigma_position: tool position noise per coordinate (m).
        sigma_orientation: tool orientation noise per rotation axis (rad).
        clock_offset: tracker clock minus robot clock (s).
        joint_topic, pose_topic: topic names.
        extra_joints: joint names the message carries besides the model's (value 0).
        drop_joints: model joints left out of the messages (for error tests).
        latency: (joint, pose) transport latency (s) added to form the log times.
        limit_fraction: targets lie within this fraction of each joint's range.
    """

    dwells: int = 60
    seed: int = 1
    joint_rate: float = 100.0
    pose_rate: float = 50.0
    move: float = 1.0
    dwell: float = 1.0
    sigma_position: float = 2e-5
    sigma_orientation: float = 2e-4
    clock_offset: float = 0.0
    joint_topic: str = "/joint_states"
    pose_topic: str = "/tracker/pose"
    extra_joints: tuple[str, ...] = ()
    drop_joints: tuple[str, ...] = ()
    latency: tuple[float, float] = (0.002, 0.004)
    limit_fraction: float = 0.9
    frame_ids: tuple[str, str] = field(default=("base_link", "tracker"))


@dataclass(frozen=True)
class SimMessage:
    """One simulated message: topic, log time (ns), message type and raw CDR bytes."""

    topic: str
    log_time_ns: int
    msgtype: str
    data: bytes


def targets(model: Model, spec: SimSpec) -> NDArray[np.float64]:
    """The dwell joint coordinates (dwells, n), deterministic in ``spec.seed``."""
    rng = np.random.default_rng(spec.seed)
    lo = np.array([j.limits[0] if j.limits else -np.pi for j in model.joints])
    hi = np.array([j.limits[1] if j.limits else np.pi for j in model.joints])
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * spec.limit_fraction
    return mid + half * (2 * rng.random((spec.dwells, model.n)) - 1)


def trajectory(goals: NDArray[np.float64], spec: SimSpec,
               t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Joint coordinates at times ``t`` (s from the start): dwell, move, dwell, ...

    The session starts with a dwell at the first goal; each later goal is reached by a
    cosine-profile move of ``spec.move`` s followed by a dwell of ``spec.dwell`` s.
    """
    period = spec.move + spec.dwell
    # segment k >= 1 is move from goal k-1 to goal k during [dwell + (k-1) period, ...]
    shifted = t - spec.dwell
    k = np.clip(np.floor(shifted / period).astype(int) + 1, 0, len(goals) - 1)
    phase = shifted - (k - 1) * period
    s = np.clip(phase / spec.move, 0.0, 1.0)
    s = np.where(shifted < 0, 1.0, s)
    blend = 0.5 - 0.5 * np.cos(np.pi * s)
    prev = goals[np.maximum(k - 1, 0)]
    return prev + (goals[k] - prev) * blend[:, None]


def duration(spec: SimSpec) -> float:
    """Length of the simulated session (s)."""
    return spec.dwell + (spec.dwells - 1) * (spec.move + spec.dwell)


def _stamp(t: float) -> tuple[int, int]:
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def _header(t: float, frame_id: str) -> object:
    sec, nanosec = _stamp(t)
    time_type = TYPESTORE.types["builtin_interfaces/msg/Time"]
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=time_type(sec=sec, nanosec=nanosec),
                                                  frame_id=frame_id)


def joint_messages(model: Model, spec: SimSpec,
                   goals: NDArray[np.float64]) -> Iterator[SimMessage]:
    """The joint-state stream, in time order."""
    cls = TYPESTORE.types[JOINT_STATE]
    t = np.arange(0.0, duration(spec), 1.0 / spec.joint_rate)
    theta = trajectory(goals, spec, t)
    scale = np.array([model.metres_per_unit if j.type == "prismatic" else 1.0
                      for j in model.joints])
    si = theta * scale
    keep = [k for k, name in enumerate(model.joint_names) if name not in spec.drop_joints]
    names = [model.joint_names[k] for k in keep] + list(spec.extra_joints)
    values = np.concatenate([si[:, keep], np.zeros((len(t), len(spec.extra_joints)))], axis=1)
    empty = np.zeros(0)
    for time, row in zip(t, values, strict=True):
        stamp = START_TIME + time
        msg = cls(header=_header(stamp, spec.frame_ids[0]), name=names,
                  position=np.ascontiguousarray(row), velocity=empty, effort=empty)
        data = bytes(TYPESTORE.serialize_cdr(msg, JOINT_STATE))
        yield SimMessage(spec.joint_topic, round((stamp + spec.latency[0]) * 1e9), JOINT_STATE,
                         data)


def pose_messages(model: Model, spec: SimSpec,
                  goals: NDArray[np.float64]) -> Iterator[SimMessage]:
    """The tracker stream (noisy true tool poses, m), in time order."""
    rng = np.random.default_rng(spec.seed + 1_000_003)
    types = TYPESTORE.types
    t = np.arange(0.0, duration(spec), 1.0 / spec.pose_rate)
    poses = Chain.from_model(model).forward(trajectory(goals, spec, t))
    position = poses[:, :3, 3] * model.metres_per_unit
    position = position + rng.normal(0.0, spec.sigma_position, position.shape)
    noise = Rotation.from_rotvec(rng.normal(0.0, spec.sigma_orientation, (len(t), 3)))
    quat = (Rotation.from_matrix(poses[:, :3, :3]) * noise).as_quat()
    for time, p, q in zip(t, position, quat, strict=True):
        true_time = START_TIME + time
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
        msg = types[POSE_STAMPED](header=_header(true_time + spec.clock_offset,
                                                 spec.frame_ids[1]), pose=pose)
        data = bytes(TYPESTORE.serialize_cdr(msg, POSE_STAMPED))
        yield SimMessage(spec.pose_topic, round((true_time + spec.latency[1]) * 1e9),
                         POSE_STAMPED, data)


def simulate(model: Model, spec: SimSpec) -> Iterator[SimMessage]:
    """Both streams merged in log-time order."""
    goals = targets(model, spec)
    yield from heapq.merge(joint_messages(model, spec, goals), pose_messages(model, spec, goals),
                           key=lambda m: m.log_time_ns)


def write_bag(path: str | Path, model: Model, spec: SimSpec, *, compress: bool = True) -> int:
    """Write the simulated session as a rosbag2 MCAP bag at ``path`` (a new folder).

    Returns the number of messages written.
    """
    path = Path(path)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    count = 0
    with writer:
        conns = {spec.joint_topic: writer.add_connection(spec.joint_topic, JOINT_STATE,
                                                         typestore=TYPESTORE),
                 spec.pose_topic: writer.add_connection(spec.pose_topic, POSE_STAMPED,
                                                        typestore=TYPESTORE)}
        for msg in simulate(model, spec):
            writer.write(conns[msg.topic], msg.log_time_ns, msg.data)
            count += 1
    return count


BUNDLED: dict[str, tuple[str, SimSpec]] = {
    "paper_6dof_session": ("config/paper_6dof/strict.yaml",
                           SimSpec(dwells=60, seed=6, joint_rate=100.0, pose_rate=50.0)),
    "paper_scara_session": ("config/paper_scara/strict.yaml",
                            SimSpec(dwells=40, seed=4, joint_rate=100.0, pose_rate=100.0)),
}
