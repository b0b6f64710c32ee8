"""The test rig: driving the nodes over real DDS from tests and benchmarks.

Not shipped with the package (the demo needs none of it); benchmarks import it from
here (``sys.path``). Executables are found where colcon and ``ros2 run`` look
(``<prefix>/lib/poe_calibration``) and in this interpreter's venv (:func:`script`).

- :class:`NodeProcess`: a console script in its own process group (SIGINT, then SIGKILL
  of the group), its output in a file;
- :class:`RosClient`: an rclpy node in its own :class:`rclpy.Context` with a
  single-threaded executor and ``spin_until``;
- :func:`publish_dwell`: exact synthetic still data of a true robot at one pose;
  :func:`feed_dwells`: dwells one by one, each until the node reports its sample;
- :func:`node_rig`: a calibration node under test plus a client that publishes the
  streams and records ``~/status``, torn down cleanly; :func:`module_rig` the body of a
  test module's ``rig`` fixture around it;
- :func:`ros2_launch`: ``ros2 launch`` ended by Ctrl-C, and
  :func:`assert_clean_launch_exit` what a clean end looks like.

Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the caller's
``ROS_DOMAIN_ID`` and ``ROS_LOG_DIR`` (:func:`ros_environment`): nothing leaves the host.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pytest
import rclpy
import yaml
from geometry_msgs.msg import PointStamped, PoseStamped
from numpy.typing import NDArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model
from poe_calibration.core.planning.simulate import tracker_noise
from poe_calibration.ros.conversions import (
    joint_state_msg,
    point_stamped_msg,
    pose_stamped_msg,
)

Array = NDArray[np.float64]
GUARD = 60.0  # s: an upper bound on one wait for the node, never expected to be reached


def script(name: str) -> str:
    """The executable ``name``: poe_calibration's in ``lib/poe_calibration`` of its
    install prefix (colcon, ``ros2 run``), else this interpreter's venv ``bin``, else
    from PATH."""
    places = [Path(sys.executable).parent / name]
    try:
        from ament_index_python.packages import get_package_prefix

        places.insert(0, Path(get_package_prefix("poe_calibration")) / "lib" /
                      "poe_calibration" / name)
    except (LookupError, ValueError):  # not in the ament index (AMENT_PREFIX_PATH)
        pass
    for path in places:
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
    return shutil.which(name) or name


ROS2 = script("ros2")  # the real ros2 command (make setup installs it when it can)
# tests that drive the nodes with the ros2 command (run, param, service, launch ...)
NEEDS_ROS2 = pytest.mark.skipif(
    not os.access(ROS2, os.X_OK),
    reason="the ros2 command is not installed (make setup installs it where "
           "../shared/ros2-tools is beside the repository, or `make setup ROS2_TOOLS=DIR`)")


def ros_environment(domain_id: int, log_dir: Path | str) -> dict[str, str]:
    """This process's environment, set to loopback discovery in ``domain_id``."""
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id),
               ROS_LOG_DIR=str(log_dir))
    env.pop("ROS_STATIC_PEERS", None)
    return env


_MIDDLEWARE_LOG = re.compile(r"^(\x1b\[[0-9;]*m)*\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+ "
                             r"(\x1b\[[0-9;]*m)*\[(\x1b\[[0-9;]*m)*[A-Z0-9_]+"
                             r"(\x1b\[[0-9;]*m)* (Error|Warning|Info)\].*\n?", re.M)


def without_middleware_log(out: str) -> tuple[str, str]:
    """(``out`` without Fast DDS's log lines, those lines). Fast DDS writes its own
    errors to stdout (a shared-memory port it could not lock on a busy machine, say,
    after which it carries on over UDP), in among what a command prints there."""
    logged = "".join(m.group(0) for m in _MIDDLEWARE_LOG.finditer(out))
    return _MIDDLEWARE_LOG.sub("", out), logged


def shm_clean() -> None:
    """Remove Fast DDS shared-memory files no live process uses (``fastdds shm clean``)."""
    tool = script("fastdds")
    try:
        subprocess.run([tool, "shm", "clean"], capture_output=True, timeout=10, check=False)
    except (OSError, subprocess.TimeoutExpired):
        pass


class NodeProcess:
    """A node's console script running in its own process group."""

    def __init__(self, cmd: Sequence[str], env: dict[str, str], log: Path,
                 cwd: Path | None = None) -> None:
        self.cmd = list(cmd)
        self.log = log
        self._out: BinaryIO = open(log, "ab")  # closed in stop()
        self.proc = subprocess.Popen(self.cmd, env=env, cwd=cwd, stdout=self._out,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        """Whether the process is still running."""
        return self.proc.poll() is None

    def output(self) -> str:
        """Everything the process printed so far."""
        if not self._out.closed:
            self._out.flush()
        return self.log.read_text(errors="replace")

    def wait(self, timeout: float) -> int:
        """Wait for the exit code (raises subprocess.TimeoutExpired)."""
        return self.proc.wait(timeout=timeout)

    def kill(self) -> None:
        """SIGKILL the process group now (a crash)."""
        self._signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self, grace: float = 3.0) -> int | None:
        """SIGINT the group; SIGKILL it if it has not ended within ``grace`` s."""
        if self.alive():
            self._signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGKILL)
                self.proc.wait(timeout=10)
        else:  # the leader ended: make sure nothing of its group survives
            self._signal(signal.SIGKILL)
        if not self._out.closed:
            self._out.close()
        return self.proc.returncode

    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


@contextmanager
def own_context(domain_id: int) -> Iterator[Any]:
    """An rclpy context of the test's own (never the default one) in ``domain_id``,
    shut down when the block ends."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


class RosClient:
    """A test-side rclpy node in its own context (never the default one)."""

    def __init__(self, name: str, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node: Node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        # filled in by node_rig (tests add more of their own)
        self.statuses: list[Any] = []
        self.joints: Any = None
        self.poses: Any = None
        self.log: Path | None = None
        self.process: NodeProcess | None = None
        self.exit_code: int | None = None

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, max(deadline - time.monotonic(), 0)))

    def spin_until(self, done: Callable[[], Any], timeout: float,
                   each: Callable[[], None] | None = None) -> Any:
        """Spin until ``done()`` is truthy or ``timeout`` s passed; returns ``done()``."""
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            if each is not None:
                each()
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = GUARD) -> Any:
        """Call a service and wait for the response (None on timeout)."""
        future = self.call_async(srv_type, name, request, timeout)
        self.spin_until(future.done, timeout)
        return future.result() if future.done() else None

    def call_async(self, srv_type: Any, name: str, request: Any,
                   timeout: float = GUARD) -> Future:
        """Start a service call once the service is available."""
        client = self.node.create_client(srv_type, name)
        deadline = time.monotonic() + timeout
        while not client.service_is_ready() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        if not client.service_is_ready():
            raise TimeoutError(f"service {name} not available within {timeout} s")
        return client.call_async(request)

    def action_client(self, action_type: Any, name: str, timeout: float = GUARD) -> Any:
        """An action client of ``name`` on this node, its server found."""
        from rclpy.action import ActionClient

        client = ActionClient(self.node, action_type, name)
        assert client.wait_for_server(timeout_sec=timeout), f"no action server {name}"
        return client

    def send_goal(self, action: Any, goal: Any,
                  feedback: Callable[[Any], None] | None = None, tries: int = 3) -> Any:
        """``goal`` sent through the action client ``action``: its goal handle once the
        server answered, accepted or not; ``feedback`` gets each feedback message.

        A goal the server has not answered within ``GUARD / tries`` s is sent again: on a
        loaded machine Fast DDS can lose a request to a server that has not matched this
        client yet, although the graph already shows the server (as for a fresh ``ros2``
        process, :meth:`Ros2.request`)."""
        for _ in range(tries):
            sent = action.send_goal_async(goal, feedback_callback=feedback)
            if self.spin_until(sent.done, GUARD / tries):
                return sent.result()
        raise AssertionError(f"the action server answered none of {tries} sends of the goal")

    def goal_end(self, handle: Any, timeout: float = GUARD,
                 process: NodeProcess | None = None) -> Any:
        """The end of the goal of ``handle`` (its ``status`` and ``result``), waited for up
        to ``timeout`` s; on a timeout the message ends with ``process``'s output."""
        got = handle.get_result_async()
        assert self.spin_until(got.done, timeout), \
            "the goal did not end" + (f":\n{process.output()[-3000:]}" if process else "")
        return got.result()

    def close(self) -> None:
        """Shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Ros2:
    """The ``ros2`` command (:data:`ROS2`) with ``env`` (a test's domain, loopback only)
    run in ``cwd``."""

    def __init__(self, env: dict[str, str], cwd: Path) -> None:
        self.env, self.cwd = env, cwd
        self._daemon_fresh = False  # whether a daemon of an earlier test was stopped

    def stop_daemon(self) -> None:
        """Stop this domain's ``ros2 daemon`` (the verbs that use it start a fresh one)."""
        self("daemon", "stop")

    def __call__(self, *args: str, timeout: float = GUARD) -> subprocess.CompletedProcess[str]:
        """``ros2 *args`` run to its end; Fast DDS's own log lines moved from its stdout
        to its stderr (:func:`without_middleware_log`)."""
        run = subprocess.run([ROS2, *args], env=self.env, cwd=self.cwd, capture_output=True,
                             text=True, timeout=timeout)
        run.stdout, logged = without_middleware_log(run.stdout)
        run.stderr = logged + run.stderr
        return run

    def request(self, *args: str, timeout: float = GUARD,
                tries: int = 3) -> subprocess.CompletedProcess[str]:
        """``ros2 *args`` for a request that may be sent again (a cancel, a parameter
        set, an identification), run again when it hangs past ``timeout``. A fresh
        ``ros2`` process is a new DDS participant: on a loaded machine Fast DDS can drop
        the server's response before it has matched the client's response reader (it
        waits for that only briefly), and the command then waits forever."""
        for _ in range(tries - 1):
            try:
                return self(*args, timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        return self(*args, timeout=timeout)

    def start(self, *args: str) -> subprocess.Popen[str]:
        """``ros2 *args`` started, its output piped (read it after it ended)."""
        return subprocess.Popen([ROS2, *args], env=self.env, cwd=self.cwd, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)

    def until(self, args: tuple[str, ...], done: Callable[[str], bool] | None = None,
              guard: float = GUARD) -> str:
        """Run ``ros2 *args`` again until ``done(stdout)`` (default: the node was found);
        its last output. A fresh ``ros2`` process must discover the node first, which
        can take longer than the verb's ``--spin-time``."""
        deadline = time.monotonic() + guard
        while True:
            run = self(*args)
            out = run.stdout + run.stderr
            found = "Node not found" not in out and "Unable to find node" not in out
            if (found if done is None else done(run.stdout)) or time.monotonic() > deadline:
                return out
            time.sleep(0.2)

    def param(self, *args: str) -> str:
        """``ros2 param <args>`` once the node was found; its output. Through the
        daemon, which holds the graph between calls: a ``--no-daemon`` call discovers
        it afresh each time, several seconds on a busy machine. A daemon left in this
        domain by an earlier test can list nodes that are gone: the first call stops it
        (the verb starts a fresh one)."""
        if not self._daemon_fresh:
            self.stop_daemon()
            self._daemon_fresh = True
        return self.until(("param", *args)).strip()

    def echo_once(self, topic: str, guard: float = GUARD) -> dict:
        """The first message of ``topic`` (``ros2 topic echo --once``) as a dict; tried
        again until one arrives (a latched topic: once it was published). Lost-message
        reports stay off: the command prints them to stdout, among the message's YAML,
        whenever the middleware drops one on a busy machine."""
        deadline = time.monotonic() + guard
        while True:
            run = self("topic", "echo", "--once", "--no-daemon", "--spin-time", "3",
                       "--timeout", "10", "--no-lost-messages", topic)
            if run.returncode == 0 and run.stdout.strip():
                return yaml.safe_load(run.stdout.split("\n---")[0])
            assert time.monotonic() < deadline, f"nothing on {topic}: {run.stderr}"


ROS_KEYS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR")


@contextmanager
def node_rig(tmp: Path, domain_id: int, params: Sequence[str],
             client_name: str, grace: float = 3.0, *,
             command: Sequence[str] | None = None) -> Iterator[RosClient]:
    """A ``calibration_node`` with ``-p`` ``params`` (its sample log in ``tmp/session``)
    and a client in ``domain_id`` with ``statuses`` (every ~/status received) and the
    ``joints``/``poses`` publishers; yields the client once the node has subscribed.
    On exit the node is stopped (SIGINT, then ``grace`` s) and ``client.exit_code``
    holds its exit status. ``command``: what runs the node instead of its console
    script."""
    env = ros_environment(domain_id, tmp / "ros_log")
    saved = {key: os.environ.get(key) for key in ROS_KEYS}
    os.environ.update({key: env[key] for key in ROS_KEYS})  # this process's client too
    log = tmp / "session" / "samples.csv"
    args = [x for p in (f"sample_log:={log}", *params) for x in ("-p", p)]
    node = NodeProcess([*(command or [script("calibration_node")]), "--ros-args", *args],
                       env, tmp / "node.log")
    from poe_calibration_msgs.msg import CalibrationStatus  # generated type: import late
    client = RosClient(client_name, domain_id)
    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    client.statuses.append, 10)
    # deep publisher queues: a dwell is published faster than the node drains it
    client.joints = client.node.create_publisher(JointState, "/joint_states", 100)
    client.poses = client.node.create_publisher(PoseStamped, "/tracker/pose", 100)
    client.log = log
    client.process = node
    try:
        if not client.spin_until(lambda: client.joints.get_subscription_count() > 0
                                 and client.poses.get_subscription_count() > 0, 20):
            raise RuntimeError(f"node did not subscribe:\n{node.output()}")
        yield client
    finally:
        client.close()
        client.exit_code = node.stop(grace)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        shm_clean()


def module_rig(tmp_path_factory: pytest.TempPathFactory, name: str, params: Sequence[str],
               truth: Model | None = None, domain_id: int | None = None
               ) -> Iterator[RosClient]:
    """The body of a module's ``rig`` fixture (``yield from module_rig(...)``): a node
    with ``params`` and its client (:func:`node_rig`), yielded once the node has a
    ~/status and, with ``truth``, once it has received the streams
    (:func:`wait_until_received`, whose stamp is ``client.last_stamp``)."""
    from ros_domain import domain_id as this_domain

    with node_rig(tmp_path_factory.mktemp(name), this_domain() if domain_id is None
                  else domain_id, params, f"test_{name}_client") as client:
        assert client.spin_until(lambda: client.statuses, GUARD), client.process.output()
        if truth is not None:
            client.last_stamp = wait_until_received(client, lambda: client.statuses[-1],
                                                    client.joints, client.poses, truth,
                                                    timeout=GUARD)
        yield client


class Launched:
    """A ``ros2 launch`` in its own process group (:func:`ros2_launch`): ``code`` (None
    until it ended, or where it had to be killed) and ``output()`` once it ended."""

    def __init__(self, process: subprocess.Popen[bytes], log: Path) -> None:
        self.process, self.log = process, log
        self.code: int | None = None

    def output(self) -> str:
        return self.log.read_text(errors="replace")


@contextmanager
def ros2_launch(ros2: str, args: Sequence[str], env: dict[str, str], cwd: Path,
                grace: float = 30.0) -> Iterator[Launched]:
    """``ros2 launch ARGS`` logged to ``cwd/launch.log``; on exit Ctrl-C as a user gives
    it (SIGINT to the process group), then SIGKILL after ``grace`` s; the shared
    memory Fast DDS leaves behind is cleaned."""
    log = cwd / "launch.log"
    with open(log, "wb") as out:
        process = subprocess.Popen([ros2, "launch", *args], env=env, cwd=cwd, stdout=out,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    launched = Launched(process, log)
    try:
        yield launched
    finally:
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C
        try:
            launched.code = process.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        shm_clean()


def assert_clean_launch_exit(launched: Launched, processes: int) -> str:
    """The launch ended with exit 0 after Ctrl-C, every one of its ``processes`` cleanly
    (none needed SIGTERM or SIGKILL), with no traceback; its output."""
    out = launched.output()
    assert launched.code == 0, out[-3000:]
    assert "Traceback" not in out, out[-3000:]
    assert out.count("process has finished cleanly") == processes, out[-3000:]
    # launch escalates to SIGTERM when a process ignores SIGINT for its sigterm_timeout
    assert "SIGTERM" not in out and "SIGKILL" not in out, out[-3000:]
    return out


def tool_pose_si(chain: Chain, model: Model, theta: Array) -> Array:
    """The true tool pose (4x4, m) at joint coordinates ``theta`` (model units)."""
    g = chain.forward(np.asarray(theta, dtype=float)[None])[0]
    g[:3, 3] *= model.metres_per_unit
    return g


def target_point_si(chain: Chain, model: Model, theta: Array, marker: int) -> Array:
    """The true position (m) of target ``marker`` at joint coordinates ``theta``."""
    x, _ = chain.points(np.asarray(theta, dtype=float)[None], np.array([marker]))
    return x[0] * model.metres_per_unit


def wait_until_received(client: RosClient, status: Callable[[], Any], joint_pub: Any,
                        pose_pub: Any, truth: Model, timeout: float = GUARD) -> float:
    """Publish probe messages until the node's ``~/status`` (``status()``: the latest
    CalibrationStatus or None) counts both streams; returns the last probe stamp.

    ``get_subscription_count()`` alone is not enough: matching is not symmetric, and
    after a SIGKILL the dead node's reader stays matched until its lease expires.
    """
    chain = Chain.from_model(truth)
    probes = [np.zeros(truth.n), np.full(truth.n, 0.5)]  # alternating: never still
    deadline = time.monotonic() + timeout
    stamp = time.time()
    k = 0
    while time.monotonic() < deadline:
        stamp = time.time()
        theta = probes[k % 2]
        k += 1
        joint_pub.publish(joint_state_msg(stamp, truth.joint_names, theta))
        if pose_pub.msg_type is PointStamped:  # point mode: target 0
            pose_pub.publish(point_stamped_msg(stamp, truth.targets[0].name,
                                               target_point_si(chain, truth, theta, 0)))
        else:
            pose_pub.publish(pose_stamped_msg(stamp, "tracker",
                                              tool_pose_si(chain, truth, theta)))
        client.spin_for(0.1)
        latest = status()
        if latest is not None and latest.joint_states > 0 and latest.poses > 0:
            return stamp
    raise TimeoutError(f"the node did not receive both streams within {timeout} s")


def feed_dwells(client: RosClient, samples: Callable[[], int],
                publish: Callable[[int, float], float], count: int, start: float, *,
                timeout: float = 5.0, tries: int = 3,
                explain: Callable[[], str] | None = None) -> float:
    """Publish dwells 0 .. ``count`` - 1 and wait, after each, until the node's
    ``~/status`` (``samples()``: its latest sample count) counts it.

    ``publish(k, first_stamp)`` sends still data of dwell k and returns its last stamp.
    The node's stream subscriptions are best effort: a dwell it did not capture within
    ``timeout`` s (messages lost under load) is sent again with later stamps, up to
    ``tries`` times, so a test gets exactly one sample per dwell. (The same still pose
    again is never a second sample: the node re-arms only after motion.) Returns the
    last stamp; ``explain()`` adds to the error when a dwell never became a sample.
    """
    stamp = start
    for k in range(count):
        want = samples() + 1
        for _ in range(tries):
            stamp = publish(k, stamp + 0.05)
            if client.spin_until(lambda want=want: samples() >= want, timeout):
                break
        else:
            raise AssertionError(f"dwell {k} not captured in {tries} tries: the node "
                                 f"reports {samples()} samples, expected {want}"
                                 + (f" ({explain()})" if explain else ""))
    return stamp


def publish_dwell(joint_pub: Any, pose_pub: Any, truth: Model, theta: Array, start: float, *,
                  duration: float = 0.2, rate: float = 200.0, sigma_p: float = 0.0,
                  sigma_o: float = 0.0, rng: np.random.Generator | None = None,
                  frame_id: str = "tracker", pace: float = 0.0005,
                  realtime: bool = False) -> float:
    """Publish a still dwell at ``theta`` (model units): joint states and noisy poses at
    ``rate`` with stamps from ``start`` over ``duration``. ``pace`` s between messages
    (or real time with ``realtime``). Returns the last stamp."""
    rng = rng or np.random.default_rng(0)
    chain = Chain.from_model(truth)
    g = tool_pose_si(chain, truth, theta)
    si = truth.joint_si_scale
    names = truth.joint_names
    count = max(round(duration * rate), 2)
    t0 = time.monotonic()
    stamp = start
    for i in range(count):
        stamp = start + i / rate
        if realtime:
            delay = t0 + i / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        joint_pub.publish(joint_state_msg(stamp, names, np.asarray(theta) * si))
        pose_pub.publish(pose_stamped_msg(stamp, frame_id, tracker_noise(g, sigma_p, sigma_o, rng)))
        if pace and not realtime:
            time.sleep(pace)
    return stamp


def publish_point_dwell(joint_pub: Any, point_pub: Any, truth: Model, theta: Array,
                        marker: int, start: float, *, duration: float = 0.2,
                        rate: float = 200.0, sigma_p: float = 0.0,
                        rng: np.random.Generator | None = None, pace: float = 0.0005,
                        frame_id: str | None = None) -> float:
    """Publish a still dwell at ``theta`` (model units) seen as target ``marker``: joint
    states and noisy PointStamped (m; ``frame_id`` default: the target's name) at
    ``rate`` with stamps from ``start`` over ``duration``. Returns the last stamp."""
    rng = rng or np.random.default_rng(0)
    chain = Chain.from_model(truth)
    x = target_point_si(chain, truth, theta, marker)
    si = truth.joint_si_scale
    frame = truth.targets[marker].name if frame_id is None else frame_id
    stamp = start
    for i in range(max(round(duration * rate), 2)):
        stamp = start + i / rate
        joint_pub.publish(joint_state_msg(stamp, truth.joint_names, np.asarray(theta) * si))
        point_pub.publish(point_stamped_msg(stamp, frame, x + rng.normal(0.0, sigma_p, 3)))
        if pace:
            time.sleep(pace)
    return stamp


__all__ = [
    "GUARD",
    "NEEDS_ROS2",
    "ROS2",
    "JointState",
    "NodeProcess",
    "PointStamped",
    "PoseStamped",
    "Ros2",
    "RosClient",
    "feed_dwells",
    "publish_dwell",
    "publish_point_dwell",
    "ros_environment",
    "script",
    "shm_clean",
    "target_point_si",
    "tool_pose_si",
    "tracker_noise",
    "wait_until_received",
]
