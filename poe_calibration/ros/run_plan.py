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
"""

from __future__ import annotations

import math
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
from poe_calibration.ros.actions import on_executor, thread_future
from poe_calibration.ros.conversions import seconds_to_stamp
from poe_calibration.ros.missing import missing_interface
from poe_calibration.ros.node import SAME_POSE

try:
    from control_msgs.action import FollowJointTrajectory
except ImportError as exc:
    raise missing_interface("control_msgs", exc) from None

if TYPE_CHECKING:
    from poe_calibration.core.analysis.metrics import Evaluation
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.ros.node import CalibrationNode

Array = NDArray[np.float64]
POLL_S = 0.02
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
        self._busy = threading.Lock()  # taken when a goal is accepted, until its result
        self._stopping = threading.Event()
        self._thread_of: threading.Thread | None = None
        self.trajectory_action = node.get_parameter("trajectory_action").value
        self.client = ActionClient(node, FollowJointTrajectory, self.trajectory_action)
        self.server = ActionServer(node, RunPlan, "~/run_plan", execute_callback=self._execute,
                                   goal_callback=self._on_goal,
                                   cancel_callback=lambda _h: CancelResponse.ACCEPT)

    def _param(self, name: str) -> Any:
        return self.node.get_parameter(name).value

    # -- the executor ----------------------------------------------------------------------

    def _on_goal(self, goal: Any) -> GoalResponse:
        """One run at a time: a goal while another runs is rejected."""
        if not self._busy.acquire(blocking=False):
            self.node.get_logger().warning("run_plan goal rejected: a run is in progress")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _execute(self, handle: ServerGoalHandle) -> Any:
        done = thread_future(self.node)
        self._thread_of = threading.Thread(target=self._thread, args=(handle, done),
                                           name="plan", daemon=True)
        self._thread_of.start()
        outcome, result = await done
        {"succeed": handle.succeed, "abort": handle.abort,
         "canceled": handle.canceled}[outcome]()
        return result

    # -- the plan thread -------------------------------------------------------------------

    def _thread(self, handle: ServerGoalHandle, done: Any) -> None:
        result = RunPlan.Result()
        for name in ("calibration", "verification"):
            for what in ("position", "orientation"):
                for when in ("before", "after"):
                    setattr(result, f"{name}_rms_{what}_{when}", math.nan)
        run = _Run(handle)
        try:
            try:
                outcome = self._drive(run, handle.request, result)
            except Canceled:
                self._stop_arm(run)
                outcome, result.message = "canceled", "canceled: every sample is kept"
            except PoeCalibrationError as exc:
                outcome, result.message = "abort", str(exc)
            except Exception as exc:  # a bug: end the goal rather than leave it hanging
                self.node.get_logger().error(f"run_plan failed: {exc!r}")
                outcome, result.message = "abort", f"run_plan failed: {exc!r}"
        finally:
            self._busy.release()
        result.samples = self._samples_held()
        result.captured, result.skipped = run.captured, len(run.skipped)
        result.skipped_indices = [i for i, _ in run.skipped]
        result.skipped_reasons = [r for _, r in run.skipped]
        self.node.get_logger().info(f"run_plan: {result.message}")
        try:
            done.set_result((outcome, result))
        except (AttributeError, RuntimeError):  # shutting down: no executor to end the goal
            if not self._stopping.is_set():
                raise

    def _plan(self, goal: Any) -> Array:
        """The goal's poses (m, n; model units)."""
        from poe_calibration.ros.parameters import resolve_file
        from poe_calibration.ros.startup import read_plan

        source = goal.poses_file or self._param("planned_poses")
        if not source:
            raise PoeCalibrationError("no poses: give poses_file, or set the planned_poses "
                                      "parameter")
        return read_plan(resolve_file(source, "poses_file"), self.node.model)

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
        if not self.client.wait_for_server(timeout_sec=SERVER_WAIT_S):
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
        success, message, _ = self.node.identify("", exclude=verifying)
        outcome = self.node.last_outcome
        if not success or outcome is None or outcome.result is None:
            result.message += f"; identification failed: {message}"
            return "abort"
        nominal, calibrated = self.node.model, outcome.result.model
        self._errors(result, "calibration", nominal, calibrated, fit)
        if len(verify):
            self._visit(run, plan, todo_ver, phase="verifying: ")
            _, held_out = self._split_samples(run, plan, verify)
            if len(held_out):
                self._errors(result, "verification", nominal, calibrated, held_out)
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
        with self.node.buffer_lock:
            return self.node.session.samples()

    def _samples_held(self) -> int:
        with self.node.buffer_lock:
            return len(self.node.session.buffer)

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
        with self.node.buffer_lock:
            joints = self.node.session.collector.buffers[0]
            return joints.latest().copy() if len(joints) else None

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

    def _check_cancel(self, run: _Run) -> None:
        if run.goal_handle.is_cancel_requested or self._stopping.is_set():
            raise Canceled

    def stop(self, timeout: float = 10.0) -> None:
        """The node is shutting down: end a run as canceled (its samples are kept) and
        wait up to ``timeout`` s for the plan thread."""
        self._stopping.set()
        thread = self._thread_of
        if thread is not None and thread.is_alive():
            thread.join(timeout=timeout)

    # -- the streams: pause while one is silent ----------------------------------------------

    def _silent(self) -> str:
        """Why the data is not fit to capture now ("" when it is)."""
        window = self._param("stale_timeout")
        first = self.node.session.status()
        deadline = time.monotonic() + window
        while time.monotonic() < deadline:
            time.sleep(POLL_S)
            now = self.node.session.status()
            if now.joint_states > first.joint_states and now.poses > first.poses:
                return ""
        now = self.node.session.status()
        silent = [name for name, a, b in (("joint states", first.joint_states, now.joint_states),
                                          ("tracker", first.poses, now.poses)) if b <= a]
        return f"no {' and no '.join(silent)} for {window:g} s" if silent else ""

    def _healthy(self, run: _Run) -> None:
        """Return once both streams are alive; meanwhile feedback ``paused: <reason>``."""
        reason = self._silent()
        while reason:
            self._check_cancel(run)
            self._feedback(run, f"paused: {reason}")
            reason = self._silent()

    # -- the trajectory goal ------------------------------------------------------------------

    def _move(self, run: _Run, target: Array, duration: float) -> str:
        """Send the one-point trajectory and wait for its result; "" or why it failed."""
        goal = FollowJointTrajectory.Goal()
        goal.trajectory.joint_names = list(self.node.model.joint_names)
        goal.trajectory.points = [JointTrajectoryPoint(
            positions=[float(x) for x in target], velocities=[0.0] * len(target),
            time_from_start=_duration(duration))]
        sent = self._call(self.client.send_goal_async, goal)
        # a cancel waits for the goal to be known (to stop it); a shutdown does not: the
        # server may be gone already (a launch stops every node at once)
        _wait_for(sent.done, SERVER_WAIT_S, self._stopping)
        if not sent.done():
            self._check_cancel(run)
        handle = sent.result()
        if handle is None:
            return f"no answer to the trajectory goal within {SERVER_WAIT_S:g} s"
        if not handle.accepted:
            return "the trajectory goal was rejected"
        run.trajectory = handle
        got = self._call(handle.get_result_async)
        self._wait(run, got.done, duration + RESULT_MARGIN_S)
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
        task = on_executor(self.node, request, *args)
        _wait_for(task.done, SERVER_WAIT_S, self._stopping)
        if not task.done():
            if self._stopping.is_set():  # the executor is shutting down
                raise Canceled
            raise PoeCalibrationError("the node's executor did not run the request")
        return task.result()

    def _wait(self, run: _Run, done: Any, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self._check_cancel(run)
            time.sleep(POLL_S)

    def _settle(self, run: _Run, before: int) -> str:
        """Wait for a new sample; "" when one came, else why not."""
        timeout = self._param("capture_timeout")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._check_cancel(run)
            if self._samples_held() > before:
                return ""
            reason = self._silent()  # also the wait between looks
            if reason:  # paused: the timeout starts again once the data is back
                self._feedback(run, f"paused: {reason}")
                self._healthy(run)
                deadline = time.monotonic() + timeout
        with self.node.buffer_lock:
            collector = self.node.session.collector
            why = collector.why_not_captured(collector.last_joint_stamp)
        return f"no still capture within {timeout:g} s ({why})"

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

    # -- the errors ---------------------------------------------------------------------------

    def _errors(self, result: Any, name: str, nominal: Any, calibrated: Any,
                samples: Samples) -> None:
        from poe_calibration.core.analysis.metrics import evaluate

        if not len(samples):
            return
        scale = self.node.model.metres_per_unit
        for when, model in (("before", nominal), ("after", calibrated)):
            e: Evaluation = evaluate(model, samples)
            setattr(result, f"{name}_rms_position_{when}", e.rms_position * scale)
            setattr(result, f"{name}_rms_orientation_{when}", e.rms_orientation)


def _wait_for(done: Any, timeout: float, stop: threading.Event) -> None:
    """Wait until ``done()``, ``timeout`` s passed or ``stop`` is set (the node shuts
    down: nothing the plan thread waits for may hold its exit)."""
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline and not stop.is_set():
        time.sleep(POLL_S)


def _duration(seconds: float) -> Any:
    from builtin_interfaces.msg import Duration

    stamp = seconds_to_stamp(seconds)
    return Duration(sec=stamp.sec, nanosec=stamp.nanosec)
