"""A simulated robot and tracker (``sim_robot``) for demos, tests and benchmarks.

The true robot (parameter ``model``, a MODEL.yaml) dwells at random joint poses (seeded,
uniform within the joint limits) and moves between them with a smooth (cosine) profile.
It publishes its JointState at ``joint_rate`` and the tracker's PoseStamped of the tool
at ``pose_rate``, with Gaussian noise (``noise_position`` m per coordinate,
``noise_orientation`` rad per rotation-vector component), all in SI. The trajectory is
a pure function of the time since start and ``seed`` (:class:`Trajectory`); the noise
is seeded too. Publishing runs in a plain thread on a fixed tick grid so 1 kHz works.

With ``mode: targets`` the tracker is a laser tracker following one retro-reflector at
a time: instead of poses it publishes ``geometry_msgs/PointStamped`` on ``point_topic``
(at ``pose_rate``) of the true model's targets in turn, target k mod K from the start of
dwell k through the move after it, ``header.frame_id`` = the target's name.

With ``poses`` (a POSES.csv of ``poe-calibrate plan``) the robot dwells at those poses
in the file's order instead of random ones, starting over after the last: the planned
session as the calibration node would see it.

With ``motion: trajectory`` the robot instead holds still (at zero, or the nearest
joint limit) until driven: it serves ``control_msgs/action/FollowJointTrajectory`` at
``trajectory_action`` as ros2_control's joint_trajectory_controller does
(:mod:`.trajectory_server`), publishing its joint states and the tracker's view of the
true robot while it moves.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, PoseStamped
from numpy.typing import NDArray
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import (
    PAPER_SIGMA_ORIENTATION,
    PAPER_SIGMA_POSITION_M,
    Model,
    random_theta,
)
from poe_calibration.core.planning.simulate import tracker_noise
from poe_calibration.errors import ConfigError, PoeCalibrationError
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import read_poses_csv
from poe_calibration.ros.conversions import (
    joint_state_msg,
    point_stamped_msg,
    pose_stamped_msg,
)
from poe_calibration.ros.parameters import TRAJECTORY_ACTION, Spec, resolve_file
from poe_calibration.ros.runner import help_text, run, wants_help
from poe_calibration.session.messages import JOINT_STATE_TOPIC, POINT_TOPIC, POSE_TOPIC

if TYPE_CHECKING:  # imported by motion trajectory alone: it needs control_msgs
    from poe_calibration.ros.trajectory_server import Follower, TrajectoryServer

Array = NDArray[np.float64]
NODE_NAME = "sim_robot"
_FIXED = True  # read_only: read at start

# One table scheme for both nodes (parameters.Spec); what is read only at start is
# read_only, so `ros2 param set` says so instead of seeming to work.
PARAMETERS: dict[str, Spec] = {
    "model": Spec("", "The true robot's MODEL.yaml: a path, or package://<pkg>/<path> "
                      "(required).", _FIXED),
    "joint_state_topic": Spec(JOINT_STATE_TOPIC, "sensor_msgs/JointState topic (relative: "
                                                 "in the node's namespace, remapped with "
                                                 "-r).", _FIXED),
    "pose_topic": Spec(POSE_TOPIC, "geometry_msgs/PoseStamped topic of the tool "
                                   "(relative).", _FIXED),
    "frame_id": Spec("tracker", "frame_id of the tracker poses (the measurement frame).",
                     _FIXED),
    "joint_rate": Spec(100.0, "JointState rate (Hz).", _FIXED),
    "pose_rate": Spec(50.0, "PoseStamped rate (Hz).", _FIXED),
    "noise_position": Spec(PAPER_SIGMA_POSITION_M, "Tracker position noise, std per "
                                                   "coordinate (m).", _FIXED),
    "noise_orientation": Spec(PAPER_SIGMA_ORIENTATION, "Tracker orientation noise, std per "
                                                       "axis (rad).", _FIXED),
    "dwell": Spec(1.0, "Time still at each pose (s).", _FIXED),
    "move_time": Spec(1.0, "Time of each move between poses (s).", _FIXED),
    "seed": Spec(0, "Seed of the poses and the noise.", _FIXED),
    "time_offset": Spec(0.0, "Seconds added to the tracker stamps (a clock offset).", _FIXED),
    "poses": Spec("", "POSES.csv (poe-calibrate plan) to dwell at in order, then again "
                      "from the first; empty: random poses within the joint limits.", _FIXED),
    "mode": Spec("poses", "poses: PoseStamped of the tool; targets: PointStamped of the "
                          "model's targets, one per dwell in turn.", _FIXED),
    "point_topic": Spec(POINT_TOPIC, "geometry_msgs/PointStamped topic (mode targets).",
                        _FIXED),
    "motion": Spec("dwell", "dwell: dwell at poses by itself (random, or poses); "
                            "trajectory: hold still and follow FollowJointTrajectory goals.",
                   _FIXED),
    "trajectory_action": Spec(TRAJECTORY_ACTION, "FollowJointTrajectory action served with "
                                              "motion trajectory.", _FIXED),
    "tracker_on": Spec(True, "Whether the tracker publishes (false: a lost line of sight; "
                             "settable at run time)."),
    "stop_error": Spec(0.0, "motion trajectory: every joint stops this far (rad, or m) "
                            "beyond each goal's end (a goal tolerance check to fail).",
                       _FIXED),
}
MODES = ("poses", "targets")
MOTIONS = ("dwell", "trajectory")


@dataclass
class Trajectory:
    """Dwell at random poses, move between them: a pure function of time.

    Pose k is held on [k·T, k·T + dwell) with T = dwell + move_time, then blended to
    pose k+1 with s = (1 - cos(π u)) / 2, u the fraction of the move done. The poses are
    drawn from ``seed``, or with ``planned`` (m, n) are its rows in turn.
    """

    model: Model
    seed: int
    dwell: float
    move_time: float
    planned: Array | None = None

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._targets: list[Array] = []

    @property
    def period(self) -> float:
        """One dwell plus one move (s)."""
        return self.dwell + self.move_time

    def target(self, k: int) -> Array:
        """The k-th dwell pose (joint coordinates in model units)."""
        if self.planned is not None:
            return self.planned[k % len(self.planned)]
        while len(self._targets) <= k:
            self._targets.append(random_theta(self.model, 1, self._rng)[0])
        return self._targets[k]

    def theta_at(self, t: float) -> Array:
        """Joint coordinates at time ``t`` (s) since the start."""
        k = max(int(t // self.period), 0)
        tau = t - k * self.period
        if tau < self.dwell or self.move_time <= 0:
            return self.target(k).copy()
        s = 0.5 * (1.0 - math.cos(math.pi * (tau - self.dwell) / self.move_time))
        return (1.0 - s) * self.target(k) + s * self.target(k + 1)

    def still_at(self, t: float) -> bool:
        """Whether the robot dwells at time ``t``."""
        return (t - max(int(t // self.period), 0) * self.period) < self.dwell


def _positive(values: dict[str, Any], name: str, *, zero: bool = False) -> float:
    value = float(values[name])
    if not math.isfinite(value) or value < 0 or (value == 0 and not zero):
        kind = "non-negative" if zero else "positive"
        raise ConfigError(f"parameter '{name}' must be a {kind} finite number, got {value!r}")
    return value


class SimRobot(Node):
    """Publishes the true robot's joint states and the tracker's tool poses."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        values: dict[str, Any] = {}
        for name, spec in PARAMETERS.items():
            try:
                values[name] = self.declare_parameter(name, spec.default,
                                                      spec.descriptor(name)).value
            except InvalidParameterTypeException as exc:
                raise ConfigError(f"parameter '{name}' has the wrong type: {exc}") from exc
        if not values["model"]:
            raise ConfigError("parameter 'model' is required (the true robot's MODEL.yaml)")
        path = resolve_file(values["model"], "model")
        try:
            self.model = load_model(path)
        except PoeCalibrationError as exc:
            raise ConfigError(f"parameter 'model': {exc}") from exc
        self.joint_rate = _positive(values, "joint_rate")
        self.pose_rate = _positive(values, "pose_rate")
        self.noise_position = _positive(values, "noise_position", zero=True)
        self.noise_orientation = _positive(values, "noise_orientation", zero=True)
        self.frame_id = values["frame_id"]
        self.mode = values["mode"]
        if self.mode not in MODES:
            raise ConfigError(f"parameter 'mode' must be one of {', '.join(MODES)}, got "
                              f"{self.mode!r}")
        if self.mode == "targets" and not self.model.targets:
            raise ConfigError(f"parameter 'mode': targets needs a model with targets "
                              f"({values['model']} has none)")
        self.time_offset = float(values["time_offset"])
        seed = int(values["seed"])
        planned = None
        if values["poses"]:
            try:
                planned = read_poses_csv(resolve_file(values["poses"], "poses"),
                                         self.model.joint_names)
            except PoeCalibrationError as exc:
                raise ConfigError(f"parameter 'poses': {exc}") from exc
        self.trajectory = Trajectory(self.model, seed, _positive(values, "dwell"),
                                     _positive(values, "move_time", zero=True), planned)
        self._noise = np.random.default_rng([seed, 1])
        self._chain = Chain.from_model(self.model)
        self._scale = self.model.metres_per_unit
        self._si = self.model.joint_si_scale
        self._names = list(self.model.joint_names)
        self.joint_pub = self.create_publisher(JointState, values["joint_state_topic"], 10)
        if self.mode == "targets":
            self.pose_pub = self.create_publisher(PointStamped, values["point_topic"], 10)
        else:
            self.pose_pub = self.create_publisher(PoseStamped, values["pose_topic"], 10)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="publisher", daemon=True)
        self.published = [0, 0]
        self.tracker_on = bool(values["tracker_on"])
        self.add_post_set_parameters_callback(self._on_set)
        self._start = time.monotonic()
        self._stamp0 = self.get_clock().now().nanoseconds
        self.follower: Follower | None = None
        self.trajectory_server: TrajectoryServer | None = None
        if values["motion"] not in MOTIONS:
            raise ConfigError(f"parameter 'motion' must be one of {', '.join(MOTIONS)}, got "
                              f"{values['motion']!r}")
        if values["motion"] == "trajectory":
            self._drive(values)

    def _on_set(self, changes: list[Any]) -> None:
        """tracker_on takes effect at once (the others are read at start)."""
        for p in changes:
            if p.name == "tracker_on":
                self.tracker_on = bool(p.value)

    def _drive(self, values: dict[str, Any]) -> None:
        """motion trajectory: hold at zero (clipped into the limits) and serve goals."""
        from poe_calibration.ros.missing import MissingInterfaceError

        try:
            from poe_calibration.ros.trajectory_server import Follower, TrajectoryServer
        except MissingInterfaceError as exc:
            raise ConfigError(f"parameter 'motion' is trajectory, but {exc}") from None
        lo = np.array([j.limits[0] if j.limits else -np.inf for j in self.model.joints])
        hi = np.array([j.limits[1] if j.limits else np.inf for j in self.model.joints])
        hold = np.clip(np.zeros(self.model.n), lo, hi) * self._si
        self.follower = Follower(hold, float(values["stop_error"]))
        self.trajectory_server = TrajectoryServer(
            self, values["trajectory_action"], self.model, self.follower,
            now=lambda: time.monotonic() - self._start,
            stamp_to_time=lambda ns: (ns - self._stamp0) * 1e-9)

    def start(self) -> None:
        """Start publishing."""
        self.get_logger().info(
            f"true robot {self.model.name}: joints at {self.joint_rate:g} Hz, tracker at "
            f"{self.pose_rate:g} Hz, noise {self.noise_position:g} m / "
            f"{self.noise_orientation:g} rad")
        self._thread.start()

    def stop(self) -> None:
        """Stop publishing and wait for the thread."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def measured_pose(self, theta: Array) -> Array:
        """The tracker's noisy tool pose (4x4, m) of the true robot at ``theta``."""
        g = self._chain.forward(theta[None])[0]
        g[:3, 3] *= self._scale
        return tracker_noise(g, self.noise_position, self.noise_orientation, self._noise)

    def target_at(self, t: float) -> int:
        """Index of the target the tracker follows at time ``t`` (mode targets)."""
        return max(int(t // self.trajectory.period), 0) % len(self.model.targets)

    def measured_point(self, theta: Array, marker: int) -> Array:
        """The tracker's noisy position (m) of target ``marker`` at ``theta``."""
        x, _ = self._chain.points(theta[None], np.array([marker]))
        x = x[0] * self._scale
        if self.noise_position > 0:
            x = x + self._noise.normal(0.0, self.noise_position, 3)
        return x

    def _measurement(self, stamp: float, t: float, theta: Array) -> Any:
        if self.mode == "targets":
            marker = self.target_at(t)
            return point_stamped_msg(stamp, self.model.targets[marker].name,
                                     self.measured_point(theta, marker))
        return pose_stamped_msg(stamp, self.frame_id, self.measured_pose(theta))

    def _run(self) -> None:
        """Publish on a fixed tick grid, as a robot controller's cycle does.

        Tick k of a stream is stamped ``start + k / rate`` on the ROS clock, and the
        trajectory is evaluated at that same instant, so stamps stay on the nominal grid
        and joint states and poses that fall on one instant share it exactly, however
        late the thread runs on a busy machine. A short delay is caught up tick by tick;
        a long one skips whole ticks (:func:`_next_tick`), as a dropped cycle would.
        """
        start, stamp0 = self._start, self._stamp0
        periods = (1.0 / self.joint_rate, 1.0 / self.pose_rate)
        ticks = [0, 0]
        while not self._stop.is_set():
            now = time.monotonic() - start
            due = (ticks[0] * periods[0], ticks[1] * periods[1])
            stream = 0 if due[0] <= due[1] else 1  # joints first when both fall due
            if due[stream] > now:
                time.sleep(min(due[stream] - now, 0.05))
                continue
            t = due[stream]
            stamp = (stamp0 + round(t * 1e9)) * 1e-9
            try:  # a joint tick also publishes the trajectory goal's feedback
                theta = self._theta_at(t, stream == 0)
                if stream == 0:
                    self.joint_pub.publish(joint_state_msg(stamp, self._names, theta * self._si))
                elif self.tracker_on:
                    self.pose_pub.publish(self._measurement(stamp + self.time_offset, t,
                                                            theta))
            except Exception:  # context shut down under us: stop quietly
                if not rclpy.ok(context=self.context):
                    return
                raise
            self.published[stream] += 1
            ticks[stream] = _next_tick(ticks[stream], periods[stream], now)


    def _theta_at(self, t: float, joint_tick: bool) -> Array:
        """The true joint coordinates (model units) at ``t``: dwelling, or driven (a
        joint tick also advances the trajectory goal)."""
        if self.follower is None or self.trajectory_server is None:
            return self.trajectory.theta_at(t)
        if joint_tick:
            self.trajectory_server.tick(t)
        return self.follower.at(t) / self._si


CATCH_UP_S = 0.1  # behind by less than this: catch up tick by tick; more: skip ahead


def _next_tick(tick: int, period: float, now: float) -> int:
    """The next tick to publish: the following one, or the current one after a long delay."""
    if (tick + 1) * period >= now - CATCH_UP_S:
        return tick + 1
    return math.ceil(now / period)


def main(args: list[str] | None = None) -> int:
    """Console script ``sim_robot``; exit code 2 on a bad parameter; ``-h``/``--help``
    prints the parameters and exits 0."""
    if wants_help(args):
        print(help_text("sim_robot", "A simulated robot and tracker (joint states, tool "
                        "poses or target points, with noise) for demos, tests and benchmarks.",
                        [(n, s.default, s.description) for n, s in PARAMETERS.items()]))
        return 0
    return run(SimRobot, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
