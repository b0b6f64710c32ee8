"""The calibration node (node name ``poe_calibration``): messages in, samples, a model out.

It converts messages and wires callbacks: what a sample is lives in
:mod:`poe_calibration.session`, the fit in :mod:`poe_calibration.core`, files in
:mod:`poe_calibration.io`, the parameters in :mod:`.parameters`. ROS input and output
are SI (REP 103); lengths are converted to the model's unit at the edge
(:mod:`.conversions` and the session's length scale).

Threads, and the one locked interface to the session between them
(:class:`~.access.SessionAccess`: ``self.access``; nothing else touches the session):

- the executor (single-threaded) runs ``~/capture``, ``~/reset``, the parameter services,
  the status and markers timers, and ``~/identify``'s callback, a coroutine that awaits
  the identify worker (:mod:`.actions`), so a long fit never blocks the executor;
- the stream pump drains the two stream subscriptions in batches (:mod:`.pump`, the one
  module that uses rclpy internals, and why: no supported executor keeps up at 1 kHz
  within 1.5x of its CPU, ``benchmarks/NODE.md``); where it is off (an rclpy it was not
  checked on) the executor runs the stream callbacks;
- the identify worker runs ``~/identify`` requests and ``auto_identify``, one at a time;
  shutting down waits for a running fit (every sample is in the log already);
- the ``~/run_plan`` thread (:mod:`.run_plan`).

Every time the node takes (receive times, stamps) comes from the node's clock, so
``use_sim_time`` holds throughout.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped
from poe_calibration_msgs.msg import CalibratedModel, CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from poe_calibration.errors import ConfigError, PoeCalibrationError
from poe_calibration.io.sample_log import SampleLog
from poe_calibration.ros import parameters as params
from poe_calibration.ros.access import SessionAccess
from poe_calibration.ros.actions import Worker, complete, thread_future
from poe_calibration.ros.conversions import (
    model_to_msg,
    msg_type_name,
    point_fields,
    pose_fields,
)
from poe_calibration.ros.files import GoalFiles
from poe_calibration.ros.identification import Outcome, identify_samples
from poe_calibration.ros.pump import StreamPump, group, recording
from poe_calibration.ros.startup import (
    load_nominal,
    open_log,
    open_recorder,
    read_plan,
    wait_for_description,
)
from poe_calibration.ros.status import Progress, status_message
from poe_calibration.session import CalibrationSession

if TYPE_CHECKING:
    from poe_calibration.io.bag_writer import BagRecorder
    from poe_calibration.session import CapturedSample

NODE_NAME = "poe_calibration"
RESULT_NAME = "RESULT.yaml"
WARN_THROTTLE_S = 2.0
STREAM_POLL_S = 0.005  # pump period: at 1 kHz about 5 messages a batch (queue depth 100)
STREAM_DEPTH = 100
SHOWN = 40  # characters of a peer's request text quoted back
# rad (or m): a sample this close to an excluded pose is left out; well above where an
# arm stops short of a trajectory goal, well below the spacing of planned poses
SAME_POSE = 1e-2


class CalibrationNode(Node):
    """Streams → session → samples → identification → CalibratedModel."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **(params.NODE_OPTIONS | kwargs))
        self._identifying = False
        self._identify_lock = threading.Lock()  # one identification at a time
        self._stopping = threading.Event()
        self._last_message = "starting"
        self._warn_due = 0.0  # dropped messages: the next warning not before (monotonic)
        self._log_warn_due = 0.0
        self._auto_due = 0  # auto_identify when the buffer holds this many (0: at N)
        self._captured: deque[str] = deque()  # what to say of each sample once logged
        self.recorder: BagRecorder | None = None
        self.log: SampleLog | None = None
        self.settings = params.validate(params.declare(self))
        if self.settings.model_path is None and not self.settings.robot_description:
            self.settings = replace(self.settings,
                                    robot_description=wait_for_description(self, self.settings))
        self.model = load_nominal(self.settings)
        self.targets = params.target_names(self.settings, self.model)
        self.log = open_log(self.settings, self.model, self.targets, self.get_logger().info)
        config = params.session_config(self.model, self.settings)
        try:
            session = CalibrationSession(self.model.joint_names, config, log=self.log,
                                         on_sample=self._on_sample,
                                         on_clock_jump=self._on_clock_jump,
                                         targets=self.targets,
                                         point_target=self.settings.point_target,
                                         tracker_frame=self.settings.measurement_frame or None,
                                         write_through=False)
        except PoeCalibrationError as exc:
            raise ConfigError(f"parameter 'sample_log' ({self.log.path}): {exc}") from exc
        session.time_offset = self.settings.time_offset
        self.access = SessionAccess(session, self.log, on_written=self._announce_samples,
                                    on_log_error=self._on_log_error)
        self.result_path = self.log.path.parent / RESULT_NAME
        self.goal_files = GoalFiles(self.log.path.parent, self.settings.plan_folder)
        self.recorder = open_recorder(self.settings)
        self.progress = Progress(self.model, self.access.samples(0, 0))
        self.progress.plan(self.settings.next_pose_candidates, self.settings.next_pose_seed,
                           self.settings.method)
        if self.settings.planned_poses is not None:
            self.progress.follow(read_plan(self.settings.planned_poses, self.model))
        self._wire()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._announce(config)

    def _announce(self, config: Any) -> None:
        assert self.log is not None
        resumed = self.access.count()[1]
        if resumed:
            self._last_message = f"resumed {resumed} samples from {self.log.path}"
            self.get_logger().warning(
                f"{self._last_message}: they count towards this calibration (-p resume:=false "
                "archives them and starts empty, -p session_name:=<new> starts another)")
        else:
            self._last_message = f"logging samples to {self.log.path}"
        self.get_logger().info(
            f"model {self.model.name} ({self.model.n} joints, {self.model.length_unit}); "
            f"still below {config.pose_still_tol_position:.3g} m / "
            f"{config.pose_still_tol_orientation:.3g} rad over {config.window:g} s; "
            f"stamps up to {config.max_stamp_lead:g} s ahead of the node's clock; "
            f"{self._last_message}"
            + (f"; recording to {self.recorder.path}" if self.recorder else ""))

    # -- wiring -------------------------------------------------------------------------

    def _wire(self) -> None:
        s = self.settings
        stream_qos = QoSProfile(depth=STREAM_DEPTH,
                                reliability=QoSReliabilityPolicy.BEST_EFFORT,
                                durability=QoSDurabilityPolicy.VOLATILE)
        latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                             durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        streams = group()
        self.pump = StreamPump(STREAM_POLL_S, self.get_logger())
        measured = ((PointStamped, s.point_topic, self._on_point) if self.targets is not None
                    else (PoseStamped, s.pose_topic, self._on_pose))
        for msg_type, topic, handler in ((JointState, s.joint_state_topic, self._on_joint_state),
                                         measured):
            callback: Callable[[Any], None] = handler
            if self.recorder is not None:
                name = self.resolve_topic_name(topic)
                self.recorder.add_topic(name, msg_type_name(msg_type))
                callback = recording(self.recorder, name, msg_type, self._now_ns, handler)
            sub = self.create_subscription(msg_type, topic, callback, stream_qos,
                                           callback_group=streams,
                                           raw=self.recorder is not None)
            self.pump.add(sub, callback)
        self.create_service(Trigger, "~/capture", self._on_capture)
        self.create_service(Trigger, "~/reset", self._on_reset)
        # a coroutine awaiting the worker: several requests may wait, none blocks
        self.create_service(Identify, "~/identify", self._on_identify,
                            callback_group=ReentrantCallbackGroup())
        self.worker = Worker("identify", self.get_logger())
        self.model_pub = self.create_publisher(CalibratedModel, "~/calibrated_model", latched)
        self.status_pub = self.create_publisher(CalibrationStatus, "~/status", 10)
        self.status_timer = self.create_timer(s.status_period, self.publish_status)
        self.plan_runner = self._optional("run_plan", "PlanRunner", "~/run_plan not served")
        self.view = self._optional("markers", "SessionView",
                                   "~/markers and /tf_static not published")

    def _optional(self, module: str, name: str, without: str) -> Any:
        """``name`` of :mod:`.run_plan` (~/run_plan) or :mod:`.markers` (~/markers,
        /tf_static) made for this node; None, said once, without control_msgs or
        tf2_msgs."""
        import importlib

        try:
            made = getattr(importlib.import_module(f"poe_calibration.ros.{module}"), name)
        except ImportError as exc:
            self.get_logger().warning(f"{without}: {exc}")
            return None
        return made(self)

    def start(self) -> None:
        """Start the stream pump and the identify worker (the executor spins the rest)."""
        self.pump.start()
        self.worker.start()

    def stop(self) -> None:
        """Stop the threads (a running fit is waited for), then close the sample log
        (what is pending written first) and the bag."""
        self._stopping.set()
        if getattr(self, "plan_runner", None) is not None:
            self.plan_runner.stop()
        if getattr(self, "pump", None) is not None:
            self.pump.stop()
        if getattr(self, "worker", None) is not None:
            if self._identifying:
                self.get_logger().info("waiting for the running identification to end "
                                       "(every sample is in the log already)")
            self.worker.stop()
        if getattr(self, "access", None) is not None:
            self.access.close_log()
        elif self.log is not None:
            self.log.close()
        if self.recorder is not None:
            self.recorder.close()
            self.get_logger().info(f"recorded {self.recorder.message_count} messages to "
                                   f"{self.recorder.path}")

    # -- parameters ---------------------------------------------------------------------

    def _values(self, changes: Sequence[Parameter] = ()) -> dict[str, Any]:
        """The parameters' current values, with ``changes`` applied."""
        values = {name: self.get_parameter(name).value for name in params.PARAMETERS}
        return values | {p.name: p.value for p in changes if p.name in params.PARAMETERS}

    def _check_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        """rclpy's set-parameters callback: refuse, with the reason, a change that
        :func:`.parameters.validate` or the session's settings refuse."""
        try:
            settings = params.validate(self._values(changes))
            params.session_config(self.model, settings)
            params.target_names(settings, self.model)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changes: list[Parameter]) -> None:
        """After a change was accepted: the new settings take effect now."""
        old, new = self.settings, params.validate(self._values())
        self.settings = new
        self.access.configure(
            time_offset=new.time_offset if new.time_offset != old.time_offset else None,
            point_target=new.point_target if new.point_target != old.point_target else None,
            config=(params.session_config(self.model, new) if new.session != old.session
                    else None),
            tracker_frame=(new.measurement_frame
                           if new.measurement_frame != old.measurement_frame else None))
        if new.status_period != old.status_period:
            self.status_timer.timer_period_ns = round(new.status_period * 1e9)
        if (new.method, new.next_pose_candidates, new.next_pose_seed) != (
                old.method, old.next_pose_candidates, old.next_pose_seed):
            self.progress.plan(new.next_pose_candidates, new.next_pose_seed, new.method)
        if new.auto_identify != old.auto_identify:
            self._auto_due = 0
        self._last_message = "parameters set: " + ", ".join(
            f"{p.name}={p.value}" for p in changes)
        self.get_logger().info(self._last_message)

    # -- streams (the pump thread) ------------------------------------------------------

    # Each message goes to the session with its own fields and receive time: the session
    # applies the message rules (poe_calibration.session.messages), exactly as for a
    # replayed bag. A dropped message costs a counter and, at most every
    # WARN_THROTTLE_S, a log line: a flood of bad messages stays cheap.

    def _on_joint_state(self, msg: JointState, received_ns: int | None = None) -> None:
        stamp = msg.header.stamp
        self._feed("joint state", self.access.receive_joint_state, stamp.sec, stamp.nanosec,
                   self._received(received_ns), msg.name, msg.position)

    def _on_pose(self, msg: PoseStamped, received_ns: int | None = None) -> None:
        stamp = msg.header.stamp
        self._feed("pose", self.access.receive_pose, stamp.sec, stamp.nanosec,
                   self._received(received_ns), *pose_fields(msg)[1:], msg.header.frame_id)

    def _on_point(self, msg: PointStamped, received_ns: int | None = None) -> None:
        stamp = msg.header.stamp
        self._feed("point", self.access.receive_point, stamp.sec, stamp.nanosec,
                   self._received(received_ns), *point_fields(msg)[1:])

    def _received(self, received_ns: int | None) -> int:
        """The recorder's log time, else now (both the node's clock)."""
        return self._now_ns() if received_ns is None else received_ns

    def _feed(self, stream: str, receive: Callable[..., str | None], *fields: Any) -> None:
        try:
            reason = receive(*fields)
        except (OSError, PoeCalibrationError) as exc:
            self._warn(f"{stream} message not taken: {exc}")
            return
        if reason is not None:
            self._reject(stream, reason)

    def _now_ns(self) -> int:
        """Now on the node's clock (ns): ROS time, sim time under ``use_sim_time``."""
        return self.get_clock().now().nanoseconds

    def _on_clock_jump(self, stream: str) -> None:
        self._last_message = f"{stream} stamps jumped back in time: buffered streams cleared"
        self.get_logger().warning(self._last_message)

    def _reject(self, stream: str, reason: str) -> None:
        """A dropped message: counted by the session; said at most every
        WARN_THROTTLE_S with the counts so far."""
        now = time.monotonic()
        if now < self._warn_due:
            return
        self._warn_due = now + WARN_THROTTLE_S
        counts = {k: v for k, v in self.access.status().rejected.items() if v}
        hint = {"unknown_target": f"the model's targets are {', '.join(self.targets or ())}",
                "future_stamp": f"stamped more than max_stamp_lead = "
                                f"{self.settings.session['max_stamp_lead']:g} s after the "
                                "node's clock (clocks not synchronised? time_offset?)",
                "wrong_frame": f"not in the tracker frame {self.access.tracker_frame!r} "
                               "(measurement_frame)"}.get(reason)
        self.get_logger().warning(
            f"dropped a {stream} message ({reason}{': ' + hint if hint else ''}); dropped "
            "so far: " + ", ".join(f"{k} {v}" for k, v in counts.items()))

    def _warn(self, text: str) -> None:
        self._last_message = text
        self.get_logger().error(text, throttle_duration_sec=WARN_THROTTLE_S)

    def _announce_samples(self, count: int) -> None:
        """``count`` more samples are in the log: say so, in order."""
        for _ in range(min(count, len(self._captured))):
            self.get_logger().info(self._captured.popleft())

    def _on_log_error(self, error: str, unsaved: int) -> None:
        """A sample log write failed (a full disk, a read-only folder): said, throttled;
        the samples stay in memory and ~/status says so until a write succeeds."""
        now = time.monotonic()
        if now < self._log_warn_due:
            return
        self._log_warn_due = now + WARN_THROTTLE_S
        self.get_logger().error(self.access.log_problem() or error)

    def _on_sample(self, sample: CapturedSample) -> None:
        """The session stored ``sample`` (called under the session lock); it is
        announced once it is in the log (:meth:`_announce_samples`)."""
        self.access.sample_stored(sample)
        count = self.access.count()[1]
        self._last_message = f"sample {count} captured"
        self._captured.append(f"sample {count} captured ({sample.n_joint_states} joint "
                              f"states, {sample.n_poses} poses averaged)")
        s = self.settings
        # every auto_identify samples, the first at that many (and as ~/identify takes)
        if s.auto_identify and count >= max(self._auto_due or s.auto_identify,
                                            self.progress.min_samples(s.method, s.min_samples)):
            self._auto_due = count + s.auto_identify
            self.worker.submit(self._auto_identify)

    # -- services -----------------------------------------------------------------------

    def _on_capture(self, request: Trigger.Request,
                    response: Trigger.Response) -> Trigger.Response:
        try:
            self.pump.drain()  # the newest data first
            sample, count = self.access.capture_now()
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
            archived = self.access.reset()
        except (OSError, PoeCalibrationError) as exc:
            response.success, response.message = False, f"reset refused: {exc}"
            return response
        self._auto_due = 0
        response.success = True
        response.message = f"buffer emptied; the previous log is kept as {archived}"
        self._last_message = response.message
        self.get_logger().info(response.message)
        return response

    # -- identification (the identify worker) -------------------------------------------

    async def _on_identify(self, request: Identify.Request,
                           response: Identify.Response) -> Identify.Response:
        """~/identify: the request goes to the worker; the executor goes on meanwhile."""
        done = thread_future(self)
        self.worker.submit(lambda: complete(done, lambda: self.identify(
            request.method, compliance=request.compliance), self._failed))
        outcome, model = await done
        response.success, response.message = outcome.success, outcome.message
        if model is not None:
            response.model = model
        return response

    def _failed(self, exc: Exception) -> tuple[Outcome, None]:
        """A bug in an identification: the answer says so, the node goes on."""
        self.get_logger().error(f"identification failed: {exc!r}")
        return Outcome(False, f"identification failed: {exc!r}"), None

    def _auto_identify(self) -> None:
        outcome, _ = self.identify("")
        if not outcome.success:
            self.get_logger().warning(f"auto_identify: {outcome.message}")

    def identify(self, method: str = "", exclude: Any = None, compliance: str = ""
                 ) -> tuple[Outcome, CalibratedModel | None]:
        """Identify from the samples held now: this call's own outcome and model message.

        Success publishes the model on ``~/calibrated_model`` (latched), writes
        RESULT.yaml beside the sample log and makes it the model ``~/markers`` draws.
        ``method``, ``compliance`` empty: the node's parameters (both are a peer's
        text: checked first). ``exclude`` (k, n; model units): samples at these joint
        poses are left out (``~/run_plan``'s verification poses).
        """
        from poe_calibration.core.model.compliance import MODES

        s = self.settings
        method = method or s.method
        if method not in params.METHODS or compliance not in ("", *MODES):
            bad, name, allowed = ((method, "method", params.METHODS)
                                  if method not in params.METHODS
                                  else (compliance, "compliance", MODES))
            return Outcome(False, f"unknown {name} {bad[:SHOWN]!r}; expected one of "
                           f"{', '.join(allowed)} (or empty for the node's parameter)"), None
        samples = self.access.samples()
        if exclude is not None and len(exclude) and len(samples):
            near = np.max(np.abs(samples.theta[:, None, :] - exclude[None]), axis=2)
            samples = samples.subset(~np.any(near < SAME_POSE, axis=1))
        need = self.progress.min_samples(method, s.min_samples)
        if len(samples) < need:
            why = (": the frames alone need them to be fitted and checked on held-out "
                   "folds" if method == "auto" else
                   ": twice as many equations as parameters and 2 per joint, so the fit can "
                   "estimate the noise and check itself")
            text = (f"too few samples: have {len(samples)}, need at least {need} "
                    f"({need - len(samples)} more)" + ("" if s.min_samples else (
                        why + " (a positive min_samples overrides)")))
            self.get_logger().warning(f"~/identify refused: {text}")
            return Outcome(False, text), None
        with self._identify_lock:
            self._identifying = True
            self._last_message = f"identifying from {len(samples)} samples ({method})"
            try:
                outcome = identify_samples(self.model, samples, method, s, self.result_path,
                                           str(self.log.path if self.log else ""),
                                           self.get_logger().info, compliance)
            finally:
                self._identifying = False
        msg = None if outcome.result is None else model_to_msg(
            outcome.result.model, outcome.result, frame_id=self.access.tracker_frame,
            stamp=self.get_clock().now().to_msg())
        if outcome.success and outcome.result is not None:
            self.access.calibrated_with(outcome.result.model)
            if not self._stopping.is_set():
                self.model_pub.publish(msg)
            self._last_message = outcome.message
            self.get_logger().info(outcome.message)
        else:
            self.get_logger().warning(f"~/identify: {outcome.message}")
        return outcome, msg

    # -- status (the executor's timer) --------------------------------------------------

    def build_status(self) -> CalibrationStatus:
        """The current CalibrationStatus."""
        status = self.access.status()
        generation, _, samples = self.access.snapshot(0, None)
        msg = status_message(self.progress, self.settings.method, self.settings.min_samples,
                             status, samples, generation)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.access.tracker_frame
        msg.identifying = self._identifying
        msg.last_message = self.access.log_problem() or self._last_message
        return msg

    def publish_status(self) -> None:
        """Timer callback: retry a failed log write if due (the streams may be silent),
        update the next pose if due, publish ~/status."""
        self.access.write_log()
        try:
            self.progress.update_next_pose(self.access.snapshot,
                                           self.settings.next_pose_period)
        except Exception as exc:  # (out of memory, a bug): the status goes out all the same
            self.get_logger().error(f"next pose not computed: {exc!r}",
                                    throttle_duration_sec=WARN_THROTTLE_S)
        self.status_pub.publish(self.build_status())
