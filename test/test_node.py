"""calibration_node over real Fast DDS: identification from exact synthetic dwells.

The node runs from its console script in a subprocess; this test's own rclpy node (its
own Context) publishes still data of the true robot (paper 6-DoF, strict) with small
noise, calls ~/identify, and checks the identified model against the truth in SI.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from poe_calibration_msgs.msg import CalibratedModel
from poe_calibration_msgs.srv import Identify
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    RosClient,
    feed_dwells,
    module_rig,
    publish_dwell,
)

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.ros.conversions import model_in_metres, msg_to_model

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
SIGMA_P, SIGMA_O = 1e-6, 1e-5  # per message: m, rad
DWELLS = 36
LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    """The node under test and a client, in this process's domain on loopback."""
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
              "pose_still_tol_position:=2e-05", "pose_still_tol_orientation:=0.0002",
              f"sigma_position:={SIGMA_P}", f"sigma_orientation:={SIGMA_O}",
              "status_period:=0.2"]
    yield from module_rig(tmp_path_factory, "node", params, load_model(CONFIG / "strict.yaml"),
                          DOMAIN_ID)


def latest_samples(rig: RosClient) -> int:
    return rig.statuses[-1].samples if rig.statuses else -1


def feed(rig: RosClient, thetas: np.ndarray, seed: int) -> None:
    """One dwell per row of ``thetas``, each until the node reports it as a sample."""
    truth = load_model(CONFIG / "strict.yaml")
    rng = np.random.default_rng(seed)
    assert rig.spin_until(lambda: rig.statuses, GUARD)
    start_count = latest_samples(rig)

    def dwell(k: int, start: float) -> float:
        return publish_dwell(rig.joints, rig.poses, truth, thetas[k], start, sigma_p=SIGMA_P,
                             sigma_o=SIGMA_O, rng=rng)

    # stamps run ahead of the wall clock
    rig.last_stamp = feed_dwells(rig, lambda: latest_samples(rig), dwell, len(thetas),
                                 max(time.time(), rig.last_stamp))
    assert latest_samples(rig) == start_count + len(thetas), rig.process.output()[-3000:]


def test_identify_with_too_few_samples_says_how_many_more(rig):
    """Method auto (the default) needs what the frames alone are fitted and checked
    from, 4 poses; the free fit asked for by name 12 (twice its 30 parameters)."""
    response = rig.call(Identify, "/poe_calibration/identify", Identify.Request())
    assert response is not None
    assert response.success is False
    assert "have 0" in response.message and "(4 more)" in response.message, response.message
    feed(rig, random_theta(load_model(CONFIG / "strict.yaml"), 3, np.random.default_rng(1)), 1)
    response = rig.call(Identify, "/poe_calibration/identify", Identify.Request())
    assert response.success is False
    assert "have 3" in response.message and "(1 more)" in response.message, response.message
    response = rig.call(Identify, "/poe_calibration/identify", Identify.Request(method="free"))
    assert response.success is False
    assert "have 3" in response.message and "(9 more)" in response.message, response.message
    status = rig.statuses[-1]
    assert status.samples == 3 and status.samples_needed == 1
    assert status.expected_rank == 30


def test_identified_model_matches_truth_and_late_subscriber_gets_it(rig):
    truth = load_model(CONFIG / "strict.yaml")
    nominal = load_model(CONFIG / "nominal.yaml")
    have = latest_samples(rig)
    feed(rig, random_theta(truth, DWELLS, np.random.default_rng(2)), 2)
    status = rig.statuses[-1]
    assert status.samples == have + DWELLS
    assert (status.rank, status.expected_rank, status.samples_needed) == (30, 30, 0)
    assert list(status.poorly_excited_joints) == []

    response = rig.call(Identify, "/poe_calibration/identify", Identify.Request(method="free"),
                        timeout=20)
    assert response is not None and response.success, response and response.message
    msg = response.model
    assert msg.samples_used == have + DWELLS and msg.rank == 30 and msg.expected_rank == 30
    assert msg.header.frame_id == "tracker"
    assert msg.method == "free" and msg.weighting == "whiten"
    assert msg.rms_position < 5e-6  # m: averaged noise, SI

    # forward kinematics of the calibrated model (SI) against the truth (SI)
    calibrated = msg_to_model(msg, nominal)
    theta = random_theta(truth, 300, np.random.default_rng(3))
    g_cal = Chain.from_model(calibrated).forward(theta)
    g_true = Chain.from_model(model_in_metres(truth)).forward(theta)
    position_error = np.linalg.norm(g_cal[:, :3, 3] - g_true[:, :3, 3], axis=1).max()
    rel = np.einsum("mji,mjk->mik", g_cal[:, :3, :3], g_true[:, :3, :3])
    angle_error = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)).max()
    assert position_error < 3e-6, f"{position_error * 1e6:.3f} um"
    assert angle_error < 1e-5
    # twists in SI: revolute v scaled to m, ω unit
    for got, want in zip(msg.twists, truth.joints, strict=True):
        assert np.allclose([got.linear.x, got.linear.y, got.linear.z],
                           want.twist[:3] * 1e-3, atol=5e-5)
        assert np.allclose([got.angular.x, got.angular.y, got.angular.z], want.twist[3:],
                           atol=1e-4)

    # RESULT.yaml next to the sample log, in the model's unit (mm)
    result = load_model(rig.log.parent / "RESULT.yaml")
    assert result.length_unit == "mm"
    assert np.allclose(result.tool[:3, 3] * 1e-3,
                       [msg.tool.position.x, msg.tool.position.y, msg.tool.position.z],
                       atol=1e-12)

    # a subscriber arriving after the publication still gets the model (transient local)
    late: list[CalibratedModel] = []
    rig.node.create_subscription(CalibratedModel, "/poe_calibration/calibrated_model",
                                 late.append, LATCHED)
    assert rig.spin_until(lambda: late, GUARD), "late subscriber got no model"
    assert late[0].samples_used == msg.samples_used
    assert late[0].twists == msg.twists


def test_bad_method_in_request_is_refused(rig):
    response = rig.call(Identify, "/poe_calibration/identify", Identify.Request(method="magic"))
    assert response.success is False and "magic" in response.message
    assert rig.process.alive()
