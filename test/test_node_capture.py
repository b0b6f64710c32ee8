"""calibration_node over Fast DDS: on-demand capture and bad messages.

With ``auto_capture`` off, ``~/capture`` called right after a dwell must hold that
dwell's data (a late subscription callback would hand it the previous pose). Bad
messages are counted by reason in ``~/status``, warned about (throttled) and dropped;
the node keeps running.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    RosClient,
    module_rig,
    publish_dwell,
    tool_pose_si,
)
from std_srvs.srv import Trigger

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.ros.conversions import joint_state_msg, pose_stamped_msg

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    """A node with auto_capture off and a client, in this process's domain on loopback."""
    params = [f"model:={CONFIG / 'nominal.yaml'}", "auto_capture:=false", "window:=0.2",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
              "status_period:=0.2"]
    yield from module_rig(tmp_path_factory, "capture", params, domain_id=DOMAIN_ID)


def capture(rig: RosClient) -> Trigger.Response:
    response = rig.call(Trigger, "/poe_calibration/capture", Trigger.Request())
    assert response is not None, "no answer from ~/capture"
    return response


def rejected(rig: RosClient) -> dict[str, int]:
    status = rig.statuses[-1]
    return dict(zip(status.rejected_reasons, status.rejected_counts, strict=True))


def test_capture_without_data_says_why(rig):
    response = capture(rig)
    assert response.success is False
    assert "no joint states" in response.message or "no tool poses" in response.message


def test_captures_hold_the_data_of_their_own_pose(rig):
    thetas = random_theta(TRUTH, 3, np.random.default_rng(11))
    rng = np.random.default_rng(12)
    for k, theta in enumerate(thetas):
        for _ in range(3):  # best-effort streams: a dwell that lost messages is sent again
            # real-time dwell, stamps on the wall clock; capture as soon as it is published
            publish_dwell(rig.joints, rig.poses, TRUTH, theta, time.time(), duration=0.3,
                          rate=100.0, sigma_p=2e-5, sigma_o=2e-4, rng=rng, realtime=True)
            response = capture(rig)
            if response.success:
                break
        assert response.success, response.message
        assert response.message.startswith(f"sample {k + 1} captured")
    samples = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert len(samples) == 3
    assert np.allclose(samples.theta, thetas, atol=1e-12)  # exact joints of each pose
    g_true = Chain.from_model(TRUTH).forward(thetas)
    dp = np.linalg.norm(samples.poses[:, :3, 3] - g_true[:, :3, 3], axis=1)
    assert dp.max() < 0.05  # mm: the averaged pose of the same dwell


def test_bad_messages_are_counted_dropped_and_the_node_keeps_running(rig):
    names = list(TRUTH.joint_names)
    theta = random_theta(TRUTH, 1, np.random.default_rng(21))[0]
    g = tool_pose_si(Chain.from_model(TRUTH), TRUTH, theta)
    assert rig.spin_until(lambda: rig.statuses, GUARD)
    now = time.time()

    def accepted() -> tuple[int, int]:
        return rig.statuses[-1].joint_states, rig.statuses[-1].poses

    # the good messages first: the node must hold them for "out_of_order" to apply
    start = accepted()
    rig.joints.publish(joint_state_msg(now, names, theta))
    rig.poses.publish(pose_stamped_msg(now, "tracker", g))
    assert rig.spin_until(lambda: accepted() >= (start[0] + 1, start[1] + 1), GUARD)
    unnormalised = pose_stamped_msg(now, "tracker", g)
    q = unnormalised.pose.orientation
    q.x, q.y, q.z, q.w = 1.5 * q.x, 1.5 * q.y, 1.5 * q.z, 1.5 * q.w
    nan_pose = pose_stamped_msg(now, "tracker", g)
    nan_pose.pose.position.x = math.nan
    bad = [  # (publisher, message, the reason it is dropped for)
        (rig.joints, joint_state_msg(now, names, [math.nan, *theta[1:]]), "nan"),
        (rig.joints, joint_state_msg(now, names[:-1], theta[:-1]), "missing_joint"),
        (rig.joints, joint_state_msg(now, names, []), "no_positions"),
        (rig.joints, joint_state_msg(now, names, theta[:-1]), "length_mismatch"),
        (rig.joints, joint_state_msg(now - 10.0, names, theta), "out_of_order"),
        (rig.poses, unnormalised, "unnormalised_quaternion"),
        (rig.poses, nan_pose, "nan"),
        (rig.poses, pose_stamped_msg(now - 10.0, "tracker", g), "out_of_order"),
    ]
    before = rejected(rig)
    expected = {"nan": 2, "missing_joint": 1, "no_positions": 1, "length_mismatch": 1,
                "unnormalised_quaternion": 1, "out_of_order": 2, "bad_shape": 0}
    sent: dict[str, int] = dict.fromkeys(expected, 0)
    for pub, msg, reason in bad:  # one at a time, each until the node counted it
        sent[reason] += 1
        for _ in range(3):  # best effort: a message lost on the way is sent again
            pub.publish(msg)
            if rig.spin_until(lambda r=reason: rejected(rig)[r] - before[r] >= sent[r], 5):
                break

    def counted() -> bool:
        got = rejected(rig)
        return all(got[k] - before.get(k, 0) == v for k, v in expected.items())

    assert rig.spin_until(counted, GUARD), f"rejected {rejected(rig)}, before {before}"
    assert rig.process.alive()
    # extra joints in any order are fine; the node still captures
    order = [5, 2, 0, 4, 1, 3]
    for _ in range(3):  # best effort: a dwell that lost messages is sent again
        start_stamp = max(time.time(), now + 0.1)
        for i in range(30):
            stamp = start_stamp + i * 0.01
            rig.joints.publish(joint_state_msg(stamp, ["gripper"] + [names[j] for j in order],
                                               [0.5] + [theta[j] for j in order]))
            rig.poses.publish(pose_stamped_msg(stamp, "tracker", g))
            time.sleep(0.01)
        response = capture(rig)
        if response.success:
            break
    assert response.success, response.message
    assert rig.spin_until(counted, GUARD), "well-formed messages were counted as rejected"
    samples = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert np.allclose(samples.theta[-1], theta, atol=1e-12)
    warnings = rig.process.output().count("dropped a ")
    assert 1 <= warnings < 8, f"{warnings} warnings: not throttled"
