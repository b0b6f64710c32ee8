"""calibration_node with estimate_frames: the tracker stands 2 m and 40 degrees away from
the robot base, the nominal model is in the base frame; ~/identify estimates the frames
in closed form first and recovers the true kinematics in the tracker frame."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from poe_calibration_msgs.srv import Identify
from ros_domain import domain_id
from ros_rig import GUARD, feed_dwells, node_rig, publish_dwell, wait_until_received

from poe_calibration.core.measurement.frames import apply_frames
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import load_model

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRACKER = se3.exp(np.array([1500.0, -800.0, 600.0, 0.3, -0.5, 0.4]))  # mm, rad


def test_frames_then_identification_over_dds(tmp_path_factory: pytest.TempPathFactory):
    # the truth as the tracker sees it: X · g_strict(θ)
    truth = apply_frames(load_model(CONFIG / "strict.yaml"), (TRACKER, np.eye(4)))
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1", "estimate_frames:=true",
              "pose_still_tol_position:=2e-05", "pose_still_tol_orientation:=0.0002",
              "sigma_position:=1e-06", "sigma_orientation:=1e-05", "status_period:=0.2"]
    with node_rig(tmp_path_factory.mktemp("frames"), DOMAIN_ID, params,
                  "test_frames_client") as rig:
        stamp = wait_until_received(rig, lambda: rig.statuses[-1] if rig.statuses else None,
                                    rig.joints, rig.poses, truth, timeout=GUARD)
        rng = np.random.default_rng(4)
        thetas = random_theta(truth, 30, rng)

        def dwell(k: int, start: float) -> float:
            return publish_dwell(rig.joints, rig.poses, truth, thetas[k], start,
                                 sigma_p=1e-6, sigma_o=1e-5, rng=rng)

        feed_dwells(rig, lambda: rig.statuses[-1].samples, dwell, len(thetas),
                    max(time.time(), stamp))
        response = rig.call(Identify, "/poe_calibration/identify", Identify.Request(),
                            timeout=30)
        assert response is not None and response.success, response and response.message
        assert "frames estimated" in rig.process.output()
        result = load_model(rig.log.parent / "RESULT.yaml")
        theta = random_theta(truth, 300, np.random.default_rng(5))
        err = np.abs(Chain.from_model(result).forward(theta)[:, :3, 3]
                     - Chain.from_model(truth).forward(theta)[:, :3, 3]).max()
        assert err < 0.005  # mm, from 1 µm noise: the far frame is no obstacle
