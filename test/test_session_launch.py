"""``ros2 launch poe_calibration session.launch.py``: node and driven simulated robot
come up together, ``ros2 action send_goal`` drives a short plan through them, and
Ctrl-C in the middle of a second run ends the launch and both nodes with exit code 0
(the samples captured so far stay in the log)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import (
    NEEDS_ROS2,
    ROS2,
    Ros2,
    assert_clean_launch_exit,
    ros2_launch,
    ros_environment,
    without_middleware_log,
)

from poe_calibration.core.errors import SampleError
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import write_poses_csv
from poe_calibration.io.samples_csv import read_samples_csv

pytestmark = NEEDS_ROS2

TRUTH = load_model(Path(__file__).resolve().parent.parent / "config" / "paper_6dof" /
                   "strict.yaml")


def _at(held: Samples, poses: np.ndarray) -> np.ndarray:
    """(samples, poses): which sample measured which pose."""
    return np.max(np.abs(held.theta[:, None, :] - poses[None]), axis=2) < 1e-3


def _sampled(log: Path, poses: np.ndarray) -> bool:
    """Whether the session log holds a sample at one of ``poses`` yet (a log not yet
    written, or with no row yet, holds none)."""
    try:
        return bool(_at(read_samples_csv(log, TRUTH.joint_names), poses).any())
    except SampleError:
        return False


def _send_goal(ros2: Ros2, log: Path, poses: np.ndarray, *args: str) -> subprocess.Popen[str]:
    """``ros2 action send_goal *args`` of a run of ``poses``, running, once the log holds a
    sample at one of them. A fresh ``ros2`` process is a new DDS participant: under load
    its goal can be sent before the server has matched it, and is lost without a word
    (the command then waits forever); a goal the node never saw is sent again."""
    said = []
    for _attempt in range(3):
        sent = ros2.start("action", "send_goal", *args)
        deadline = time.monotonic() + 60
        while not _sampled(log, poses) and time.monotonic() < deadline:
            time.sleep(0.2)
        if _sampled(log, poses):
            return sent
        sent.kill()
        said.append(sent.communicate()[0])
    pytest.fail("the node took no goal; ros2 action send_goal said:\n" + "\n--\n".join(said))


def test_session_launch_drives_a_plan(tmp_path: Path) -> None:
    env = ros_environment(domain_id(), tmp_path / "ros_log") | {"ROS_HOME": str(tmp_path)}
    plan = random_theta(TRUTH, 3, np.random.default_rng(9))
    poses = tmp_path / "poses.csv"
    with poses.open("w") as stream:
        write_poses_csv(stream, TRUTH.joint_names, plan)
    ros2 = Ros2(env, tmp_path)
    log = tmp_path / "poe_calibration" / "launched" / "samples.csv"
    with ros2_launch(ROS2, ("poe_calibration", "session.launch.py", f"planned_poses:={poses}",
                            "session_name:=launched"), env, tmp_path) as launched:
        listed = ros2.until(("action", "list"), lambda o: "/poe_calibration/run_plan" in o
                            and "follow_joint_trajectory" in o)
        assert "/joint_trajectory_controller/follow_joint_trajectory" in listed, listed
        first = _send_goal(ros2, log, plan, "--feedback", "/poe_calibration/run_plan",
                           "poe_calibration_msgs/action/RunPlan",
                           "{poses_file: '', verification_count: 0, identify: false}")
        try:
            out, _ = first.communicate(timeout=300)
        finally:
            first.kill()
        out, _ = without_middleware_log(out)
        assert "Goal finished with status: SUCCEEDED" in out, out
        assert out.count("state: captured") == 3, out
        # Ctrl-C in the middle of a run ends it too: a second plan, stopped once it
        # captured its first sample
        more_poses = random_theta(TRUTH, 5, np.random.default_rng(10))
        more = log.parent / "more.csv"  # a goal may name a file in the session folder
        with more.open("w") as stream:
            write_poses_csv(stream, TRUTH.joint_names, more_poses)
        second = _send_goal(ros2, log, more_poses, "/poe_calibration/run_plan",
                            "poe_calibration_msgs/action/RunPlan",
                            f"{{poses_file: '{more}', identify: false}}")
    second.kill()
    second.communicate()
    out = assert_clean_launch_exit(launched, 2)
    assert "ERROR" not in out, out[-3000:]
    held = read_samples_csv(log, TRUTH.joint_names)
    assert _at(held, plan).any(axis=0).all()  # each planned pose measured, at the planned joints
