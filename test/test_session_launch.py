"""``ros2 launch poe_calibration session.launch.py``: node and driven simulated robot
come up together, ``ros2 action send_goal`` drives a short plan through them, and
Ctrl-C in the middle of a second run ends the launch and both nodes with exit code 0
(the samples captured so far stay in the log)."""

from __future__ import annotations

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
)

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import write_poses_csv
from poe_calibration.io.samples_csv import read_samples_csv

pytestmark = NEEDS_ROS2

TRUTH = load_model(Path(__file__).resolve().parent.parent / "config" / "paper_6dof" /
                   "strict.yaml")


def test_session_launch_drives_a_plan(tmp_path: Path) -> None:
    env = ros_environment(domain_id(), tmp_path / "ros_log") | {"ROS_HOME": str(tmp_path)}
    plan = random_theta(TRUTH, 3, np.random.default_rng(9))
    poses = tmp_path / "poses.csv"
    with poses.open("w") as stream:
        write_poses_csv(stream, TRUTH.joint_names, plan)
    ros2 = Ros2(env, tmp_path)
    second = None
    with ros2_launch(ROS2, ("poe_calibration", "session.launch.py", f"planned_poses:={poses}",
                            "session_name:=launched"), env, tmp_path) as launched:
        listed = ros2.until(("action", "list"), lambda o: "/poe_calibration/run_plan" in o
                            and "follow_joint_trajectory" in o)
        assert "/joint_trajectory_controller/follow_joint_trajectory" in listed, listed
        run = ros2("action", "send_goal", "--feedback", "/poe_calibration/run_plan",
                   "poe_calibration_msgs/action/RunPlan",
                   "{poses_file: '', verification_count: 0, identify: false}", timeout=300)
        assert "Goal finished with status: SUCCEEDED" in run.stdout, run.stdout + run.stderr
        assert run.stdout.count("state: captured") == 3, run.stdout
        # Ctrl-C in the middle of a run ends it too: a second plan, stopped once it
        # captured its first sample
        log = tmp_path / "poe_calibration" / "launched" / "samples.csv"
        before = len(read_samples_csv(log, TRUTH.joint_names))
        more = log.parent / "more.csv"  # a goal may name a file in the session folder
        with more.open("w") as stream:
            write_poses_csv(stream, TRUTH.joint_names,
                            random_theta(TRUTH, 5, np.random.default_rng(10)))
        second, said = None, []
        for _attempt in range(3):  # a goal lost between fresh DDS peers under load: again
            second = ros2.start("action", "send_goal", "/poe_calibration/run_plan",
                                "poe_calibration_msgs/action/RunPlan",
                                f"{{poses_file: '{more}', identify: false}}")
            deadline = time.monotonic() + 60
            while (len(read_samples_csv(log, TRUTH.joint_names)) <= before
                   and time.monotonic() < deadline):
                time.sleep(0.2)
            if len(read_samples_csv(log, TRUTH.joint_names)) > before:
                break
            second.kill()
            said.append(second.communicate()[0])
            second = None
        else:
            pytest.fail("no sample of the second plan; ros2 action send_goal said:\n"
                        + "\n--\n".join(said))
    if second is not None:
        second.kill()
        second.communicate()
    out = assert_clean_launch_exit(launched, 2)
    assert "ERROR" not in out, out[-3000:]
    held = read_samples_csv(tmp_path / "poe_calibration" / "launched" / "samples.csv",
                            TRUTH.joint_names)
    near = np.max(np.abs(held.theta[:, None, :] - plan[None]), axis=2) < 1e-3
    assert near.any(axis=0).all()  # each planned pose measured, at the planned joints
