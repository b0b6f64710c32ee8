"""calibration_node's ~/identify chooses the compliance term as calibrate does.

A node resumes a sample log of a simulated arm that sags under gravity
(config/paper_6dof/compliant.yaml); ``ros2 service call`` asks it to identify with the
node's default (auto) and with ``compliance: off``. Truth: auto keeps the term, the
RESULT.yaml it writes carries the coefficients, and its tool positions match the truth
about ten times better than the geometric fit's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from ros_domain import domain_id
from ros_rig import GUARD, NEEDS_ROS2, Ros2, node_rig, ros_environment

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.sample_log import SampleLog

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "compliant.yaml")
NOMINAL = load_model(CONFIG / "nominal.yaml")

pytestmark = NEEDS_ROS2


def _log(path: Path, count: int) -> Samples:
    rng = np.random.default_rng(31)
    theta = random_theta(TRUTH, count, rng)
    poses = measure(TRUTH, theta, 0.02, 0.0002, rng)
    path.parent.mkdir(parents=True, exist_ok=True)
    log = SampleLog(path, TRUTH.joint_names, TRUTH.length_unit)
    for k in range(count):
        log.append(theta[k], poses[k], float(k))
    log.close()
    return Samples(TRUTH.joint_names, theta, poses)


def _verification(path: Path) -> float:
    model = load_model(path)
    theta = random_theta(TRUTH, 200, np.random.default_rng(5))
    a = Chain.from_model(model).forward(theta)[:, :3, 3]
    b = Chain.from_model(TRUTH).forward(theta)[:, :3, 3]
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def test_identify_keeps_the_term_and_off_drops_it(tmp_path: Path) -> None:
    _log(tmp_path / "session" / "samples.csv", 80)
    params = [f"model:={CONFIG / 'nominal.yaml'}", "resume:=true", "status_period:=0.2"]
    with node_rig(tmp_path, DOMAIN_ID, params, "test_compliance_client") as client:
        assert client.spin_until(lambda: client.statuses and client.statuses[-1].samples == 80,
                                 GUARD), "the node did not resume the 80 logged samples"
        ros2 = Ros2(ros_environment(DOMAIN_ID, tmp_path / "ros_log"), tmp_path)
        auto = ros2.request("service", "call", "/poe_calibration/identify",
                            "poe_calibration_msgs/srv/Identify", "{method: free}",
                            timeout=GUARD * 4)
        assert auto.returncode == 0 and "success=True" in auto.stdout, auto.stdout + auto.stderr
        result = tmp_path / "session" / "RESULT.yaml"
        kept = load_model(result)
        # every kept term positive and significant (an insignificant one is dropped)
        assert kept.compliance is not None and kept.compliance.size >= 2
        assert kept.compliance.sigma is not None
        assert np.all(kept.compliance.coefficients > 2 * kept.compliance.sigma)
        with_term = _verification(result)
        off = ros2.request("service", "call", "/poe_calibration/identify",
                           "poe_calibration_msgs/srv/Identify",
                           "{method: free, compliance: 'off'}", timeout=GUARD * 4)
        assert off.returncode == 0 and "success=True" in off.stdout, off.stdout + off.stderr
        assert load_model(result).compliance is None
        without = _verification(result)
        bad = ros2.request("service", "call", "/poe_calibration/identify",
                           "poe_calibration_msgs/srv/Identify", "{compliance: sometimes}",
                           timeout=GUARD * 4)
        assert "success=False" in bad.stdout and "compliance" in bad.stdout, bad.stdout
    assert with_term < 0.02 and without > 4 * with_term, (with_term, without)
    assert "compliance (auto): kept" in client.process.output()
