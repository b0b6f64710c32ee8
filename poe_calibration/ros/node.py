"""The calibration node (node name ``poe_calibration``): messages in, samples, a model out.

It converts messages and wires callbacks: what a sample is lives in
:mod:`poe_calibration.session`, the fit in :mod:`poe_calibration.core`, files in
:mod:`poe_calibration.io`, the parameters in :mod:`.parameters`. ROS input and output
are SI (REP 103); lengths are converted to the model's unit at the edge
(:mod:`.conversions` and the session's length scale).

Threads (a lock guards the session between them):

- the executor (single-threaded) runs ``~/capture``, ``~/reset``, the parameter services
  and the status timer;
- the stream pump drains the two stream subscriptions in batches (:mod:`.pump`, the one
  module that uses rclpy internals, and why: no supported executor keeps up at 1 kHz
  within 1.5x of its CPU, ``benchmarks/NODE.md``);
- the identify worker answers ``~/identify`` and runs ``auto_identify``, so a long
  identification never delays the streams or ``~/capture``.

Every time the node takes (receive times, stamps) comes from the node's clock, so
``use_sim_time`` holds throughout.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped
from poe_calibration_msgs.msg import CalibratedModel, CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from poe_calibration.errors import ConfigError, PoeCalibrationError
from poe_calibration.io.sample_log import SampleLog
from poe_calibration.ros import parameters as params
from poe_calibration.ros.conversions import (
    model_to_msg,
    msg_type_name,
    point_fields,
    pose_fields,
)
from poe_calibration.ros.identification import identify_samples
from poe_calibration.ros.pump import ServiceWorker, StreamPump, group, recording
from poe_calibration.ros.startup import (
    load_nominal,
    open_log,
    open_recorder,
    read_plan,
    wait_for_description,
)
from poe_calibration.ros.status import Progress
from poe_calibration.session import REJECTION_REASONS, CalibrationSession

if TYPE_CHECKING:
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.io.bag_writer import BagRecorder
    from poe_calibration.session import CapturedSample

NODE_NAME = "poe_calibration"
RESULT_NAME = "RESULT.yaml"
WARN_THROTTLE_S = 2.0
STREAM_POLL_S = 0.005  # pump period: at 1 kHz about 5 messages a batch (queue depth 100)
STREAM_DEPTH = 100
SERVICE_POLL_S = 0.02  # how often the identify worker looks for a request
# rad (or m): a sample this close to an excluded pose is left out; well above where an
# arm stops short of a trajectory goal, well below the spacing of planned poses
SAME_POSE = 1e-2


class CalibrationNode(Node):
    """Streams → session → samples → identification → CalibratedModel."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **(params.NODE_OPTIONS | kwargs))
        self._lock = threading.Lock()
        # the session's lock, for the run and the markers that read its samples
        self.buffer_lock = self._lock
        self._identifying = False
        self._identify_lock = threading.Lock()  # one identification at a time
        self._last_message = "starting"
        self._frame_id = ""
        self.last_outcome: Any = None  # the newest identification's Outcome
        self._generation = 0  # sample sets: ~/reset starts the next
        self._auto_due = 0  # auto_identify when the buffer holds this many samples
        self.recorder: BagRecorder | None = None
        self.log: SampleLog | None = None
        self.settings = params.validate(params.declare(self))
        if self.settings.model_path is None and not self.settings.robot_description:
            self.settings = replace(self.settings,
                                    robot_description=wait_for_description(self, self.settings))
        self.model = load_nominal(self.settings)
        self._scale = self.model.metres_per_unit
        self.targets = params.target_names(self.settings, self.model)
        self.log = open_log(self.settings, self.model, self.targets, self.get_logger().info)
        config = params.session_config(self.model, self.settings)
        try:
            self.session = CalibrationSession(self.model.joint_names, config, log=self.log,
                                              on_sample=self._on_sample,
                                              on_clock_jump=self._on_clock_jump,
                                              targets=self.targets,
                                              point_target=self.settings.point_target)
        except PoeCalibrationError as exc:
            raise ConfigError(f"parameter 'sample_log' ({self.log.path}): {exc}") from exc
        self.session.time_offset = self.settings.time_offset
        self.result_path = self.log.path.parent / RESULT_NAME
        self.recorder = open_recorder(self.settings)
        self.progress = Progress(self.model, self.session.samples(0, 0))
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
        resumed = len(self.session.buffer)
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
        identify = self.create_service(Identify, "~/identify", self._on_identify,
                                       callback_group=group())
        self.worker = ServiceWorker(identify, self._on_identify, SERVICE_POLL_S,
                                    self.get_logger())
        self.model_pub = self.create_publisher(CalibratedModel, "~/calibrated_model", latched)
        self.status_pub = self.create_publisher(CalibrationStatus, "~/status", 10)
        self.status_timer = self.create_timer(s.status_period, self.publish_status)
        self.plan_runner = self._plan_runner()
        self.view = self._session_view()

    def _session_view(self) -> Any:
        """~/markers and /tf_static (:mod:`.markers`); None, said once, without tf2_msgs."""
        try:
            from poe_calibration.ros.markers import SessionView
        except ImportError as exc:
            self.get_logger().warning(f"~/markers and /tf_static not published: {exc}")
            return None
        return SessionView(self)

    def _plan_runner(self) -> Any:
        """~/run_plan (:mod:`.run_plan`); None, said once, without control_msgs."""
        try:
            from poe_calibration.ros.run_plan import PlanRunner
        except ImportError as exc:
            self.get_logger().warning(f"~/run_plan not served: {exc}")
            return None
        return PlanRunner(self)

    def start(self) -> None:
        """Start the stream pump and the identify worker (the executor spins the rest)."""
        self.pump.start()
        self.worker.start()

    def stop(self) -> None:
        """Stop the threads, then close the sample log and the bag."""
        if getattr(self, "plan_runner", None) is not None:
            self.plan_runner.stop()
        self.pump.stop()
        self.worker.stop()
        if self.log is not None:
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
        if new.time_offset != old.time_offset:
            with self._lock:
                self.session.time_offset = new.time_offset
        if new.point_target != old.point_target:
            with self._lock:
                self.session.point_target = new.point_target or None
        if new.session != old.session:
            config = params.session_config(self.model, new)
            with self._lock:
                self.session.reconfigure(config)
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
    # applies the stamp and target rules (poe_calibration.session.messages), exactly as
    # for a replayed bag.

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
        without a recorder was received now (the node's clock, as the recorder's log
        time)."""
        received = self._now_ns() if received_ns is None else received_ns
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

    def _now_ns(self) -> int:
        """Now on the node's clock (ns): ROS time, sim time under ``use_sim_time``."""
        return self.get_clock().now().nanoseconds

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
        s = self.settings
        if s.auto_identify and count >= max(self._auto_due,
                                            self.progress.min_samples(s.method, s.min_samples)):
            self._auto_due = count + s.auto_identify
            self.worker.submit(self._auto_identify)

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
                self._auto_due = 0
        except (OSError, PoeCalibrationError) as exc:
            response.success, response.message = False, f"reset failed: {exc}"
            return response
        response.success = True
        response.message = f"buffer emptied; the previous log is kept as {archived}"
        self._last_message = response.message
        self.get_logger().info(response.message)
        return response

    # -- identification (the identify worker) -------------------------------------------

    def _on_identify(self, request: Identify.Request,
                     response: Identify.Response) -> Identify.Response:
        response.success, response.message, model = self.identify(
            request.method, compliance=request.compliance)
        if model is not None:
            response.model = model
        return response

    def _auto_identify(self) -> None:
        success, message, _ = self.identify("")
        if success:
            return
        self.get_logger().warning(f"auto_identify: {message}")

    def identify(self, method: str, exclude: Any = None, compliance: str = ""
                 ) -> tuple[bool, str, CalibratedModel | None]:
        """Identify from the samples buffered now; (success, message, model message).

        Success publishes the model on ``~/calibrated_model`` (latched) and writes
        RESULT.yaml beside the sample log. ``method``, ``compliance`` empty: the node's
        parameters. ``exclude`` (k, n; model units): samples at these joint poses are
        left out (``~/run_plan``'s verification poses). ``last_outcome`` keeps the outcome.
        """
        s = self.settings
        method = method or s.method
        if method not in params.METHODS:
            return False, (f"unknown method {method!r}; expected one of "
                           f"{', '.join(params.METHODS)} (or empty for the node's parameter)"), None
        with self._lock:
            samples = self.session.samples()
        if exclude is not None and len(exclude) and len(samples):
            near = np.max(np.abs(samples.theta[:, None, :] - exclude[None]), axis=2)
            samples = samples.subset(~np.any(near < SAME_POSE, axis=1))
        need = self.progress.min_samples(method, s.min_samples)
        if len(samples) < need:
            text = (f"too few samples: have {len(samples)}, need at least {need} "
                    f"({need - len(samples)} more)" + ("" if s.min_samples else (
                        ": twice as many equations as parameters and 2 per joint, so the "
                        "fit can estimate the noise and check itself (a positive "
                        "min_samples overrides)")))
            self.get_logger().warning(f"~/identify refused: {text}")
            return False, text, None
        with self._identify_lock:
            self._identifying = True
            self._last_message = f"identifying from {len(samples)} samples ({method})"
            try:
                outcome = identify_samples(self.model, samples, method, s, self.result_path,
                                           str(self.log.path if self.log else ""),
                                           self.get_logger().info, compliance)
            finally:
                self._identifying = False
        self.last_outcome = outcome
        msg = None if outcome.result is None else model_to_msg(
            outcome.result.model, outcome.result, frame_id=self._frame_id,
            stamp=self.get_clock().now().to_msg())
        if outcome.success:
            self.model_pub.publish(msg)
            self._last_message = outcome.message
            self.get_logger().info(outcome.message)
        else:
            self.get_logger().warning(f"~/identify: {outcome.message}")
        return outcome.success, outcome.message, msg

    # -- status (the executor's timer) --------------------------------------------------

    def _snapshot(self, start: int, stop: int) -> tuple[int, int, Samples]:
        with self._lock:
            return (self._generation, len(self.session.buffer),
                    self.session.samples(start, stop))

    def build_status(self) -> CalibrationStatus:
        """The current CalibrationStatus."""
        s = self.settings
        with self._lock:
            status = self.session.status()
            samples = self.session.samples()
            generation = self._generation
        progress = self.progress
        full = progress.columns(s.method)
        rank = progress.rank(samples, generation, s.method)
        needed = max(progress.min_samples(s.method, s.min_samples) - len(samples), 0)
        msg = CalibrationStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self._frame_id
        msg.samples = status.samples
        msg.rank = rank
        msg.expected_rank = full
        msg.samples_needed = max(needed, 1) if rank < full else needed
        msg.joint_states = status.joint_states
        msg.poses = status.poses
        msg.rejected_reasons = list(REJECTION_REASONS)
        msg.rejected_counts = [int(status.rejected.get(k, 0)) for k in REJECTION_REASONS]
        msg.poorly_excited_joints = progress.poorly_excited(samples)
        msg.next_pose, msg.next_pose_gain, msg.next_pose_samples = progress.next_pose
        msg.identifying = self._identifying
        msg.last_message = self._last_message
        return msg

    def publish_status(self) -> None:
        """Timer callback: update the next pose if due, publish ~/status."""
        try:
            self.progress.update_next_pose(self._snapshot, self.settings.next_pose_period)
        except PoeCalibrationError as exc:
            self.get_logger().error(f"next pose not computed: {exc}",
                                    throttle_duration_sec=WARN_THROTTLE_S)
        self.status_pub.publish(self.build_status())
