"""The calibration node's parameters: one table, one validation, at start and at run time.

Every parameter is declared through rclpy with its type, a description, a range
(``FloatingPointRange`` / ``IntegerRange``, enforced by rclpy itself) and ``read_only``
for what cannot change while the node runs (the model, the topics, the files): ``ros2
param set`` refuses those with rclpy's reason. The others are checked together by
:func:`validate` (the same function the node runs at start) in the node's
set-parameters callback and take effect at once; a refused change names the parameter
and what is expected. ``config/calibration.params.yaml`` lists them all with their
defaults.

File parameters accept an absolute path, a path relative to the working directory, or
(the ROS convention for installed files) ``package://<package>/<path in its share
folder>``, resolved with ament_index_python.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from poe_calibration.core.choice.options import DEFAULTS
from poe_calibration.core.choice.options import METHOD_CHOICES as METHODS
from poe_calibration.core.fit.spec import NOISE_FRAME_CHOICES as NOISE_FRAMES
from poe_calibration.core.fit.spec import WEIGHTINGS
from poe_calibration.core.measurement.noise import NOISE_MODES
from poe_calibration.core.model.compliance import MODES as COMPLIANCE_MODES
from poe_calibration.errors import ConfigError, PoeCalibrationError
from poe_calibration.session.config import SessionConfig
from poe_calibration.session.messages import JOINT_STATE_TOPIC, POSE_TOPIC

if TYPE_CHECKING:
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node

    from poe_calibration.core.fit.spec import Weighting
    from poe_calibration.core.model.model import Model

# The choices and defaults of the fit are the core's (core.choice.options: importing it
# loads numpy, not scipy); the session's defaults are SessionConfig's field defaults.
SESSION_DEFAULTS = {f.name: f.default for f in fields(SessionConfig)}
_S = SESSION_DEFAULTS
DEFAULT_POSE_TOPIC = POSE_TOPIC
TRAJECTORY_ACTION = "/joint_trajectory_controller/follow_joint_trajectory"  # ros2_control's
PACKAGE_URL = "package://"
SESSIONS_FOLDER = "poe_calibration"  # under $ROS_HOME


@dataclass(frozen=True)
class Spec:
    """One parameter: default (its type is the parameter's), description, whether it is
    fixed for the node's life, and the inclusive range rclpy enforces (None: any)."""

    default: Any
    description: str
    read_only: bool = False
    range: tuple[float, float] | None = None
    expects: str = ""  # what a refused value is told, e.g. ">= 0"

    def descriptor(self, name: str) -> ParameterDescriptor:
        """The rcl_interfaces descriptor ``ros2 param describe`` shows."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        from rclpy.parameter import Parameter

        kind = Parameter.Type.from_parameter_value(self.default).value
        descriptor = ParameterDescriptor(name=name, type=kind, description=self.description,
                                         read_only=self.read_only,
                                         additional_constraints=self.expects)
        if self.range is not None:
            low, high = self.range
            if isinstance(self.default, int) and not isinstance(self.default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(low),
                                                         to_value=int(high), step=0)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=0.0)]
        return descriptor


_FIXED = True  # read_only: set at start, refused by `ros2 param set`

PARAMETERS: dict[str, Spec] = {
    # -- fixed for the node's life: the robot, the streams, the files ---------------------
    "model": Spec("", "Nominal MODEL.yaml (or a .urdf): an absolute path, a path relative "
                      "to the working directory, or package://<pkg>/<path>; required unless "
                      "robot_description is given.", _FIXED),
    "robot_description": Spec("", "The robot's URDF as XML text (the usual ROS parameter) "
                                  "or a path / package:// URL of a .urdf file; used when "
                                  "model is empty; needs base_link and tip_link.", _FIXED),
    "robot_description_topic": Spec("", "Take the URDF from this latched std_msgs/String "
                                        "topic (transient local, as robot_state_publisher "
                                        "publishes it; relative names are in the node's "
                                        "namespace), e.g. robot_description; waited for at "
                                        "start; used when model and robot_description are "
                                        "empty. Empty: off.", _FIXED),
    "robot_description_timeout": Spec(30.0, "How long to wait at start for the "
                                            "robot_description_topic message (s).", _FIXED,
                                      range=(0.1, 3600.0),
                                      expects="a positive number of seconds"),
    "base_link": Spec("", "URDF: the chain's base link (model from a URDF).", _FIXED),
    "tip_link": Spec("", "URDF: the chain's tip (tool) link (model from a URDF).", _FIXED),
    "joint_state_topic": Spec(JOINT_STATE_TOPIC, "sensor_msgs/JointState topic; relative, "
                                                 "so in the node's namespace and remapped "
                                                 "with -r joint_states:=<topic>.", _FIXED),
    "pose_topic": Spec(DEFAULT_POSE_TOPIC, "geometry_msgs/PoseStamped topic of the tool "
                                           "pose in the tracker frame (m); relative, "
                                           "remapped with -r tracker/pose:=<topic>.", _FIXED),
    "point_topic": Spec("", "geometry_msgs/PointStamped topic of target points (m; the "
                            "target named in header.frame_id): point mode instead of poses. "
                            "Empty: off. pose_topic must then be left at its default or "
                            "empty.", _FIXED),
    "session_name": Spec("", "Name of the session folder $ROS_HOME/poe_calibration/<name>/ "
                             "(ROS_HOME default ~/.ros) holding the default sample_log and "
                             "RESULT.yaml; empty: the model's name.", _FIXED),
    "sample_log": Spec("", "Sample CSV log (fsync'd per sample), RESULT.yaml beside it; "
                           "empty: <session folder>/samples.csv. Absolute or relative to "
                           "the working directory.", _FIXED),
    "resume": Spec(True, "Reload the samples already in sample_log (said at start: how "
                         "many, from where); false archives the old log (never deleted) "
                         "and starts empty.", _FIXED),
    "record_bag": Spec("", "If set, also record the raw streams received into this new "
                           "rosbag2 MCAP bag folder; closed on shutdown, readable by "
                           "`poe-calibrate replay`.", _FIXED),
    "planned_poses": Spec("", "POSES.csv of `poe-calibrate plan` (path or package:// URL): "
                              "~/status's next_pose is then its row k once k samples are "
                              "held, in order, instead of the next best pose; empty when "
                              "every row is done. Empty: the next best pose.", _FIXED),
    "plan_folder": Spec("", "A folder whose POSES.csv files ~/run_plan goals may name (as "
                            "well as package:// files and the session folder); a goal "
                            "naming any other file is refused. Empty: none.", _FIXED),
    # -- identification: read at every ~/identify ------------------------------------------
    "method": Spec(DEFAULTS.method, "Identification method: auto (the frames alone, with "
                                    "joint offsets, the prior, constrained with the declared "
                                    "or detected relations, or free, chosen by a nested "
                                    "test and 5-fold held-out error) | "
                                    + " | ".join(METHODS[1:]) + ".",
                   expects="one of " + ", ".join(METHODS)),
    "weighting": Spec(DEFAULTS.weighting, f"Residual weighting: {' | '.join(WEIGHTINGS)}.",
                      expects="one of " + ", ".join(WEIGHTINGS)),
    "noise": Spec(DEFAULTS.noise, "Measurement noise: auto (estimated from the residuals by "
                          "variance components and refitted, reported in RESULT.yaml) | "
                          "fixed (sigma_position / sigma_orientation, else the model's).",
                  expects="one of " + ", ".join(NOISE_MODES)),
    "noise_frame": Spec("", "Frame the measurement noise lives in: measurement (a tracker, "
                            "motion capture) | tool (a wrist camera seeing a fixed board) | "
                            "auto (the likelier); empty: the model's measurement.noise_frame, "
                            "else auto.",
                        expects="empty or one of " + ", ".join(NOISE_FRAMES)),
    "compliance": Spec("", "Joint compliance under gravity: auto (kept when a nested F-test "
                           "and a 5-fold held-out check both favour it) | off | on; empty: "
                           "the model file's compliance.mode, else auto.",
                       expects="empty or one of auto, off, on"),
    "sigma_position": Spec(0.0, "Position noise for the weighting (m); 0: the model's.",
                           range=(0.0, 1.0), expects=">= 0 m (0: the model's noise)"),
    "sigma_orientation": Spec(0.0, "Orientation noise for the weighting (rad); 0: the "
                                   "model's.", range=(0.0, math.pi),
                              expects=">= 0 rad (0: the model's noise)"),
    "min_samples": Spec(0, "Fewest samples ~/identify accepts; 0: with method auto the "
                           "fewest the frames alone can be fitted and checked from (the "
                           "calibration then fits what the samples support), with a method "
                           "named twice as many equations as parameters and 2 per joint, "
                           "max(ceil(2p/6), 2n); a positive value overrides that.",
                        range=(0, 10_000_000), expects=">= 0 (0: from the parameter count)"),
    "check_samples": Spec(True, "Refuse, at ~/identify, samples whose units, frame, joint "
                                "values (degrees for rad) or quaternion order cannot be the "
                                "model's (core.measurement.sanity); false lets them through."),
    "estimate_frames": Spec(False, "Before identifying, estimate the tracker<-base and tool "
                                   "transforms in closed form (AX = YB; full poses only): "
                                   "for a nominal model in the robot's base frame."),
    "auto_identify": Spec(0, "Identify in the background every N new samples once there "
                             "are enough (publishes ~/calibrated_model, writes "
                             "RESULT.yaml); 0: only on ~/identify.",
                          range=(0, 1_000_000), expects=">= 0 (0: off)"),
    # -- capture: the session's stillness and matching rule --------------------------------
    "auto_capture": Spec(_S["auto_capture"], "Capture a sample automatically at every "
                                             "still dwell."),
    "window": Spec(_S["window"], "Stillness window (s); a sample averages it.",
                   range=(0.1, 60.0), expects="a positive number of seconds"),
    "joint_still_tol": Spec(_S["joint_still_tol"], "Largest joint spread over the window to "
                                                   "be still (rad, or m).",
                            range=(1e-12, 1.0), expects="a positive spread (rad, or m)"),
    "pose_still_tol_position": Spec(0.0, "Largest tool position spread over the window (m); "
                                         "0: from the model's measurement noise.",
                                    range=(0.0, 1.0), expects=">= 0 m (0: from the noise)"),
    "pose_still_tol_orientation": Spec(0.0, "Largest tool orientation spread over the window "
                                            "(rad); 0: from the model's noise.",
                                       range=(0.0, math.pi),
                                       expects=">= 0 rad (0: from the noise)"),
    "max_time_offset": Spec(_S["max_time_offset"], "How far apart joint and pose data may "
                                                   "be in a window (s); below window.",
                            range=(0.0, 60.0), expects=">= 0 s and below window"),
    "max_gap": Spec(_S["max_gap"], "Longest hole in a stream inside the window (s).",
                    range=(1e-3, 60.0), expects="a positive number of seconds"),
    "time_offset": Spec(0.0, "Seconds added to tracker stamps to put them on the joint "
                             "clock.", expects="a finite number of seconds"),
    "max_stamp_lead": Spec(_S["max_stamp_lead"], "How far a message's stamp (a tracker's "
                                                 "after time_offset) may be ahead of the "
                                                 "node's clock (s); one further ahead is "
                                                 "dropped as future_stamp.",
                           range=(1e-3, 1e9), expects="a positive number of seconds"),
    "point_target": Spec("", "Target assumed for a point whose frame_id is not a model "
                             "target name (empty: such points are rejected); point mode.",
                         expects="a target name of the model"),
    # -- driving the plan (~/run_plan): read at each goal -----------------------------------
    "trajectory_action": Spec(TRAJECTORY_ACTION,
                              "control_msgs/action/FollowJointTrajectory server ~/run_plan "
                              "sends the poses to.", _FIXED),
    "max_joint_speed": Spec(0.5, "~/run_plan: the fastest joint's peak speed of each move "
                                 "(rad/s, or m/s).", range=(1e-6, 100.0),
                            expects="a positive speed (rad/s, or m/s)"),
    "min_move_time": Spec(0.5, "~/run_plan: shortest move duration (s).", range=(0.0, 3600.0),
                          expects=">= 0 s"),
    "capture_timeout": Spec(10.0, "~/run_plan: a pose is skipped when no still capture "
                                  "came within this time after the move (s).",
                            range=(0.1, 3600.0), expects="a positive number of seconds"),
    "stale_timeout": Spec(0.5, "~/run_plan: a stream silent this long pauses the run (s).",
                          range=(0.01, 60.0), expects="a positive number of seconds"),
    # -- RViz: ~/markers and /tf_static ------------------------------------------------------
    "measurement_frame": Spec("", "The tracker frame: poses in another frame_id are "
                                  "dropped (wrong_frame); the frame of ~/markers and parent "
                                  "of the calibrated base on /tf_static. Empty: the frame_id "
                                  "of the first pose accepted."),
    "base_frame": Spec("base_link", "Child frame of the calibrated measurement -> base "
                                    "transform on /tf_static."),
    "flange_frame": Spec("tool0", "Parent frame of the calibrated tool correction on "
                                  "/tf_static (the nominal tool frame)."),
    "tool_frame": Spec("tool0_calibrated", "Child frame of the calibrated tool correction "
                                           "on /tf_static."),
    # -- status ----------------------------------------------------------------------------
    "status_period": Spec(1.0, "Period of ~/status (s).", range=(0.01, 3600.0),
                          expects="a positive number of seconds"),
    "next_pose_candidates": Spec(500, "Candidates (random within the joint limits) for the "
                                      "next best pose in ~/status; 0: off.",
                                 range=(0, 1_000_000), expects=">= 0 (0: off)"),
    "next_pose_seed": Spec(0, "Seed of the next-pose candidates.", range=(0, 2**31 - 1),
                           expects=">= 0"),
    "next_pose_period": Spec(2.0, "Least time between next-pose updates (s).",
                             range=(0.01, 3600.0), expects="a positive number of seconds"),
}
_TYPE_NAMES = {bool: "a boolean (true/false)", int: "an integer", float: "a double (e.g. 1.0)",
               str: "a string"}


@dataclass(frozen=True)
class Settings:
    """The validated parameters (paths resolved)."""

    model_path: Path | None
    robot_description: str | Path  # URDF text, or the file it names
    robot_description_topic: str  # "" : off; else the URDF comes from this topic
    robot_description_timeout: float
    base_link: str
    tip_link: str
    joint_state_topic: str
    pose_topic: str
    point_topic: str
    point_target: str
    session_name: str
    sample_log: Path | None  # None: the session folder's samples.csv
    resume: bool
    record_bag: Path | None
    method: str
    weighting: Weighting
    noise: str
    noise_frame: str  # "" : the model's, else chosen by likelihood
    compliance: str  # "" : the model's mode, else auto
    session: dict[str, Any]  # SessionConfig.for_model overrides (None: the model's)
    time_offset: float
    sigma_position: float
    sigma_orientation: float
    min_samples: int
    check_samples: bool
    estimate_frames: bool
    auto_identify: int
    status_period: float
    next_pose_candidates: int
    next_pose_seed: int
    next_pose_period: float
    planned_poses: Path | None  # POSES.csv to follow in ~/status, None: next best pose
    plan_folder: Path | None  # goals may name POSES.csv files in it
    measurement_frame: str  # "" : the first pose's frame_id


# Parameters every rclpy node declares itself (the time source, the type description
# service): given ones are not unknown.
RCLPY_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
NODE_OPTIONS = {"automatically_declare_parameters_from_overrides": True}
"""Keyword arguments of the node's ``Node.__init__``: rclpy declares every override
(``-p``, ``--params-file``, launch, ``parameter_overrides``) on its own, so that
:func:`declare` sees them through the public API and can refuse unknown names."""


def declare(node: Node) -> dict[str, Any]:
    """Declare every parameter on ``node``; the values it was given (or the defaults).

    ``node`` was created with :data:`NODE_OPTIONS`: each override is then already
    declared, untyped and without a descriptor. Ours are declared again here with their
    descriptor (``undeclare_parameter`` then ``declare_parameter``, which takes the
    override's value); what remains (:func:`unknown_overrides`) names no parameter of
    the node.

    Raises:
        ConfigError: a value of the wrong type or out of range, or an override naming no
            parameter of the node (a misspelt ``-p``), with the closest name.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values: dict[str, Any] = {}
    for name, spec in PARAMETERS.items():
        if node.has_parameter(name):  # given: declared from the overrides, untyped
            node.undeclare_parameter(name)
        try:
            values[name] = node.declare_parameter(name, spec.default,
                                                  spec.descriptor(name)).value
        except InvalidParameterTypeException as exc:
            raise ConfigError(f"parameter '{name}' must be {_TYPE_NAMES[type(spec.default)]}"
                              f": {exc}") from exc
        except InvalidParameterValueException as exc:
            raise ConfigError(f"parameter '{name}' must be {spec.expects} in "
                              f"{_range_text(spec)}: {exc}") from exc
    unknown = unknown_overrides(node)
    if unknown:
        raise ConfigError("; ".join(_unknown_text(name) for name in unknown))
    return values


def unknown_overrides(node: Node) -> list[str]:
    """Names given to the node (``-p``, ``--params-file``, launch) that it never declared.

    rclpy declared every override (:data:`NODE_OPTIONS`), so they are the node's
    parameters that are neither in :data:`PARAMETERS` nor rclpy's own.
    """
    declared = node.get_parameters_by_prefix("")
    return sorted(name for name in declared
                  if name not in PARAMETERS and name not in RCLPY_PARAMETERS)


def _unknown_text(name: str) -> str:
    close = difflib.get_close_matches(name, [*PARAMETERS, "use_sim_time"], n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return (f"unknown parameter '{name}'{hint}: the node has no such parameter; "
            "`ros2 param list` and config/calibration.params.yaml name them all")


def _range_text(spec: Spec) -> str:
    return "any" if spec.range is None else f"[{spec.range[0]:g}, {spec.range[1]:g}]"


def resolve_file(value: str, name: str) -> Path:
    """The file a parameter names: absolute, relative to the working directory, or
    ``package://<package>/<path>`` in that package's share folder (ament index)."""
    if value.startswith(PACKAGE_URL):
        package, _, inside = value[len(PACKAGE_URL):].partition("/")
        if not package or not inside:
            raise ConfigError(f"parameter '{name}': {value!r} is not "
                              "package://<package>/<path>")
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            share = get_package_share_directory(package)
        except (PackageNotFoundError, ValueError) as exc:
            raise ConfigError(f"parameter '{name}': package '{package}' of {value} is not "
                              "installed where AMENT_PREFIX_PATH looks (source its "
                              "install/setup.bash)") from exc
        return Path(share) / inside
    return Path(value.removeprefix("file://")).expanduser().absolute()


def session_folder(name: str) -> Path:
    """``$ROS_HOME/poe_calibration/<name>`` (ROS_HOME default ``~/.ros``), ``name`` made
    safe as one folder name."""
    home = Path(os.environ.get("ROS_HOME") or Path.home() / ".ros").expanduser()
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "session"
    return home / SESSIONS_FOLDER / safe


def validate(values: dict[str, Any]) -> Settings:
    """Check the parameter values together; ConfigError names the first bad one.

    rclpy has checked each value's type and declared range already; this adds what a
    range cannot say (choices, non-empty names, one parameter against another) and
    resolves the paths.
    """
    _check_model_source(values)
    for name, allowed in (("method", METHODS), ("weighting", WEIGHTINGS),
                          ("noise", NOISE_MODES), ("noise_frame", ("", *NOISE_FRAMES)),
                          ("compliance", ("", *COMPLIANCE_MODES))):
        if values[name] not in allowed:
            raise ConfigError(f"parameter '{name}' must be one of {', '.join(allowed)}, got "
                              f"{values[name]!r}")
    _check_topics(values)
    if not math.isfinite(values["time_offset"]):  # the other doubles have ranges
        raise ConfigError(f"parameter 'time_offset' must be finite, got "
                          f"{values['time_offset']!r}")
    if not values["max_time_offset"] < values["window"]:
        raise ConfigError(f"parameter 'max_time_offset' must be in [0, window="
                          f"{values['window']}), got {values['max_time_offset']!r}")
    session = {"window": values["window"], "joint_still_tol": values["joint_still_tol"],
               "pose_still_tol_position": values["pose_still_tol_position"] or None,
               "pose_still_tol_orientation": values["pose_still_tol_orientation"] or None,
               "max_time_offset": values["max_time_offset"], "max_gap": values["max_gap"],
               "auto_capture": values["auto_capture"],
               "max_stamp_lead": values["max_stamp_lead"]}
    description = values["robot_description"]
    return Settings(
        model_path=resolve_file(values["model"], "model") if values["model"] else None,
        robot_description=(description if "<" in description or not description
                           else resolve_file(description, "robot_description")),
        robot_description_topic=values["robot_description_topic"],
        robot_description_timeout=values["robot_description_timeout"],
        base_link=values["base_link"], tip_link=values["tip_link"],
        joint_state_topic=values["joint_state_topic"],
        pose_topic="" if values["point_topic"] else values["pose_topic"],
        point_topic=values["point_topic"], point_target=values["point_target"],
        session_name=values["session_name"],
        sample_log=resolve_file(values["sample_log"], "sample_log")
        if values["sample_log"] else None,
        resume=values["resume"],
        record_bag=resolve_file(values["record_bag"], "record_bag")
        if values["record_bag"] else None,
        method=values["method"], weighting=values["weighting"], noise=values["noise"],
        noise_frame=values["noise_frame"], compliance=values["compliance"], session=session,
        time_offset=values["time_offset"], sigma_position=values["sigma_position"],
        sigma_orientation=values["sigma_orientation"], min_samples=values["min_samples"],
        check_samples=values["check_samples"], estimate_frames=values["estimate_frames"],
        auto_identify=values["auto_identify"],
        status_period=values["status_period"],
        next_pose_candidates=values["next_pose_candidates"],
        next_pose_seed=values["next_pose_seed"], next_pose_period=values["next_pose_period"],
        planned_poses=resolve_file(values["planned_poses"], "planned_poses")
        if values["planned_poses"] else None,
        plan_folder=resolve_file(values["plan_folder"], "plan_folder")
        if values["plan_folder"] else None,
        measurement_frame=values["measurement_frame"])


def _check_model_source(values: dict[str, Any]) -> None:
    described = bool(values["robot_description"] or values["robot_description_topic"])
    if not values["model"] and not described:
        raise ConfigError("parameter 'model' is required: the nominal MODEL.yaml (--ros-args "
                          "-p model:=path/to/MODEL.yaml, or package://<pkg>/<path>), or give "
                          "the URDF as robot_description (or robot_description_topic) with "
                          "base_link and tip_link")
    urdf = (described and not values["model"]) or str(values["model"]).endswith(".urdf")
    if urdf and not (values["base_link"] and values["tip_link"]):
        raise ConfigError("parameters 'base_link' and 'tip_link' are required to take the "
                          "model from a URDF")


def _check_topics(values: dict[str, Any]) -> None:
    if not values["joint_state_topic"]:
        raise ConfigError("parameter 'joint_state_topic' must not be empty")
    if values["point_topic"] and values["pose_topic"] not in ("", DEFAULT_POSE_TOPIC):
        raise ConfigError(f"parameters 'pose_topic' ({values['pose_topic']}) and "
                          f"'point_topic' ({values['point_topic']}) are both set: the node "
                          "takes either tool poses or target points; leave pose_topic at "
                          "its default (or empty) for point mode")
    if not values["point_topic"] and not values["pose_topic"]:
        raise ConfigError("parameter 'pose_topic' must not be empty (or set 'point_topic' "
                          "for target points)")
    if values["point_target"] and not values["point_topic"]:
        raise ConfigError("parameter 'point_target' needs 'point_topic' (point mode)")


def session_config(model: Model, settings: Settings) -> SessionConfig:
    """The session's stillness and matching settings for ``model`` (the one rule of
    ``SessionConfig.for_model``, shared with the replay)."""
    try:
        return SessionConfig.for_model(model, **settings.session)
    except PoeCalibrationError as exc:
        raise ConfigError(f"stillness parameters: {exc}") from exc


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
