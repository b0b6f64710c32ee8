"""``planned_poses``: ~/status's next_pose walks a POSES.csv of ``plan`` in order.

A real calibration_node over loopback DDS, fed still dwells at the planned poses: after
k samples the status names row k of the file (SI), and nothing once all are done.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from ros_domain import domain_id
from ros_rig import GUARD, feed_dwells, node_rig, publish_dwell, wait_until_received

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import write_poses_csv

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
NOMINAL = CONFIG / "nominal.yaml"
TRUTH = load_model(CONFIG / "strict.yaml")


def test_status_follows_the_planned_poses_in_order(tmp_path: Path) -> None:
    plan = random_theta(TRUTH, 3, np.random.default_rng(5))  # all revolute: rad, as in SI
    path = tmp_path / "poses.csv"
    with path.open("w") as stream:
        write_poses_csv(stream, TRUTH.joint_names, plan)
    params = [f"model:={NOMINAL}", f"planned_poses:={path}", "status_period:=0.1",
              "window:=0.1", "pose_still_tol_position:=0.0002",
              "pose_still_tol_orientation:=0.002"]
    with node_rig(tmp_path, DOMAIN_ID, params, "test_plan_client") as client:
        assert client.spin_until(lambda: client.statuses, GUARD), client.process.output()
        stamp = wait_until_received(client, lambda: client.statuses[-1], client.joints,
                                    client.poses, TRUTH)

        def held(k: int) -> bool:
            latest = client.statuses[-1]
            return latest.samples == k and latest.next_pose_samples == k

        for k in range(len(plan)):
            assert client.spin_until(lambda k=k: held(k), GUARD), client.statuses[-1]
            latest = client.statuses[-1]
            np.testing.assert_allclose(latest.next_pose, plan[k], rtol=0, atol=1e-10)
            assert math.isnan(latest.next_pose_gain)  # planned, not computed
            stamp = feed_dwells(
                client, lambda: client.statuses[-1].samples,
                lambda _, start, k=k: publish_dwell(client.joints, client.poses, TRUTH,
                                                    plan[k], start, sigma_p=2e-5,
                                                    sigma_o=2e-4), 1, stamp)
        assert client.spin_until(lambda: held(len(plan)), GUARD), client.statuses[-1]
        assert list(client.statuses[-1].next_pose) == []  # the plan is done
    assert client.exit_code == 0, client.process.output()
