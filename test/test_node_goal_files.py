"""What a network peer can make calibration_node read: the ``poses_file`` of a
``~/run_plan`` goal, over real Fast DDS.

A secret file (its first line a token) lies outside every folder a goal may name. Goals
naming it by absolute path, ``file://`` URL, a ``..`` traversal out of the session
folder, ``package://poe_calibration/../..``, or a link in the session folder leading
to it are refused, and so is a file inside the session folder that is no POSES.csv;
the token appears nowhere: not in the results, the feedback, ``~/status`` or the
node's log. A POSES.csv in the operator's ``plan_folder`` is read (the run then goes
on to look for the trajectory server, which is not there).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import GUARD, node_rig

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import write_poses_csv

pytest.importorskip("control_msgs.action", reason="control_msgs is not installed: "
                    "~/run_plan is not served (make setup installs it from "
                    "../shared/ros2-tools)")

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
NOMINAL = load_model(CONFIG / "nominal.yaml")
TOKEN = "secret_token_ABC123"


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("goal_files")
    secret = tmp / "private" / "secret.csv"
    secret.parent.mkdir()
    secret.write_text(f"{TOKEN},xyz\n1,2\n")
    plans = tmp / "plans"
    plans.mkdir()
    with (plans / "plan.csv").open("w") as stream:
        write_poses_csv(stream, NOMINAL.joint_names,
                        random_theta(NOMINAL, 2, np.random.default_rng(3)))
    session = tmp / "session"
    session.mkdir()
    (session / "linked.csv").symlink_to(secret)
    (session / "notes.csv").write_text(f"{TOKEN},xyz\n")
    params = [f"model:={CONFIG / 'nominal.yaml'}", "status_period:=0.1",
              f"plan_folder:={plans}", "trajectory_action:=/nobody/follow_joint_trajectory"]
    with node_rig(tmp, DOMAIN_ID, params, "test_goal_files_client") as client:
        client.secret, client.plans, client.session = secret, plans, session
        from poe_calibration_msgs.action import RunPlan

        client.action = client.action_client(RunPlan, "/poe_calibration/run_plan")
        client.feedback = []
        yield client


def run_goal(rig, poses_file: str):
    """Send a goal naming ``poses_file``; its result once it ended."""
    from poe_calibration_msgs.action import RunPlan

    handle = rig.send_goal(rig.action, RunPlan.Goal(poses_file=poses_file, identify=False),
                           lambda m: rig.feedback.append(m.feedback.state))
    assert handle.accepted
    return rig.goal_end(handle).result


def refused_names(rig) -> list[str]:
    secret, session = rig.secret, rig.session
    up = os.path.relpath(secret, session)  # ../private/secret.csv
    share_up = "package://poe_calibration/" + "../" * 12 + str(secret).lstrip("/")
    return [str(secret), f"file://{secret}", str(session / up), share_up,
            str(session / "linked.csv"), str(session / "notes.csv"), "/etc/passwd",
            "/dev/zero", str(session)]


def test_goals_naming_files_outside_are_refused_and_nothing_is_echoed(rig) -> None:
    for name in refused_names(rig):
        result = run_goal(rig, name)
        assert not result.success, name
        assert "refused" in result.message or "is not a POSES.csv" in result.message, (
            name, result.message)
        assert TOKEN not in result.message, result.message
    assert rig.process.alive()
    seen = len(rig.statuses)
    assert rig.spin_until(lambda: len(rig.statuses) > seen + 2, GUARD)
    output = rig.process.output()
    assert TOKEN not in output
    assert not any(TOKEN in s for s in rig.feedback)
    assert not any(TOKEN in s.last_message for s in rig.statuses)
    assert "Traceback" not in output
    # the refusals name the rule and the field, the traversal its '..'
    messages = [run_goal(rig, name).message for name in refused_names(rig)[2:4]]
    assert all("poses_file" in m and "'..'" in m for m in messages), messages


def test_a_plan_in_the_plan_folder_is_read(rig) -> None:
    result = run_goal(rig, str(rig.plans / "plan.csv"))
    assert not result.success  # no trajectory server: the file itself was fine
    assert "no FollowJointTrajectory server at /nobody" in result.message, result.message
