"""calibration_node driven with the real ``ros2`` command, as a ROS user drives it.

``make setup`` installs the Jazzy ros2cli and launch from ../shared/ros2-tools; where it
could not, these tests are skipped and say so. The node runs through ``ros2 run`` (its
executable from lib/poe_calibration, the model as a package:// URL, the sample log
relative to the working directory); the test's own rclpy client publishes still dwells.
Every wait is on what the node reports (a node in ``ros2 node list``, a status count,
the latched model), with generous bounds only as hang guards.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    NEEDS_ROS2,
    ROS2,
    NodeProcess,
    Ros2,
    RosClient,
    feed_dwells,
    publish_dwell,
    ros_environment,
    shm_clean,
    wait_until_received,
)

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.ros.parameters import PARAMETERS

pytestmark = NEEDS_ROS2

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
NOMINAL_URL = "package://poe_calibration/config/paper_6dof/nominal.yaml"
DWELLS = 14  # >= 12, the fewest ~/identify accepts for 30 parameters and 6 joints
# A capture refuses data older than the stillness window: a window well above the
# hiccups of a busy test process that publishes the streams in real time.
WINDOW = 0.4


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    """``ros2 run`` of the node (auto capture off) from a work folder, and a client."""
    work = tmp_path_factory.mktemp("ros2_cli")
    env = ros_environment(DOMAIN_ID, work / "ros_log") | {"ROS_HOME": str(work / "ros_home")}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    node = NodeProcess([ROS2, "run", "poe_calibration", "calibration_node", "--ros-args",
                        "-p", f"model:={NOMINAL_URL}", "-p", "sample_log:=session/samples.csv",
                        "-p", "auto_capture:=false", "-p", f"window:={WINDOW}",
                        "-p", "pose_still_tol_position:=0.0002",
                        "-p", "pose_still_tol_orientation:=0.002", "-p", "status_period:=0.2"],
                       env, work / "node.log", cwd=work)
    client = RosClient("test_ros2_cli_client", DOMAIN_ID)
    from geometry_msgs.msg import PoseStamped
    from poe_calibration_msgs.msg import CalibrationStatus
    from sensor_msgs.msg import JointState

    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    client.statuses.append, 10)
    client.joints = client.node.create_publisher(JointState, "/joint_states", 100)
    client.poses = client.node.create_publisher(PoseStamped, "/tracker/pose", 100)
    client.process = node
    client.ros2 = Ros2(env, work)
    client.work = work
    try:
        client.last_stamp = wait_until_received(
            client, lambda: client.statuses[-1] if client.statuses else None, client.joints,
            client.poses, TRUTH, timeout=GUARD)
        yield client
    finally:
        client.close()
        client.ros2.stop_daemon()
        node.stop()
        for key, value in saved.items():
            os.environ.pop(key, None) if value is None else os.environ.__setitem__(key, value)
        shm_clean()


def test_one_node_with_its_services_and_topics(rig) -> None:
    out = rig.ros2.until(("node", "list", "--no-daemon", "--spin-time", "3"),
                         lambda o: "/poe_calibration" in o)
    nodes = [line for line in out.split() if line.startswith("/")]
    assert "/poe_calibration" in nodes, out
    assert set(nodes) <= {"/poe_calibration", "/test_ros2_cli_client"}, out  # no second node
    info = rig.ros2.until(("node", "info", "/poe_calibration", "--no-daemon", "--spin-time",
                           "2"), lambda o: "/poe_calibration/identify" in o)
    servers = info.split("Service Servers:")[1].split("Service Clients:")[0]
    for name in ("identify", "capture", "reset", "get_parameters", "set_parameters"):
        assert f"/poe_calibration/{name}" in servers, info
    assert "/poe_calibration/status: poe_calibration_msgs/msg/CalibrationStatus" in info
    assert "/joint_states: sensor_msgs/msg/JointState" in info
    assert (rig.work / "session").is_dir()  # sample_log relative to the working folder


def test_param_list_get_describe_dump(rig) -> None:
    listed = rig.ros2.param("list", "/poe_calibration").split()
    assert set(PARAMETERS) | {"use_sim_time"} <= set(listed)
    assert rig.ros2.param("get", "/poe_calibration", "window") == f"Double value is: {WINDOW}"
    assert rig.ros2.param("get", "/poe_calibration", "use_sim_time") == \
        "Boolean value is: False"
    described = rig.ros2.param("describe", "/poe_calibration", "window", "model")
    window, model = described.split("Parameter name: model")
    assert "Type: double" in window and "Min value: 0.1" in window, described
    assert "Read only: true" in model, described
    dumped = yaml.safe_load(rig.ros2.param("dump", "/poe_calibration"))
    values = dumped["/poe_calibration"]["ros__parameters"]
    assert values["model"] == NOMINAL_URL and values["window"] == WINDOW
    assert values["auto_capture"] is False and values["method"] == "auto"
    assert rig.process.alive()


def test_param_set_takes_effect_or_says_why_not(rig) -> None:
    def set_(name: str, value: str) -> str:
        return rig.ros2.param("set", "/poe_calibration", name, value)

    assert set_("method", "constrained") == "Set parameter successful"
    # the constrained basis of the paper's 6-DoF robot: 21 parameters (eq. 47)
    assert rig.spin_until(lambda: rig.statuses[-1].expected_rank == 21, GUARD)
    assert set_("method", "free") == "Set parameter successful"
    assert rig.spin_until(lambda: rig.statuses[-1].expected_rank == 30, GUARD)
    refused = set_("method", "bogus")
    assert "Setting parameter failed" in refused and "free, constrained, projection" in refused
    refused = set_("max_time_offset", str(WINDOW))  # not below the window
    assert "Setting parameter failed" in refused and "window" in refused, refused
    refused = set_("model", "other.yaml")
    assert "Setting parameter failed" in refused and "read-only" in refused, refused
    refused = set_("window", "-1.0")  # out of the declared range
    assert "Setting parameter failed" in refused, refused
    refused = set_("noise", "sometimes")
    assert "Setting parameter failed" in refused and "auto, fixed" in refused, refused
    refused = set_("noise_frame", "camera")
    assert "Setting parameter failed" in refused and "measurement, tool" in refused, refused
    assert rig.ros2.param("get", "/poe_calibration", "method") == "String value is: free"
    assert rig.process.alive()


def test_service_calls_topic_echo_and_the_latched_model(rig) -> None:
    from std_srvs.srv import Trigger

    def call(name: str, kind: str, request: str = "{}") -> str:
        out = rig.ros2.request("service", "call", f"/poe_calibration/{name}", kind, request)
        assert out.returncode == 0, out.stdout + out.stderr
        return out.stdout

    assert "too few samples" in call("identify", "poe_calibration_msgs/srv/Identify",
                                     "{method: free}")
    rng = np.random.default_rng(3)
    thetas = random_theta(TRUTH, DWELLS, np.random.default_rng(4))
    before = rig.statuses[-1].samples
    answers: list[str] = []

    def held_still(k: int, start: float, call: Callable[[], Callable[[], bool]]) -> float:
        """The robot still at pose k (real-time streams) for a window, then while the
        capture ``call()`` started (it returns "answered?") has not answered: a capture
        refuses data older than the stillness window, however long the call takes."""
        stamp = publish_dwell(rig.joints, rig.poses, TRUTH, thetas[k], start,
                              duration=WINDOW + 0.05,
                              rate=100.0, sigma_p=2e-5, sigma_o=2e-4, rng=rng, realtime=True)
        answered = call()
        while not answered():
            stamp = publish_dwell(rig.joints, rig.poses, TRUTH, thetas[k], stamp + 0.01,
                                  duration=0.05, rate=100.0, sigma_p=2e-5, sigma_o=2e-4,
                                  rng=rng, realtime=True)
            rig.spin_for(0.005)
        return stamp

    def cli_dwell(k: int, start: float) -> float:
        """~/capture with ``ros2 service call`` (auto capture is off)."""
        command: list[subprocess.Popen[str]] = []

        def call() -> Callable[[], bool]:
            command.append(rig.ros2.start("service", "call", "/poe_calibration/capture",
                                          "std_srvs/srv/Trigger", "{}"))
            return lambda: command[0].poll() is not None

        stamp = held_still(k, max(time.time(), start), call)
        answers.append(command[0].communicate(timeout=GUARD)[0])
        return stamp

    stamp = feed_dwells(rig, lambda: rig.statuses[-1].samples, cli_dwell, 1,
                        max(time.time(), rig.last_stamp), explain=lambda: answers[-1])
    assert "success=True" in answers[-1] and f"sample {before + 1} captured" in answers[-1]

    def client_dwell(k: int, start: float) -> float:
        """~/capture from this client (the ros2 command showed it works), faster."""
        futures = []

        def call() -> Callable[[], bool]:
            futures.append(rig.call_async(Trigger, "/poe_calibration/capture",
                                          Trigger.Request()))
            return futures[0].done

        stamp = held_still(k + 1, max(time.time(), start), call)
        answers.append(futures[0].result().message)
        return stamp

    rig.last_stamp = feed_dwells(rig, lambda: rig.statuses[-1].samples, client_dwell,
                                 DWELLS - 1, stamp, explain=lambda: answers[-1])
    status = rig.ros2.echo_once("/poe_calibration/status")
    assert status["samples"] == before + DWELLS and status["expected_rank"] == 30, status

    answer = call("identify", "poe_calibration_msgs/srv/Identify", "{method: free}")
    assert "success=True" in answer, answer
    model = rig.ros2.echo_once("/poe_calibration/calibrated_model")  # a late subscriber
    assert model["samples_used"] == before + DWELLS and model["method"] == "free"
    assert len(model["twists"]) == 6 and model["rms_position"] < 1e-4  # m
    result = rig.work / "session" / "RESULT.yaml"
    assert yaml.safe_load(result.read_text())["calibration"]["noise"]["mode"] == "auto"
    assert rig.ros2.param("set", "/poe_calibration", "noise", "fixed") == \
        "Set parameter successful"
    assert "success=True" in call("identify", "poe_calibration_msgs/srv/Identify", "{}")
    noise = yaml.safe_load(result.read_text())["calibration"]["noise"]
    assert noise["mode"] == "fixed", noise  # the parameter applied from the next fit on
    assert rig.ros2.param("set", "/poe_calibration", "noise", "auto") == \
        "Set parameter successful"

    assert "success=True" in call("reset", "std_srvs/srv/Trigger")
    assert rig.spin_until(lambda: rig.statuses[-1].samples == 0, GUARD)


def test_ros2_run_finds_every_executable_of_the_package(rig) -> None:
    listed = rig.ros2("pkg", "executables", "poe_calibration").stdout.split()
    assert listed == ["poe_calibration", "calibration_node", "poe_calibration",
                      "poe-calibrate", "poe_calibration", "sim_robot"], listed
    run = rig.ros2("run", "poe_calibration", "poe-calibrate", "--help")
    assert run.returncode == 0 and "replay" in run.stdout, run.stdout + run.stderr


def test_interface_show() -> None:
    env = dict(os.environ)
    out = subprocess.run([ROS2, "interface", "show", "poe_calibration_msgs/srv/Identify"],
                         env=env, capture_output=True, text=True, timeout=GUARD)
    assert out.returncode == 0, out.stderr
    assert "string method" in out.stdout and "CalibratedModel model" in out.stdout
