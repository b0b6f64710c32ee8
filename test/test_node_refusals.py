"""calibration_node's ~/identify makes the checks `poe-calibrate calibrate` makes (one
implementation, core.measurement.sanity), over real Fast DDS: a UR5e session (test/ur5e.py)
whose sample log holds joint values in degrees, or quaternions in w,x,y,z order, is
refused with the mistake named in the answer and the log, nothing is written, the
log is kept and the node goes on; ``check_samples:=false`` lets them through; good
samples identify the true robot with no warning."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import ur5e
import yaml
from poe_calibration_msgs.srv import Identify
from ros_domain import domain_id
from ros_rig import GUARD, node_rig

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import load_model, save_model
from poe_calibration.io.sample_log import SampleLog

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
NOMINAL = ur5e.nominal()
TRUTH = ur5e.truth(NOMINAL)


def session(tmp: Path, samples: Samples) -> tuple[Path, Path]:
    """The model file and a sample log holding ``samples`` (as a crashed node left it)."""
    model = tmp / "ur5e.yaml"
    save_model(model, NOMINAL)
    path = tmp / "session" / "samples.csv"
    path.parent.mkdir(parents=True)
    log = SampleLog(path, NOMINAL.joint_names, NOMINAL.length_unit)
    for k in range(len(samples)):
        log.append(samples.theta[k], samples.poses[k], float(k))
    log.close()
    return model, path


def identify(tmp: Path, samples: Samples, *params: str) -> tuple[Identify.Response, str]:
    """Start a node on ``samples`` (resumed from its log), call ~/identify, check the
    node answers ~/status afterwards; the response and the node's output."""
    model, log = session(tmp, samples)
    before = log.read_bytes()
    with node_rig(tmp, DOMAIN_ID, [f"model:={model}", "status_period:=0.2", *params],
                  "test_node_refusals_client") as client:
        assert client.spin_until(lambda: client.statuses and
                                 client.statuses[-1].samples == len(samples), GUARD)
        response = client.call(Identify, "/poe_calibration/identify", Identify.Request(),
                               timeout=GUARD)
        assert response is not None, client.process.output()
        seen = len(client.statuses)
        assert client.spin_until(lambda: len(client.statuses) > seen + 1, GUARD)  # going on
        assert client.process.alive()
        output = client.process.output()
    assert log.read_bytes()[:len(before)] == before  # the log is kept as it was
    return response, output


def good_samples() -> Samples:
    return ur5e.poses(NOMINAL, TRUTH, 40, 11)


def test_degrees_are_refused_with_the_fix(tmp_path: Path) -> None:
    samples = good_samples()
    response, output = identify(tmp_path, replace(samples, theta=np.degrees(samples.theta)))
    assert response.success is False
    assert "refused:" in response.message and "degrees?" in response.message, response.message
    assert "check_samples:=false" in response.message
    assert "~/identify: refused:" in output and "degrees?" in output
    assert not (tmp_path / "session" / "RESULT.yaml").exists()


def test_swapped_quaternions_are_refused(tmp_path: Path) -> None:
    samples = good_samples()
    quat = se3.quaternion_from_rotation(samples.poses[:, :3, :3])
    poses = samples.poses.copy()
    poses[:, :3, :3] = se3.rotation_from_quaternion(np.roll(quat, 1, axis=1))
    response, output = identify(tmp_path, replace(samples, poses=poses))
    assert response.success is False
    assert "w,x,y,z?" in response.message, response.message
    assert "w,x,y,z?" in output


def test_the_override_lets_them_through(tmp_path: Path) -> None:
    samples = good_samples()
    quat = se3.quaternion_from_rotation(samples.poses[:, :3, :3])
    poses = samples.poses.copy()
    poses[:, :3, :3] = se3.rotation_from_quaternion(np.roll(quat, 1, axis=1))
    response, _ = identify(tmp_path, replace(samples, poses=poses), "check_samples:=false")
    assert "w,x,y,z?" not in response.message and "refused" not in response.message
    # the fit took them and says what it made of them: the orientation noise it had to
    # assume is thousands of times the stated one
    assert response.success, response.message
    assert "warning:" in response.message and "orientation noise" in response.message


def test_good_samples_identify_the_true_robot_without_a_warning(tmp_path: Path) -> None:
    response, _ = identify(tmp_path, good_samples())
    assert response.success, response.message
    assert "warning" not in response.message and "refused" not in response.message
    result = tmp_path / "session" / "RESULT.yaml"
    assert yaml.safe_load(result.read_text())["calibration"]["warnings"] == []
    fitted = load_model(result)
    theta = random_theta(TRUTH, 200, np.random.default_rng(0))
    err = np.linalg.norm(Chain.from_model(fitted).forward(theta)[:, :3, 3]
                         - Chain.from_model(TRUTH).forward(theta)[:, :3, 3], axis=1)
    assert err.max() < 0.05  # mm; the nominal model is millimetres off
    assert np.linalg.norm(Chain.from_model(NOMINAL).forward(theta)[:, :3, 3]
                          - Chain.from_model(TRUTH).forward(theta)[:, :3, 3], axis=1).max() > 1


def test_too_few_samples_say_why(tmp_path: Path) -> None:
    """Method auto (the default) fits what the samples support and refuses only fewer
    than the frames alone need; a method named needs what it can check itself with."""
    response, output = identify(tmp_path, good_samples().subset(slice(0, 3)))
    assert response.success is False
    assert "need at least 4" in response.message and "the frames alone" in \
        response.message, response.message
    assert "~/identify refused: too few samples" in output
    (tmp_path / "free").mkdir()
    response, output = identify(tmp_path / "free", good_samples().subset(slice(0, 5)),
                                "method:=free")
    assert response.success is False
    assert "need at least 12" in response.message and "twice as many equations" in \
        response.message, response.message
