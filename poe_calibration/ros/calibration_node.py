"""The calibration node (``calibration_node``, node name ``poe_calibration``).

The ROS layer only converts messages and wires callbacks: the capture rule lives in
:mod:`poe_calibration.session`, identification in :mod:`poe_calibration.core`, files in
:mod:`poe_calibration.io`. ROS input and output are SI (REP 103); lengths are converted
to the model's unit at the edge (:mod:`.conversions` and the session's length scale).

Threads (a lock guards the session between them):

- ``~/capture``, ``~/reset``, the parameter services and the status timer run on one
  :class:`SingleThreadedExecutor` (measured here: rclpy Jazzy's multi-threaded executor
  delivered subscription callbacks seconds late).
- The two stream subscriptions are drained in batches by a pump thread every
  ``STREAM_POLL_S`` (they sit in a callback group the executor never runs). rclpy's
  executor costs about 0.3 ms of Python per message: at 1 kHz JointState + 250 Hz
  PoseStamped that alone took 35-48 % of a core here; batch draining takes about 10 %.
  ``~/capture`` drains the queues first, so a capture always holds the newest data.
- ``~/identify`` is served by a second, internal node (``<name>_identify``, same
  namespace, the service named after the main node) spun by its own executor in a
  worker thread, so a long identification never delays the streams or ``~/capture``.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, PoseStamped
from poe_calibration_msgs.msg import CalibratedModel, CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle, InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from poe_calibration.core.frames import apply_frames, estimate_frames
from poe_calibration.core.identifiability import rank_of
from poe_calibration.core.identify import (
    METHODS,
    WEIGHTINGS,
    Options,
    Result,
    identify,
    needed_samples,
    poorly_excited,
)
from poe_calibration.core.model import Model
from poe_calibration.core.planning import NextBestPose, candidates_within_limits
from poe_calibration.core.samples import Samples
from poe_calibration.errors import BagError, InsufficientDataError, PoeCalibrationError
from poe_calibration.io.bag_writer import BagRecorder
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.result import save_result
from poe_calibration.io.samples_csv import SampleLog
from poe_calibration.io.urdf import model_from_urdf
from poe_calibration.ros.conversions import model_to_msg, point_fields, pose_fields
from poe_calibration.session import REJECTION_REASONS, CalibrationSession, SessionConfig
from poe_calibration.session.collector import CapturedSample

NODE_NAME = "poe_calibration"
RESULT_NAME = "RESULT.yaml"
EXIT_BAD_CONFIG = 2
WARN_THROTTLE_S = 2.0
RANK_PROBE = 2000  # rank of the first samples; the whole set only if they fall short
STREAM_POLL_S = 0.005  # pump period: at 1 kHz about 5 messages a batch (queue depth 100)
STREAM_DEPTH = 100
PLAN_CHUNK = 1000  # samples linearised per status tick for the next pose (about 20 ms)

_DEFAULTS = SessionConfig()  # class defaults; pose tolerances come from for_model
_STR, _BOOL = ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_BOOL
_DBL, _INT = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER

# name: (default, type, description)
PARAMETERS: dict[str, tuple[Any, int, str]] = {
    "model": ("", _STR, "Path of the nominal MODEL.yaml (or a .urdf); required unless "
                        "robot_description is given."),
    "robot_description": ("", _STR, "The robot's URDF as XML text (the usual ROS parameter), "
                                    "used when model is empty; needs base_link, tip_link."),
    "base_link": ("", _STR, "URDF: the chain's base link (model from a URDF)."),
    "tip_link": ("", _STR, "URDF: the chain's tip (tool) link (model from a URDF)."),
    "joint_state_topic": ("/joint_states", _STR, "sensor_msgs/JointState topic."),
    "pose_topic": ("/tracker/pose", _STR,
                   "geometry_msgs/PoseStamped topic of the tool pose in the tracker frame."),
    "point_topic": ("", _STR, "geometry_msgs/PointStamped topic of target points (m; the "
                              "target named in header.frame_id): point mode instead of "
                              "poses. Empty: off. pose_topic must then be left at its "
                              "default or empty."),
    "point_target": ("", _STR, "Target assumed for a point whose frame_id is not a model "
                               "target name (empty: such points are rejected)."),
    "method": ("free", _STR, "Identification method: free | constrained | projection."),
    "weighting": ("whiten", _STR, "Residual weighting: whiten | none."),
    "auto_capture": (True, _BOOL, "Capture a sample automatically at every still dwell."),
    "window": (_DEFAULTS.window, _DBL, "Stillness window (s); a sample averages it."),
    "joint_still_tol": (_DEFAULTS.joint_still_tol, _DBL,
                        "Largest joint spread over the window to be still (rad, or m)."),
    "pose_still_tol_position": (0.0, _DBL, "Largest tool position spread over the window "
                                           "(m); 0: from the model's measurement noise."),
    "pose_still_tol_orientation": (0.0, _DBL, "Largest tool orientation spread over the "
                                              "window (rad); 0: from the model's noise."),
    "max_time_offset": (_DEFAULTS.max_time_offset, _DBL,
                        "How far apart joint and pose data may be in a window (s)."),
    "max_gap": (_DEFAULTS.max_gap, _DBL, "Longest hole in a stream inside the window (s)."),
    "time_offset": (0.0, _DBL, "Seconds added to tracker stamps to put them on the joint "
                               "clock."),
    "sample_log": ("poe_calibration_session/samples.csv", _STR,
                   "Sample CSV log (fsync'd per sample); RESULT.yaml is written beside it."),
    "resume": (True, _BOOL, "Reload the samples already in sample_log; false archives the "
                            "old log (never deleted) and starts empty."),
    "sigma_position": (0.0, _DBL, "Position noise for the weighting (m); 0: the model's."),
    "sigma_orientation": (0.0, _DBL, "Orientation noise for the weighting (rad); 0: the "
                                     "model's."),
    "min_samples": (0, _INT, "Fewest samples ~/identify accepts; 0: max(ceil(p/6), 2n)."),
    "estimate_frames": (False, _BOOL, "Before identifying, estimate the tracker<-base and "
                                      "tool transforms in closed form (AX = YB; full poses "
                                      "only): for a nominal model in the robot's base frame."),
    "status_period": (1.0, _DBL, "Period of ~/status (s)."),
    "next_pose_candidates": (500, _INT, "Candidates (random within the joint limits, "
                                        "made once) for the next best pose in ~/status; "
                                        "0: off."),
    "next_pose_seed": (0, _INT, "Seed of the next-pose candidates."),
    "next_pose_period": (2.0, _DBL, "Least time between next-pose updates (s)."),
    "record_bag": ("", _STR, "If set, also record the raw streams received into this "
                             "rosbag2 MCAP bag (a new folder, or a .mcap file); closed on "
                             "shutdown, readable by `poe-calibrate replay`."),
}
_TYPE_NAMES = {_STR: "a string", _BOOL: "a boolean", _DBL: "a double (e.g. 1.0)",
               _INT: "an integer"}


class ConfigError(Exception):
    """A parameter or a file named by one is unusable; the message names it."""


@dataclass(frozen=True)
class Settings:
    """The validated parameters."""

    model_path: Path | None
    robot_description: str
    base_link: str
    tip_link: str
    joint_state_topic: str
    pose_topic: str
    point_topic: str
    point_target: str
    method: str
    weighting: str
    session: dict[str, Any]  # SessionConfig.for_model overrides (None: the model's)
    time_offset: float
    sample_log: Path
    resume: bool
    sigma_position: float
    sigma_orientation: float
    min_samples: int
    estimate_frames: bool
    status_period: float
    record_bag: Path | None = None
    next_pose_candidates: int = 0
    next_pose_seed: int = 0
    next_pose_period: float = 2.0


def declare_parameters(node: Node) -> dict[str, Any]:
    """Declare every parameter with its type and description; the values given.

    Raises:
        ConfigError: a value of the wrong type (names the parameter and the type).
    """
    values: dict[str, Any] = {}
    for name, (default, kind, text) in PARAMETERS.items():
        descriptor = ParameterDescriptor(name=name, type=kind, description=text)
        try:
            values[name] = node.declare_parameter(name, default, descriptor).value
        except InvalidParameterTypeException as exc:
            raise ConfigError(f"parameter '{name}' must be {_TYPE_NAMES[kind]}: {exc}") from None
    return values


def _positive(values: dict[str, Any], name: str) -> float:
    value = float(values[name])
    if not (value > 0 and math.isfinite(value)):
        raise ConfigError(f"parameter '{name}' must be a positive finite number, got {value!r}")
    return value


def load_nominal(settings: Settings) -> Model:
    """The nominal model: a MODEL.yaml, a URDF file, or the robot_description text."""
    try:
        path = settings.model_path
        if path is not None and path.suffix != ".urdf":
            return load_model(path)
        source = path if path is not None else settings.robot_description
        return model_from_urdf(source, settings.base_link, settings.tip_link,
                               source=str(path) if path else "robot_description")
    except PoeCalibrationError as exc:
        name = "model" if settings.model_path is not None else "robot_description"
        raise ConfigError(f"parameter '{name}': {exc}") from None


def validate(values: dict[str, Any]) -> Settings:
    """Check the declared values; ConfigError names the first bad parameter."""
    if not values["model"] and not values["robot_description"]:
        raise ConfigError("parameter 'model' is required: the path of the nominal MODEL.yaml "
                          "(--ros-args -p model:=path/to/MODEL.yaml), or give the URDF as "
                          "robot_description with base_link and tip_link")
    urdf = (bool(values["robot_description"]) and not values["model"]) or str(
        values["model"]).endswith(".urdf")
    if urdf and not (values["base_link"] and values["tip_link"]):
        raise ConfigError("parameters 'base_link' and 'tip_link' are required to take the "
                          "model from a URDF")
    for name, allowed in (("method", METHODS), ("weighting", WEIGHTINGS)):
        if values[name] not in allowed:
            raise ConfigError(f"parameter '{name}' must be one of {', '.join(allowed)}, got "
                              f"{values[name]!r}")
    for name in ("joint_state_topic", "sample_log"):
        if not values[name]:
            raise ConfigError(f"parameter '{name}' must not be empty")
    default_pose_topic = PARAMETERS["pose_topic"][0]
    if values["point_topic"] and values["pose_topic"] not in ("", default_pose_topic):
        raise ConfigError(f"parameters 'pose_topic' ({values['pose_topic']}) and "
                          f"'point_topic' ({values['point_topic']}) are both set: the node "
                          "takes either tool poses or target points; leave pose_topic at "
                          "its default (or empty) for point mode")
    if not values["point_topic"] and not values["pose_topic"]:
        raise ConfigError("parameter 'pose_topic' must not be empty (or set 'point_topic' "
                          "for target points)")
    if values["point_target"] and not values["point_topic"]:
        raise ConfigError("parameter 'point_target' needs 'point_topic' (point mode)")
    positive = {name: _positive(values, name) for name in (
        "window", "joint_still_tol", "max_gap", "status_period", "next_pose_period")}
    for name in ("max_time_offset", "time_offset", "sigma_position", "sigma_orientation"):
        if not math.isfinite(values[name]):
            raise ConfigError(f"parameter '{name}' must be finite, got {values[name]!r}")
    for name in ("sigma_position", "sigma_orientation", "min_samples", "next_pose_candidates",
                 "pose_still_tol_position", "pose_still_tol_orientation"):
        if values[name] < 0:
            raise ConfigError(f"parameter '{name}' must be >= 0 (0: default), got "
                              f"{values[name]!r}")
    if not 0 <= values["max_time_offset"] < positive["window"]:
        raise ConfigError(f"parameter 'max_time_offset' must be in [0, window="
                          f"{positive['window']}), got {values['max_time_offset']!r}")
    session = {"window": positive["window"], "joint_still_tol": positive["joint_still_tol"],
               "pose_still_tol_position": values["pose_still_tol_position"] or None,
               "pose_still_tol_orientation": values["pose_still_tol_orientation"] or None,
               "max_time_offset": float(values["max_time_offset"]),
               "max_gap": positive["max_gap"], "auto_capture": bool(values["auto_capture"])}
    return Settings(model_path=Path(values["model"]) if values["model"] else None,
                    robot_description=values["robot_description"],
                    base_link=values["base_link"], tip_link=values["tip_link"],
                    joint_state_topic=values["joint_state_topic"],
                    pose_topic="" if values["point_topic"] else values["pose_topic"],
                    point_topic=values["point_topic"], point_target=values["point_target"],
                    method=values["method"],
                    weighting=values["weighting"], session=session,
                    time_offset=float(values["time_offset"]),
                    sample_log=Path(values["sample_log"]), resume=bool(values["resume"]),
                    sigma_position=float(values["sigma_position"]),
                    sigma_orientation=float(values["sigma_orientation"]),
                    min_samples=int(values["min_samples"]),
                    estimate_frames=bool(values["estimate_frames"]),
                    status_period=positive["status_period"],
                    record_bag=Path(values["record_bag"]) if values["record_bag"] else None,
                    next_pose_candidates=int(values["next_pose_candidates"]),
                    next_pose_seed=int(values["next_pose_seed"]),
                    next_pose_period=positive["next_pose_period"])


def target_names(settings: Settings, model: Model) -> tuple[str, ...] | None:
    """The model's target names in point mode (None in pose mode), checked."""
    if not settings.point_topic:
        return None
    names = tuple(t.name for t in model.targets)
    if not names:
        raise ConfigError(f"parameter 'point_topic': the model {model.name} has no targets "
                          "(add a targets section to the MODEL.yaml)")
    if settings.point_target and settings.point_target not in names:
        raise ConfigError(f"parameter 'point_target': {settings.point_target!r} is not a "
                          f"target of the model ({', '.join(names)})")
    return names


def open_log(settings: Settings, model: Model) -> SampleLog:
    """The session's sample log; without ``resume`` an old one is archived first."""
    path = settings.sample_log
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        log = SampleLog(path, model.joint_names, model.length_unit,
                        target_names=target_names(settings, model))
        if not settings.resume and len(log.load()):
            log.rotate()
    except (OSError, PoeCalibrationError) as exc:
        raise ConfigError(f"parameter 'sample_log' ({path}): {exc}") from None
    return log


def open_recorder(settings: Settings) -> BagRecorder | None:
    """The bag recorder of ``record_bag`` (None when unset); never overwrites a bag."""
    if settings.record_bag is None:
        return None
    try:
        return BagRecorder(settings.record_bag)
    except BagError as exc:
        raise ConfigError(f"parameter 'record_bag': {exc}") from None


def recording(recorder: BagRecorder, topic: str, msg_type: Any,
              handler: Callable[[Any, int], None]) -> Callable[[bytes], None]:
    """A raw-subscription handler: record the CDR bytes as received, then hand the
    deserialised message and its log time (the receive time, ns) to ``handler`` (the
    bytes are never re-serialised)."""
    def handle(raw: bytes) -> None:
        received_ns = recorder.record(topic, raw)
        handler(deserialize_message(raw, msg_type), received_ns)
    return handle


def write_result(path: Path, result: Result, source: str) -> None:
    """RESULT.yaml, written to a temporary name and renamed (readers never see half)."""
    tmp = path.with_name(f".{path.name}.tmp")
    save_result(tmp, result, source=source)
    os.replace(tmp, path)


class PolledGroup(CallbackGroup):
    """A callback group the executor never runs: :class:`StreamPump` takes its messages."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class StreamPump:
    """Drains subscriptions in batches from a plain thread (see the module docstring)."""

    def __init__(self, period: float, logger: Any) -> None:
        self.period = period
        self.logger = logger
        self._subs: list[tuple[Subscription, Callable[[Any], None]]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="streams", daemon=True)

    def add(self, sub: Subscription, handler: Callable[[Any], None]) -> None:
        """Hand every message of ``sub`` to ``handler`` (call before :meth:`start`)."""
        self._subs.append((sub, handler))

    def drain(self) -> int:
        """Take and handle every queued message now; returns how many."""
        count = 0
        with self._lock:
            for sub, handler in self._subs:
                with sub.handle:
                    while True:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        if taken is None:
                            break
                        handler(taken[0])
                        count += 1
        return count

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Stop and join the pump thread. No timeout: main() closes the sample log and
        the bag recorder next, which the thread must not be writing to (a drain is
        bounded: non-blocking takes of at most the queue depth)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self.drain()
            except InvalidHandle:  # shutting down
                return
            except Exception as exc:  # a bug in a handler must not stop the streams
                self.logger.error(f"stream handler failed: {exc!r}",
                                  throttle_duration_sec=WARN_THROTTLE_S)


class CalibrationNode(Node):
    """Streams → session → samples → identification → CalibratedModel."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._lock = threading.Lock()
        self._identifying = False
        self._last_message = "starting"
        self._frame_id = ""
        self._rank_cache: tuple[int, int, int] | None = None  # (generation, samples, rank)
        self._generation = 0
        self._parameters: dict[str, int] = {}
        self.identify_node: Node | None = None
        self.recorder: BagRecorder | None = None
        self.settings = validate(declare_parameters(self))
        self.model = load_nominal(self.settings)
        self._scale = self.model.metres_per_unit
        self.targets = target_names(self.settings, self.model)
        self.log = open_log(self.settings, self.model)
        try:
            config = SessionConfig.for_model(self.model, **self.settings.session)
        except PoeCalibrationError as exc:
            raise ConfigError(f"stillness parameters: {exc}") from None
        self.session_config = config
        try:
            self.session = CalibrationSession(self.model.joint_names, config, log=self.log,
                                              on_sample=self._on_sample,
                                              on_clock_jump=self._on_clock_jump,
                                              targets=self.targets,
                                              point_target=self.settings.point_target)
        except PoeCalibrationError as exc:
            raise ConfigError(f"parameter 'sample_log' ({self.log.path}): {exc}") from None
        self.session.time_offset = self.settings.time_offset
        self.result_path = self.log.path.parent / RESULT_NAME
        self.recorder = open_recorder(self.settings)
        self.planner = self._make_planner()
        self._plan_generation = 0
        self._plan_due = 0.0
        self._next_pose: tuple[list[float], float, int] = ([], 0.0, 0)
        self._wire()
        resumed = len(self.session.buffer)
        self._last_message = (f"resumed {resumed} samples from {self.log.path}" if resumed
                              else f"logging samples to {self.log.path}")
        self.get_logger().info(
            f"model {self.model.name} ({self.model.n} joints, {self.model.length_unit}); "
            f"still below {config.pose_still_tol_position:.3g} m / "
            f"{config.pose_still_tol_orientation:.3g} rad over {config.window:g} s; "
            f"{self._last_message}"
            + (f"; recording to {self.recorder.path}" if self.recorder else ""))

    def _make_planner(self) -> NextBestPose | None:
        count = self.settings.next_pose_candidates
        if not count or self.targets is not None:  # candidates are full poses
            return None
        candidates = candidates_within_limits(self.model, count, self.settings.next_pose_seed)
        return NextBestPose(self.model, candidates, self.settings.method)

    # -- wiring -------------------------------------------------------------------------

    def _wire(self) -> None:
        s = self.settings
        stream_qos = QoSProfile(depth=STREAM_DEPTH,
                                reliability=QoSReliabilityPolicy.BEST_EFFORT,
                                durability=QoSDurabilityPolicy.VOLATILE)
        latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                             durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        polled = PolledGroup()
        self.pump = StreamPump(STREAM_POLL_S, self.get_logger())
        raw = self.recorder is not None
        measured = ((PointStamped, s.point_topic, self._on_point) if self.targets is not None
                    else (PoseStamped, s.pose_topic, self._on_pose))
        for msg_type, topic, handler in ((JointState, s.joint_state_topic, self._on_joint_state),
                                         measured):
            sub = self.create_subscription(msg_type, topic, handler, stream_qos,
                                           callback_group=polled, raw=raw)
            if self.recorder is not None:
                self.recorder.add_topic(sub.topic_name, _type_name(msg_type))
                handler = recording(self.recorder, sub.topic_name, msg_type, handler)
            self.pump.add(sub, handler)
        self.create_service(Trigger, "~/capture", self._on_capture)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.model_pub = self.create_publisher(CalibratedModel, "~/calibrated_model", latched)
        self.status_pub = self.create_publisher(CalibrationStatus, "~/status", 10)
        self.create_timer(s.status_period, self.publish_status)
        # ~/identify lives on an internal node with its own executor (see module doc);
        # it ignores the command-line arguments so that `-r __node:=x` renames only us.
        self.identify_node = rclpy.create_node(
            f"{self.get_name()}_identify", namespace=self.get_namespace(),
            context=self.context, use_global_arguments=False,
            start_parameter_services=False)
        self.identify_node.create_service(Identify, self.resolve_service_name("~/identify"),
                                          self._on_identify)

    # -- streams ------------------------------------------------------------------------

    # Each message goes to the session with its own fields and receive time (the session
    # applies the stamp and target rules: poe_calibration.session.messages).

    def _on_joint_state(self, msg: JointState, received_ns: int | None = None) -> None:
        self._feed("joint state", received_ns, self.session.receive_joint_state,
                   msg.header.stamp, msg.name, msg.position)

    def _on_pose(self, msg: PoseStamped, received_ns: int | None = None) -> None:
        self._frame_id = msg.header.frame_id
        self._feed("pose", received_ns, self.session.receive_pose, msg.header.stamp,
                   *pose_fields(msg)[1:])

    def _on_point(self, msg: PointStamped, received_ns: int | None = None) -> None:
        self._feed(f"point ({msg.header.frame_id!r})", received_ns, self.session.receive_point,
                   msg.header.stamp, *point_fields(msg)[1:])

    def _feed(self, stream: str, received_ns: int | None, receive: Callable[..., str | None],
              stamp: Any, *fields: Any) -> None:
        """``receive(sec, nanosec, received_ns, *fields)`` under the lock; a message taken
        without a recorder was received now (the wall clock, as the recorder's log time)."""
        received = time.time_ns() if received_ns is None else received_ns
        try:
            with self._lock:
                reason = receive(stamp.sec, stamp.nanosec, received, *fields)
        except (OSError, PoeCalibrationError) as exc:  # e.g. the log's disk is full
            self.get_logger().error(f"sample not stored: {exc}",
                                    throttle_duration_sec=WARN_THROTTLE_S)
            self._last_message = f"sample not stored: {exc}"
            return
        if reason is not None:
            self._reject(stream, reason)

    def _on_clock_jump(self, stream: str) -> None:
        self._last_message = f"{stream} stamps jumped back in time: buffered streams cleared"
        self.get_logger().warning(self._last_message)

    def _reject(self, stream: str, reason: str) -> None:
        counts = {k: v for k, v in self.session.status().rejected.items() if v}
        if reason == "unknown_target":
            reason += f": the model's targets are {', '.join(self.targets or ())}"
        self.get_logger().warning(
            f"dropped a {stream} message ({reason}); dropped so far: "
            + ", ".join(f"{k} {v}" for k, v in counts.items()),
            throttle_duration_sec=WARN_THROTTLE_S)

    def _on_sample(self, sample: CapturedSample) -> None:
        count = len(self.session.buffer)
        self._last_message = f"sample {count} captured"
        self.get_logger().info(f"sample {count} captured ({sample.n_joint_states} joint "
                               f"states, {sample.n_poses} poses averaged)")

    # -- services -----------------------------------------------------------------------

    def _on_capture(self, request: Trigger.Request,
                    response: Trigger.Response) -> Trigger.Response:
        try:
            self.pump.drain()  # the newest data first
            with self._lock:
                sample = self.session.capture_now()
                count = len(self.session.buffer)
        except (OSError, PoeCalibrationError) as exc:
            response.success, response.message = False, f"no sample captured: {exc}"
            return response
        theta = ", ".join(f"{x:.6g}" for x in sample.theta)
        response.success = True
        response.message = (f"sample {count} captured at stamp {sample.stamp:.6f}: "
                            f"joints [{theta}]")
        return response

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        try:
            with self._lock:
                archived = self.session.reset()
                self._generation += 1
        except (OSError, PoeCalibrationError) as exc:
            response.success, response.message = False, f"reset failed: {exc}"
            return response
        response.success = True
        response.message = f"buffer emptied; the previous log is kept as {archived}"
        self._last_message = response.message
        self.get_logger().info(response.message)
        return response

    def parameters(self, method: str) -> int:
        """Columns of the error basis of ``method`` (the rank a full data set gives)."""
        if method not in self._parameters:
            empty = self.session.samples(0, 0)  # position-only in point mode
            self._parameters[method] = rank_of(self.model, empty, method)[1]
        return self._parameters[method]

    def min_samples(self, parameters: int) -> int:
        """Fewest samples ~/identify accepts for ``parameters`` unknowns."""
        if self.settings.min_samples > 0:
            return self.settings.min_samples
        rows = 6 if self.targets is None else 3
        return max(needed_samples(parameters, rows), 2 * self.model.n)

    def _options(self, method: str) -> Options:
        s = self.settings
        return Options(method=method, weighting=s.weighting,  # type: ignore[arg-type]
                       sigma_position=s.sigma_position / self._scale or None,
                       sigma_orientation=s.sigma_orientation or None)

    def _start_model(self, samples: Samples) -> Model:
        """The nominal model, moved onto the estimated frames when asked (core.frames)."""
        if not self.settings.estimate_frames or samples.position_only:
            return self.model
        opt = self._options(self.settings.method)
        est = estimate_frames(self.model, samples, sigma_position=opt.sigma_position,
                              sigma_orientation=opt.sigma_orientation)
        self.get_logger().info(
            f"frames estimated: tracker<-base moved "
            f"{np.linalg.norm(est.base[:3, 3]) * self._scale:.4g} m; residual RMS "
            f"{est.before.rms_position * self._scale * 1e3:.4g} -> "
            f"{est.after.rms_position * self._scale * 1e3:.4g} mm")
        return apply_frames(self.model, est)

    def _on_identify(self, request: Identify.Request,
                     response: Identify.Response) -> Identify.Response:
        """Runs on the identify thread: the streams keep being processed meanwhile."""
        method = request.method or self.settings.method
        if method not in METHODS:
            response.success = False
            response.message = (f"unknown method {method!r}; expected one of "
                                f"{', '.join(METHODS)} (or empty for the node's parameter)")
            return response
        with self._lock:
            samples = self.session.samples()
        parameters = self.parameters(method)
        need = self.min_samples(parameters)
        if len(samples) < need:
            response.success = False
            response.message = (f"too few samples: have {len(samples)}, need at least {need} "
                                f"({need - len(samples)} more)")
            return response
        self._identifying = True
        self._last_message = f"identifying from {len(samples)} samples ({method})"
        started = time.monotonic()
        try:
            result = identify(self._start_model(samples), samples, self._options(method))
        except InsufficientDataError as exc:
            more = max(exc.needed - exc.have, 1)
            response.success = False
            response.message = f"{exc} ({more} more samples needed)"
            return response
        except PoeCalibrationError as exc:
            response.success, response.message = False, f"identification failed: {exc}"
            return response
        finally:
            self._identifying = False
        response.model = model_to_msg(result.model, result, frame_id=self._frame_id,
                                      stamp=self.get_clock().now().to_msg())
        summary = (f"{result.method}: {result.samples_used} samples, rank {result.rank}/"
                   f"{result.parameters}, {result.iterations} iterations, RMS position "
                   f"{result.before.rms_position * self._scale * 1e3:.4g} -> "
                   f"{result.after.rms_position * self._scale * 1e3:.4g} mm, orientation "
                   f"{result.before.rms_orientation:.3g} -> {result.after.rms_orientation:.3g}"
                   f" rad, {time.monotonic() - started:.2f} s")
        if not result.converged:
            response.success = False
            response.message = f"did not converge ({result.reason}): {summary}"
            return response
        try:
            write_result(self.result_path, result, str(self.log.path))
        except OSError as exc:
            response.success = False
            response.message = f"identified but {self.result_path} not written: {exc}"
            return response
        self.model_pub.publish(response.model)
        response.success = True
        response.message = f"{summary}; written to {self.result_path}"
        self._last_message = response.message
        self.get_logger().info(response.message)
        return response

    # -- status -------------------------------------------------------------------------

    def _rank(self, samples: Samples, parameters: int) -> int:
        """Rank of the buffered set, cheap: a full rank never drops while samples are
        only added, and a full-rank prefix means a full-rank set."""
        cache = self._rank_cache
        n = len(samples)
        if cache is not None and cache[0] == self._generation:
            if cache[1] == n or cache[2] == parameters:
                return cache[2]
        rank = rank_of(self.model, samples.subset(slice(0, RANK_PROBE)),
                       self.settings.method)[0]
        if rank < parameters and n > RANK_PROBE:
            rank = rank_of(self.model, samples, self.settings.method)[0]
        self._rank_cache = (self._generation, n, rank)
        return rank

    def build_status(self) -> CalibrationStatus:
        """The current CalibrationStatus."""
        with self._lock:
            status = self.session.status()
            samples = self.session.samples()
        parameters = self.parameters(self.settings.method)
        rank = self._rank(samples, parameters) if len(samples) else 0
        need = self.min_samples(parameters)
        needed = max(need - len(samples), 0)
        if rank < parameters:
            needed = max(needed, 1)
        msg = CalibrationStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self._frame_id
        msg.samples = status.samples
        msg.rank = rank
        msg.expected_rank = parameters
        msg.samples_needed = needed
        msg.joint_states = status.joint_states
        msg.poses = status.poses
        msg.rejected_reasons = list(REJECTION_REASONS)
        msg.rejected_counts = [int(status.rejected.get(k, 0)) for k in REJECTION_REASONS]
        msg.poorly_excited_joints = (poorly_excited(samples, self.model) if len(samples)
                                     else list(self.model.joint_names))
        msg.next_pose, msg.next_pose_gain, msg.next_pose_samples = self._next_pose
        msg.identifying = self._identifying
        msg.last_message = self._last_message
        return msg

    def update_next_pose(self) -> None:
        """Bring the next best pose up to date (status timer; bounded cost per call).

        At most every ``next_pose_period`` s: the samples added since the last update
        (at most ``PLAN_CHUNK`` per call, so a resumed log of many samples is taken over
        several ticks) are linearised at the nominal model and the candidates' gains
        evaluated. The session lock is held only to copy the new samples.
        """
        planner = self.planner
        now = time.monotonic()
        if planner is None or now < self._plan_due:
            return
        with self._lock:
            if self._plan_generation != self._generation:  # ~/reset: a new sample set
                planner.reset()
                self._plan_generation = self._generation
            have = len(self.session.buffer)
            new = self.session.samples(planner.samples, planner.samples + PLAN_CHUNK)
        planner.add(new)
        if planner.samples < have:
            return  # still catching up; the rest on the next ticks
        index, gain = planner.best()
        theta = planner.candidates[index] * np.array(
            [self._scale if j.type == "prismatic" else 1.0 for j in self.model.joints])
        self._next_pose = ([float(x) for x in theta], gain, planner.samples)
        self._plan_due = now + self.settings.next_pose_period

    def publish_status(self) -> None:
        """Timer callback: update the next pose if due, publish ~/status."""
        try:
            self.update_next_pose()
        except PoeCalibrationError as exc:
            self.get_logger().error(f"next pose not computed: {exc}",
                                    throttle_duration_sec=WARN_THROTTLE_S)
        self.status_pub.publish(self.build_status())


def main(args: list[str] | None = None) -> int:
    """Console script ``calibration_node``; exit code 2 on a bad parameter or file."""
    rclpy.init(args=args)
    node: CalibrationNode | None = None
    executor = SingleThreadedExecutor()
    identify_executor = SingleThreadedExecutor()
    worker: threading.Thread | None = None
    code = 0
    try:
        node = CalibrationNode()
        executor.add_node(node)
        assert node.identify_node is not None
        identify_executor.add_node(node.identify_node)
        worker = threading.Thread(target=_spin_quietly, args=(identify_executor,),
                                  name="identify", daemon=True)
        worker.start()
        node.pump.start()
        executor.spin()
    except ConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f"bad configuration: {exc}")
        code = EXIT_BAD_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        identify_executor.shutdown(timeout_sec=0.5)
        executor.shutdown(timeout_sec=0.5)
        if worker is not None:
            worker.join(timeout=1.0)
        if node is not None:
            node.pump.stop()
            if node.identify_node is not None:
                node.identify_node.destroy_node()
            node.log.close()
            if node.recorder is not None:
                node.recorder.close()
                node.get_logger().info(f"recorded {node.recorder.message_count} messages "
                                       f"to {node.recorder.path}")
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _type_name(msg_type: Any) -> str:
    """``pkg/msg/Name`` of a generated message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _spin_quietly(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


if __name__ == "__main__":
    sys.exit(main())
