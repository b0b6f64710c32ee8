"""``~/run_plan`` (``poe_calibration_msgs/action/RunPlan``): drive the robot through a
plan, capture, identify, verify.

The node's own thread (the "plan" thread) runs one goal at a time:

1. the poses of ``poses_file`` (or the ``planned_poses`` parameter) are split into
   calibration and ``verification_count`` verification poses
   (:func:`poe_calibration.core.planning.drive.verification_split`); poses already held as
   samples (a resumed run: each within :data:`SAME_POSE` of a sample) are not driven
   again, the rest are ordered to keep the travel short
   (:func:`~poe_calibration.core.planning.drive.order_by_travel`);
2. each pose is sent as a one-point FollowJointTrajectory goal to ``trajectory_action``,
   its duration that of a rest-to-rest move whose fastest joint peaks at
   ``max_joint_speed`` (:func:`~poe_calibration.core.planning.drive.move_time`); a pose outside
   the model's joint limits is never sent. Once there, the run waits for the session's
   stillness capture, or skips the pose after ``capture_timeout`` with the session's
   reason. While the joint states or the tracker are silent for ``stale_timeout`` the
   run pauses (feedback ``paused: <reason>``) instead of moving or counting the timeout;
3. the calibration samples are identified through the node's ~/identify code path
   (:meth:`CalibrationNode.identify`, verification samples left out), then the
   verification poses are driven and measured, and the nominal and calibrated models'
   errors on both sets are the result.

Cancel cancels the trajectory goal (the arm stops) and ends the run canceled; every
sample captured stays in the buffer and the log, and the next goal resumes with the
poses not yet held. The execute callback only awaits the thread (:mod:`.actions`).

One goal at a time, as ros2/examples' single-goal server keeps it: the goal being run
is held under a lock from its acceptance, and a goal is rejected while that one is
active. Nothing else marks the server busy, so a goal that ends any way (a failure
before its thread started included: rclpy aborts it) frees it.

``poses_file`` is a peer's text: only files :class:`~.files.GoalFiles` allows are read,
and nothing read from one is ever echoed (:mod:`.files`). The run reaches the session
only through the node's :class:`~.access.SessionAccess`, and waits on its condition
(samples, messages, cancel, shutdown, trajectory answers all wake it), never in sleep
loops.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import rclpy
from numpy.typing import NDArray
from poe_calibration_msgs.action import RunPlan
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from trajectory_msgs.msg import JointTrajectoryPoint

from poe_calibration.core.planning.drive import (
    move_time,
    order_by_travel,
    outside_limits,
    verification_split,
)
from poe_calibration.errors import PoeCalibrationError
from poe_calibration.ros.actions import (
    ExecutorGone,
    executor_gone,
    on_executor,
    thread_future,
)
from poe_calibration.ros.conversions import empty_plan_result, plan_errors, seconds_to_duration
from poe_calibration.ros.files import read_goal_plan
from poe_calibration.ros.missing import missing_interface
from poe_calibration.ros.node import SAME_POSE

try:
    from control_msgs.action import FollowJointTrajectory
except ImportError as exc:
    raise missing_interface("control_msgs", exc) from None

if TYPE_CHECKING:
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.ros.node import CalibrationNode

Array = NDArray[np.float64]
SERVER_POLL_S = 0.05  # rclpy tells nothing when an action server appears: looked for
SERVER_WAIT_S = 10.0  # for the trajectory action server to appear
RESULT_MARGIN_S = 10.0  # beyond a move's duration before its goal counts as lost


class Canceled(Exception):
    """The run's goal was canceled."""


@dataclass
class _Run:
    goal_handle: ServerGoalHandle
    count: int = 0  # poses this run drives
    index: int = 0  # the pose being driven (row of the file)
    captured: int = 0
    skipped: list[tuple[int, str]] = field(default_factory=list)
    sample_of: dict[int, int] = field(default_factory=dict)  # row -> its sample's index
    trajectory: Any = None  # the FollowJointTrajectory goal handle in flight


class PlanRunner:
    """The ~/run_plan action server of ``node`` and its FollowJointTrajectory client."""

    def __init__(self, node: CalibrationNode) -> None:
        self.node = node
        self.access = node.access
        self._goal_lock = threading.Lock()
        self._goal: ServerGoalHandle | None = None  # the goal run now (or last)
        self._canceled = threading.Event()  # the goal run now was asked to cancel
        self._stopping = threading.Event()
        self._thread_of: threading.Thread | None = None
        self.trajectory_action = node.get_parameter("trajectory_action").value
        self.client = ActionClient(node, FollowJointTrajectory, self.trajectory_action)
        self.server = ActionServer(node, RunPlan, "~/run_plan", execute_callback=self._execute,
                                   goal_callback=self._on_goal,
                                   handle_accepted_callback=self._on_accepted,
                                   cancel_callback=self._on_cancel)

    def _param(self, name: str) -> Any:
        return self.node.get_parameter(name).value

    # -- the executor ----------------------------------------------------------------------

    def _busy(self) -> bool:
        return self._goal is not None and self._goal.is_active

    def _on_goal(self, goal: Any) -> GoalResponse:
        """One run at a time: a goal while another is active is rejected."""
        with self._goal_lock:
            if self._busy():
                self.node.get_logger().warning("run_plan goal rejected: a run is in "
                                               "progress")
                return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, handle: ServerGoalHandle) -> None:
        """The accepted goal becomes the one run (under the lock) and is executed."""
        with self._goal_lock:
            if not self._busy():
                self._goal = handle
                self._canceled.clear()
        handle.execute()

    def _on_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        if handle is self._goal:
            self._canceled.set()
            self.access.wake()
        return CancelResponse.ACCEPT

    async def _execute(self, handle: ServerGoalHandle) -> Any:
        result = empty_plan_result()
        outcome = "abort"
        try:
            if handle is not self._goal:  # accepted beside another (never on one thread)
                result.message = "rejected: a run is in progress"
            else:
                done = thread_future(self.node)
                self._thread_of = threading.Thread(target=self._thread, args=(handle, done),
                                                   name="plan", daemon=True)
                self._thread_of.start()
                outcome, result = await done
        except Exception as exc:  # a bug before or around the thread: end the goal
            self.node.get_logger().error(f"run_plan failed: {exc!r}")
            result.message = f"run_plan failed: {exc!r}"
        # (not reached when the executor shuts down under the await: rclpy ends the goal)
        if handle.is_active:
            {"succeed": handle.succeed, "abort": handle.abort,
             "canceled": handle.canceled}[outcome]()
        return result

    # -- the plan thread -------------------------------------------------------------------

    def _thread(self, handle: ServerGoalHandle, done: Any) -> None:
        result = empty_plan_result()
        run = _Run(handle)
        try:
            outcome = self._drive(run, handle.request, result)
        except Canceled:
            self._stop_arm(run)
            outcome, result.message = "canceled", "canceled: every sample is kept"
        except PoeCalibrationError as exc:
            outcome, result.message = "abort", str(exc)
        except Exception as exc:
            if not self._shutting_down():  # a bug: end the goal rather than leave it hanging
                self.node.get_logger().error(f"run_plan failed: {exc!r}")
                outcome, result.message = "abort", f"run_plan failed: {exc!r}"
            else:  # Ctrl-C took the executor away mid-call (it raises, from rclpy)
                self._stop_arm(run)
                outcome, result.message = "canceled", "canceled by shutdown: every sample is kept"
        result.samples = self._samples_held()
        result.captured, result.skipped = run.captured, len(run.skipped)
        result.skipped_indices = [i for i, _ in run.skipped]
        result.skipped_reasons = [r for _, r in run.skipped]
        self.node.get_logger().info(f"run_plan: {result.message}")
        try:
            done.set_result((outcome, result))
        except (AttributeError, RuntimeError):  # shutting down: no executor to end the goal
            if not self._shutting_down():
                raise

    def _shutting_down(self) -> bool:
        """Whether the node is being shut down: stop() was called, the context is shut
        down, or the executor is (Ctrl-C ends the spin before stop() is called)."""
        return (self._stopping.is_set() or not self.node.context.ok()
                or executor_gone(self.node))

    def _plan(self, goal: Any) -> Array:
        """The goal's poses (m, n; model units): its ``poses_file`` if it names one (a
        file :class:`~.files.GoalFiles` allows), else the ``planned_poses`` parameter's."""
        if goal.poses_file:
            path = self.node.goal_files.resolve(goal.poses_file, "poses_file")
            return read_goal_plan(path, "poses_file", self.node.model)
        planned = self.node.settings.planned_poses
        if planned is None:
            raise PoeCalibrationError("no poses: give poses_file, or set the planned_poses "
                                      "parameter")
        return read_goal_plan(planned, "parameter 'planned_poses'", self.node.model)

    def _drive(self, run: _Run, goal: Any, result: Any) -> str:
        """The whole run; the outcome ("succeed" or "abort") with ``result`` filled."""
        if not self._param("auto_capture"):
            raise PoeCalibrationError("run_plan needs auto_capture true (it waits for the "
                                      "stillness capture at each pose)")
        plan = self._plan(goal)
        calibrate, verify = verification_split(len(plan), int(goal.verification_count))
        todo_cal = self._not_held(plan, calibrate)
        todo_ver = self._not_held(plan, verify)
        run.count = len(todo_cal) + len(todo_ver)
        if not self._server_ready():
            raise PoeCalibrationError(f"no FollowJointTrajectory server at "
                                      f"{self.trajectory_action}")
        self._visit(run, plan, todo_cal)
        verifying = plan[verify]
        fit, _ = self._split_samples(run, plan, verify)
        result.message = f"{run.captured} poses captured, {len(run.skipped)} skipped"
        if not goal.identify:
            result.success = True
            return "succeed"
        self._feedback(run, "identifying")
        outcome, _ = self.node.identify("", exclude=verifying)  # this run's own outcome
        if not outcome.success or outcome.result is None:
            result.message += f"; identification failed: {outcome.message}"
            return "abort"
        nominal, calibrated = self.node.model, outcome.result.model
        plan_errors(result, "calibration", nominal, calibrated, fit)
        if len(verify):
            self._visit(run, plan, todo_ver, phase="verifying: ")
            _, held_out = self._split_samples(run, plan, verify)
            plan_errors(result, "verification", nominal, calibrated, held_out)
            result.verification_samples = len(held_out)
        mm = 1e3
        result.message += (f"; calibration RMS {result.calibration_rms_position_before * mm:.4g}"
                           f" -> {result.calibration_rms_position_after * mm:.4g} mm")
        if len(verify):
            result.message += (f"; verification ({result.verification_samples} poses) RMS "
                               f"{result.verification_rms_position_before * mm:.4g} -> "
                               f"{result.verification_rms_position_after * mm:.4g} mm")
        result.success = True
        return "succeed"

    # -- poses ------------------------------------------------------------------------------

    def _held(self) -> Samples:
        return self.access.samples()

    def _samples_held(self) -> int:
        return self.access.count()[1]

    def _not_held(self, plan: Array, rows: list[int]) -> list[int]:
        """The rows of ``plan`` no sample measured yet."""
        theta = self._held().theta
        if not len(theta):
            return list(rows)
        return [i for i in rows
                if not np.any(np.max(np.abs(theta - plan[i]), axis=1) < SAME_POSE)]

    def _split_samples(self, run: _Run, plan: Array,
                       verify: list[int]) -> tuple[Samples, Samples]:
        """(the samples of no verification pose, one sample of each verification pose
        measured): the sample this run captured there, else the newest within
        :data:`SAME_POSE` of it (an earlier run's)."""
        held = self._held()
        mask = np.zeros(len(held), dtype=bool)
        if not len(verify) or not len(held):
            return held, held.subset(mask)
        near = np.max(np.abs(held.theta[:, None, :] - plan[verify][None]), axis=2) < SAME_POSE
        chosen = np.zeros(len(held), dtype=bool)
        for j, row in enumerate(verify):
            hits = np.flatnonzero(near[:, j])
            index = run.sample_of.get(row, hits[-1] if len(hits) else -1)
            if 0 <= index < len(held):
                chosen[index] = True
        return held.subset(~(near.any(axis=1) | chosen)), held.subset(chosen)

    def _visit(self, run: _Run, plan: Array, rows: list[int], phase: str = "") -> None:
        """Drive to each of ``rows`` in a short-travel order and capture there."""
        if not rows:
            return
        si = self.node.model.joint_si_scale
        order = order_by_travel(plan[rows] * si, self._here())
        for k in order:
            run.index = rows[k]
            self._pose(run, plan[rows[k]] * si, phase)

    def _here(self) -> Array | None:
        """The newest joint positions (SI), None before the first joint state."""
        return self.access.latest_joints()

    def _pose(self, run: _Run, target: Array, phase: str) -> None:
        """One pose: move there, wait for its sample (or skip it, with the reason)."""
        bad = outside_limits(self.node.model, target)
        if bad:
            self._skip(run, f"outside the joint limits of {', '.join(bad)}", phase)
            return
        self._healthy(run)
        here = self._here()
        duration = move_time(target if here is None else here, target,
                             self._param("max_joint_speed"), self._param("min_move_time"))
        before = self._samples_held()
        self._feedback(run, phase + "moving")
        error = self._move(run, target, duration)
        if error:
            self._skip(run, error, phase)
            return
        self._feedback(run, phase + "settling")
        reason = self._settle(run, before)
        if reason:
            self._skip(run, reason, phase)
            return
        run.sample_of[run.index] = self._samples_held() - 1
        run.captured += 1
        self._feedback(run, phase + "captured")

    def _skip(self, run: _Run, reason: str, phase: str) -> None:
        run.skipped.append((run.index, reason))
        self.node.get_logger().warning(f"run_plan: pose {run.index} skipped: {reason}")
        self._feedback(run, f"{phase}skipped: {reason}")

    def _feedback(self, run: _Run, state: str) -> None:
        fb = RunPlan.Feedback(pose_index=run.index, pose_count=run.count,
                              samples=self._samples_held(), state=state)
        try:
            run.goal_handle.publish_feedback(fb)
        except Exception:
            if not rclpy.ok(context=self.node.context):  # Ctrl-C: the context is gone
                raise Canceled from None
            raise

    def _interrupted(self, run: _Run) -> bool:
        return (self._canceled.is_set() or run.goal_handle.is_cancel_requested
                or self._stopping.is_set())

    def _check_cancel(self, run: _Run) -> None:
        if self._interrupted(run):
            raise Canceled

    def stop(self, timeout: float = 10.0) -> None:
        """The node is shutting down: end a run as canceled (its samples are kept) and
        wait up to ``timeout`` s for the plan thread."""
        self._stopping.set()
        self.access.wake()
        thread = self._thread_of
        if thread is not None and thread.is_alive():
            thread.join(timeout=timeout)

    # -- the streams: pause while one is silent ----------------------------------------------

    def _silent(self, since: tuple[int, int]) -> str:
        """Why the data is not fit to capture: the streams that accepted no message
        since the counts ``since`` ("" when both did)."""
        now = self.access.accepted()
        silent = [name for name, a, b in zip(("joint states", "tracker"), since, now,
                                             strict=True) if b <= a]
        window = self._param("stale_timeout")
        return f"no {' and no '.join(silent)} for {window:g} s" if silent else ""

    def _healthy(self, run: _Run) -> None:
        """Return once both streams are alive (each accepted a message within
        ``stale_timeout``); meanwhile feedback ``paused: <reason>``."""
        while True:
            self._check_cancel(run)
            since = self.access.accepted()

            def back(since: tuple[int, int] = since) -> bool:
                now = self.access.accepted()
                return self._interrupted(run) or (now[0] > since[0] and now[1] > since[1])

            alive = self.access.wait_until(back, self._param("stale_timeout"))
            self._check_cancel(run)
            reason = "" if alive else self._silent(since)
            if not reason:
                return
            self._feedback(run, f"paused: {reason}")

    # -- the trajectory goal ------------------------------------------------------------------

    def _move(self, run: _Run, target: Array, duration: float) -> str:
        """Send the one-point trajectory and wait for its result; "" or why it failed."""
        goal = FollowJointTrajectory.Goal()
        goal.trajectory.joint_names = list(self.node.model.joint_names)
        goal.trajectory.points = [JointTrajectoryPoint(
            positions=[float(x) for x in target], velocities=[0.0] * len(target),
            time_from_start=seconds_to_duration(duration))]
        sent = self._call(self.client.send_goal_async, goal)
        # a cancel waits for the goal to be known (to stop it); a shutdown does not: the
        # server may be gone already (a launch stops every node at once)
        self._wait_future(sent, SERVER_WAIT_S)
        if not sent.done():
            self._check_cancel(run)
        handle = sent.result()
        if handle is None:
            return f"no answer to the trajectory goal within {SERVER_WAIT_S:g} s"
        if not handle.accepted:
            return "the trajectory goal was rejected"
        run.trajectory = handle
        got = self._call(handle.get_result_async)
        self._wait_future(got, duration + RESULT_MARGIN_S, run)
        self._check_cancel(run)
        run.trajectory = None
        if not got.done() or got.result() is None:
            return f"no trajectory result within {duration + RESULT_MARGIN_S:.3g} s"
        answer = got.result().result
        if answer.error_code != FollowJointTrajectory.Result.SUCCESSFUL:
            return (f"trajectory failed (error_code {answer.error_code}: "
                    f"{answer.error_string})")
        return ""

    def _call(self, request: Any, *args: Any) -> Any:
        """``request(*args)`` (an ActionClient call) made on the executor thread; the
        future it returns."""
        try:
            task = on_executor(self.node, request, *args)
        except ExecutorGone:  # Ctrl-C shut the executor down before stop() was called
            raise Canceled from None
        self._wait_future(task, SERVER_WAIT_S)
        if not task.done():
            if self._stopping.is_set():  # the executor is shutting down
                raise Canceled
            raise PoeCalibrationError("the node's executor did not run the request")
        return task.result()

    def _wait_future(self, future: Any, timeout: float, run: _Run | None = None) -> None:
        """Wait until ``future`` is done, ``timeout`` s passed, the node stops or (with
        ``run``) the run is canceled; its done callback wakes the wait."""
        future.add_done_callback(lambda _f: self.access.wake())
        self.access.wait_until(lambda: future.done() or self._stopping.is_set() or (
            run is not None and self._interrupted(run)), timeout)

    def _server_ready(self) -> bool:
        """Whether the trajectory action server is there (waited for up to
        SERVER_WAIT_S; rclpy signals nothing when it appears, so it is looked for)."""
        deadline = time.monotonic() + SERVER_WAIT_S
        while not self.client.server_is_ready():
            if time.monotonic() > deadline or self._stopping.wait(SERVER_POLL_S):
                return False
        return True

    def _settle(self, run: _Run, before: int) -> str:
        """Wait for a new sample; "" when one came, else why not. A stream silent for
        ``stale_timeout`` pauses the wait (the timeout starts again once it is back)."""
        timeout, stale = self._param("capture_timeout"), self._param("stale_timeout")
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            since = self.access.accepted()
            if self.access.wait_until(lambda: self._interrupted(run)
                                      or self._samples_held() > before, min(stale, left)):
                self._check_cancel(run)
                return ""
            reason = self._silent(since) if stale <= left else ""
            if reason:
                self._feedback(run, f"paused: {reason}")
                self._healthy(run)
                deadline = time.monotonic() + timeout
        return f"no still capture within {timeout:g} s ({self.access.why_not_captured()})"

    def _stop_arm(self, run: _Run) -> None:
        """Cancel the trajectory goal in flight (the arm stops where it is)."""
        if run.trajectory is not None:
            try:
                on_executor(self.node, run.trajectory.cancel_goal_async)
            except (AttributeError, RuntimeError):  # shutting down: the executor is gone
                self.node.get_logger().warning(
                    "shutting down with a trajectory goal in flight: the arm finishes "
                    "its last move to a planned pose (within the joint limits)")
            run.trajectory = None
