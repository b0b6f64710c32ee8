"""``sim_robot``'s FollowJointTrajectory server, as ros2_control's
joint_trajectory_controller (JTC) serves it.

- A goal must name every joint of the model once, in any order, with finite positions
  and increasing ``time_from_start``; the simulated robot also refuses a goal leaving
  its model's joint limits (a real arm would fault). Refused goals are rejected and
  logged, as JTC rejects an invalid trajectory.
- An accepted goal preempts the running one (aborted, as JTC does) and starts at its
  ``header.stamp``, or now when that is zero or past. The arm follows the points
  interpolated as JTC's splines do (:class:`poe_calibration.core.planning.drive.JointSpline`:
  linear with positions only, cubic with velocities) while ``joint_states`` and the
  tracker keep publishing the moving true robot.
- Feedback (desired, actual, error) at :data:`FEEDBACK_HZ` while moving.
- Cancel stops the arm where it is (it holds that position) and ends the goal canceled.
- At the end the actual positions are checked against the goal's ``goal_tolerance``
  (a positive position tolerance of a joint; others unchecked): within them the goal
  succeeds (``SUCCESSFUL``); still outside after ``goal_time_tolerance`` (0: 0.5 s) it
  is aborted with ``GOAL_TOLERANCE_VIOLATED``.

The publisher thread of ``sim_robot`` drives all of it through :meth:`Follower.at`
and :meth:`TrajectoryServer.tick`; the execute callback only awaits the outcome
(:mod:`.actions`), so the simulator's single-threaded executor is never blocked.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.node import Node
from rclpy.task import Future
from trajectory_msgs.msg import JointTrajectoryPoint

from poe_calibration.core.model.model import Model
from poe_calibration.core.planning.drive import JointSpline, outside_limits
from poe_calibration.errors import PoeCalibrationError
from poe_calibration.ros.actions import thread_future
from poe_calibration.ros.missing import missing_interface
from poe_calibration.ros.parameters import TRAJECTORY_ACTION

try:
    from control_msgs.action import FollowJointTrajectory
except ImportError as exc:
    raise missing_interface("control_msgs", exc) from None

Array = NDArray[np.float64]
DEFAULT_ACTION = TRAJECTORY_ACTION
FEEDBACK_HZ = 20.0
DEFAULT_GOAL_TIME_S = 0.5
Result = FollowJointTrajectory.Result


class Follower:
    """The commanded motion of a driven arm (SI joint coordinates): it holds still until
    it follows a spline from a start time, and holds the spline's end (plus a constant
    ``stop_error``, an arm that stops short) after it. Thread-safe."""

    def __init__(self, hold: Array, stop_error: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._hold = np.asarray(hold, dtype=float).copy()
        self._spline: JointSpline | None = None
        self._t0 = 0.0
        self.stop_error = stop_error

    def at(self, t: float) -> Array:
        """Actual joint positions at ``t`` (s, the simulator's clock)."""
        with self._lock:
            spline, t0, hold = self._spline, self._t0, self._hold
        if spline is None:
            return hold.copy()
        if t >= t0 + spline.duration:
            return spline.end + self.stop_error
        return spline.at(t - t0)[0]

    def desired(self, t: float) -> tuple[Array, Array]:
        """Commanded positions and velocities at ``t``."""
        with self._lock:
            spline, t0, hold = self._spline, self._t0, self._hold
        if spline is None:
            return hold.copy(), np.zeros_like(hold)
        return spline.at(t - t0)

    def follow(self, spline: JointSpline, t0: float) -> None:
        """Follow ``spline`` from time ``t0``."""
        with self._lock:
            self._spline, self._t0 = spline, t0

    def stop(self, t: float) -> None:
        """Hold where the arm is at ``t``."""
        here = self.at(t)
        with self._lock:
            self._spline, self._hold = None, here


@dataclass
class _Goal:
    goal_handle: ServerGoalHandle
    future: Future
    spline: JointSpline
    t0: float
    tolerance: Array  # per joint (SI), 0: unchecked
    goal_time: float
    next_feedback: float = 0.0
    ended: bool = field(default=False)


class TrajectoryServer:
    """FollowJointTrajectory at ``name`` for the joints of ``model`` (model order)."""

    def __init__(self, node: Node, name: str, model: Model, follower: Follower,
                 now: Callable[[], float], stamp_to_time: Callable[[int], float]) -> None:
        self.node = node
        self.model = model
        self.follower = follower
        self.names = list(model.joint_names)
        self._now = now
        self._stamp_to_time = stamp_to_time
        self._lock = threading.Lock()
        self._active: _Goal | None = None
        self.goals = [0, 0]  # accepted, rejected
        self.server = ActionServer(node, FollowJointTrajectory, name,
                                   execute_callback=self._execute,
                                   goal_callback=self._on_goal,
                                   cancel_callback=self._on_cancel)

    # -- the executor: goals, cancel requests --------------------------------------------

    def _on_goal(self, goal: Any) -> GoalResponse:
        try:
            self._spline(goal.trajectory)
        except PoeCalibrationError as exc:
            self.goals[1] += 1
            self.node.get_logger().warning(f"trajectory goal rejected: {exc}")
            return GoalResponse.REJECT
        self.goals[0] += 1
        return GoalResponse.ACCEPT

    def _on_cancel(self, _handle: Any) -> CancelResponse:
        return CancelResponse.ACCEPT

    def _order(self, names: Sequence[str]) -> list[int]:
        """Index into the goal's joints of each model joint."""
        if sorted(names) != sorted(self.names) or len(set(names)) != len(names):
            raise PoeCalibrationError(f"the goal's joints {list(names)} are not the arm's "
                                      f"joints {self.names} (each once, in any order)")
        return [list(names).index(n) for n in self.names]

    def _spline(self, trajectory: Any, start: Array | None = None) -> JointSpline:
        """The goal's trajectory in model joint order, checked."""
        if not trajectory.points:
            raise PoeCalibrationError("the trajectory has no points")
        order = self._order(trajectory.joint_names)
        pos, vel, times = [], [], []
        with_vel = all(len(p.velocities) for p in trajectory.points)
        for k, p in enumerate(trajectory.points):
            if len(p.positions) != len(order) or (with_vel and len(p.velocities) != len(order)):
                raise PoeCalibrationError(f"point {k} has not one position (and velocity) "
                                          "per joint")
            q = np.asarray(p.positions, dtype=float)[order]
            bad = outside_limits(self.model, q)
            if bad:
                raise PoeCalibrationError(f"point {k} leaves the joint limits of "
                                          f"{', '.join(bad)}")
            pos.append(q)
            if with_vel:
                vel.append(np.asarray(p.velocities, dtype=float)[order])
            times.append(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9)
        here = self.follower.at(self._now()) if start is None else start
        return JointSpline.make(here, times, pos, vel if with_vel else None)

    async def _execute(self, handle: ServerGoalHandle) -> Any:
        goal = handle.request
        now = self._now()
        spline = self._spline(goal.trajectory, self.follower.at(now))
        stamp = goal.trajectory.header.stamp
        start_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        t0 = max(now, self._stamp_to_time(start_ns)) if start_ns else now
        tol = np.zeros(len(self.names))
        for t in goal.goal_tolerance:
            if t.name in self.names and t.position > 0:
                tol[self.names.index(t.name)] = t.position
        goal_time = (goal.goal_time_tolerance.sec + goal.goal_time_tolerance.nanosec * 1e-9
                     or DEFAULT_GOAL_TIME_S)
        entry = _Goal(handle, thread_future(self.node), spline, t0, tol, goal_time)
        with self._lock:
            previous, self._active = self._active, entry
            if previous is not None and not previous.ended:
                previous.ended = True
                previous.future.set_result(("abort", _result(
                    Result.SUCCESSFUL, "preempted by a new trajectory goal")))
            self.follower.follow(spline, t0)
        outcome, result = await entry.future
        {"succeed": handle.succeed, "abort": handle.abort,
         "canceled": handle.canceled}[outcome]()
        return result

    # -- the simulator's publisher thread --------------------------------------------------

    def tick(self, t: float) -> None:
        """At each joint-state tick ``t``: handle a cancel request, send feedback, end the
        goal when the trajectory is done."""
        with self._lock:
            goal = self._active
            if goal is None or goal.ended:
                return
            if goal.goal_handle.is_cancel_requested:
                self.follower.stop(t)
                self._end(goal, "canceled", Result.SUCCESSFUL, "canceled: holding position")
                return
        if t >= goal.next_feedback:
            goal.next_feedback = t + 1.0 / FEEDBACK_HZ
            goal.goal_handle.publish_feedback(self._feedback(t))
        end = goal.t0 + goal.spline.duration
        if t < end:
            return
        error = np.abs(self.follower.at(t) - goal.spline.end)
        within = bool(np.all((goal.tolerance <= 0) | (error <= goal.tolerance)))
        with self._lock:
            if goal.ended:
                return
            if within:
                self._end(goal, "succeed", Result.SUCCESSFUL, "")
            elif t >= end + goal.goal_time:
                worst = int(np.argmax(np.where(goal.tolerance > 0, error, 0.0)))
                self._end(goal, "abort", Result.GOAL_TOLERANCE_VIOLATED,
                          f"{self.names[worst]} ended {error[worst]:.3g} from its goal "
                          f"(tolerance {goal.tolerance[worst]:.3g})")

    def _end(self, goal: _Goal, outcome: str, code: int, text: str) -> None:
        goal.ended = True
        goal.future.set_result((outcome, _result(code, text)))

    def _feedback(self, t: float) -> Any:
        desired, velocity = self.follower.desired(t)
        actual = self.follower.at(t)
        fb = FollowJointTrajectory.Feedback()
        fb.header.stamp = self.node.get_clock().now().to_msg()
        fb.joint_names = self.names
        fb.desired = JointTrajectoryPoint(positions=desired.tolist(),
                                          velocities=velocity.tolist())
        fb.actual = JointTrajectoryPoint(positions=actual.tolist())
        fb.error = JointTrajectoryPoint(positions=(desired - actual).tolist())
        return fb


def _result(code: int, text: str) -> Any:
    return Result(error_code=code, error_string=text)
