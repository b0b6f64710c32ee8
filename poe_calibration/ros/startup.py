"""What the calibration node opens before it spins: the robot description (waited for on
its latched topic), the nominal model, the planned poses, the sample log and the bag
recorder.

Each refusal is a :class:`ConfigError` naming the parameter, as the node reports it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String

from poe_calibration.errors import BagError, ConfigError, PoeCalibrationError
from poe_calibration.io.sample_log import SampleLog
from poe_calibration.ros import parameters as params

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from poe_calibration.core.model.model import Model
    from poe_calibration.io.bag_writer import BagRecorder
    from poe_calibration.ros.parameters import Settings


def wait_for_description(node: Node, s: Settings) -> str:
    """The URDF of the latched ``robot_description_topic`` (robot_state_publisher's
    QoS: reliable, transient local), waited for up to ``robot_description_timeout``
    s on an executor of its own before the node is spun."""
    received: list[str] = []
    latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    def take(msg: String) -> None:
        received.append(msg.data)

    sub = node.create_subscription(String, s.robot_description_topic, take, latched)
    topic = sub.topic_name
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        node.get_logger().info(f"waiting for the robot description on {topic}")
        # a timeout, not a stamp: the steady clock (sim time may not run yet)
        deadline = time.monotonic() + s.robot_description_timeout
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.5)
        node.destroy_subscription(sub)
    if not received:
        raise ConfigError(f"parameter 'robot_description_topic': no message on {topic} "
                          f"within {s.robot_description_timeout:g} s (is "
                          "robot_state_publisher running, in this namespace?)")
    return received[-1]


def open_log(s: Settings, model: Model, targets: Sequence[str] | None,
             info: Callable[[str], object]) -> SampleLog:
    """The session's sample log; without ``resume`` an old one is archived first."""
    path = s.sample_log or params.session_folder(
        s.session_name or model.name) / "samples.csv"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        log = SampleLog(path, model.joint_names, model.length_unit,
                        target_names=targets)
        if not s.resume and len(log.load()):
            archived = log.rotate()
            info(f"resume is false: the old log is kept as {archived}")
    except (OSError, PoeCalibrationError) as exc:
        raise ConfigError(f"parameter 'sample_log' ({path}): {exc}") from exc
    return log


def open_recorder(s: Settings) -> BagRecorder | None:
    """The bag recorder of ``record_bag`` (None when unset); never overwrites a bag."""
    if s.record_bag is None:
        return None
    from poe_calibration.io.bag_writer import BagRecorder

    try:
        return BagRecorder(s.record_bag)
    except BagError as exc:
        raise ConfigError(f"parameter 'record_bag': {exc}") from exc


def read_plan(path: Path, model: Model) -> NDArray[np.float64]:
    """The poses (m, n; model units) of the POSES.csv ``planned_poses`` names."""
    from poe_calibration.io.poses_csv import read_poses_csv

    try:
        return read_poses_csv(path, model.joint_names)
    except PoeCalibrationError as exc:
        raise ConfigError(f"parameter 'planned_poses': {exc}") from exc


def load_nominal(settings: Settings) -> Model:
    """The nominal model: a MODEL.yaml, a URDF file, or the robot_description text."""
    path = settings.model_path
    name = "model" if path is not None else "robot_description"
    try:
        if path is not None and path.suffix != ".urdf":
            from poe_calibration.io.model_yaml import load_model

            return load_model(path)
        from poe_calibration.io.urdf import model_from_urdf

        source = path if path is not None else settings.robot_description
        return model_from_urdf(source, settings.base_link, settings.tip_link,
                               source=str(source) if isinstance(source, Path)
                               else "robot_description")
    except PoeCalibrationError as exc:
        raise ConfigError(f"parameter '{name}': {exc}") from exc
