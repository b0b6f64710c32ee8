"""calibration_node's sample log: SIGKILL and restart lose nothing; reset keeps the log.

Every sample is appended and fsync'd before it is announced, so each "sample N
captured" line the killed node printed has its row on disk, and a restarted node with
``resume`` reloads exactly the rows of the log.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from poe_calibration_msgs.msg import CalibrationStatus
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    NodeProcess,
    RosClient,
    feed_dwells,
    publish_dwell,
    ros_environment,
    script,
    shm_clean,
    wait_until_received,
)
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.ros.conversions import stamp_to_seconds

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")


class Rig:
    """Client plus a restartable node sharing one sample log."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.env = ros_environment(DOMAIN_ID, tmp / "ros_log")
        self.log = tmp / "session" / "samples.csv"
        self.client = RosClient("test_resume_client", DOMAIN_ID)
        self.statuses: list[CalibrationStatus] = []
        self.since = 0.0  # statuses stamped before the current node started are ignored
        self.client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                             self._on_status, 10)
        self.joints = self.client.node.create_publisher(JointState, "/joint_states", 10)
        self.poses = self.client.node.create_publisher(PoseStamped, "/tracker/pose", 10)
        self.node: NodeProcess | None = None
        self.runs = 0
        self.stamp = 0.0

    def _on_status(self, msg: CalibrationStatus) -> None:
        if stamp_to_seconds(msg.header.stamp) >= self.since:  # not a killed node's last one
            self.statuses.append(msg)

    def start(self, *params: str) -> NodeProcess:
        self.runs += 1
        self.since = time.time()
        args = [script("calibration_node"), "--ros-args",
                "-p", f"model:={CONFIG / 'nominal.yaml'}", "-p", f"sample_log:={self.log}",
                "-p", "window:=0.1", "-p", "pose_still_tol_position:=0.0002",
                "-p", "pose_still_tol_orientation:=0.002", "-p", "status_period:=0.2"]
        for p in params:
            args += ["-p", p]
        self.node = NodeProcess(args, self.env, self.tmp / f"node{self.runs}.log")
        self.statuses.clear()
        assert self.client.spin_until(lambda: self.statuses, GUARD), \
            f"no status from the node:\n{self.node.output()}"
        self.stamp = max(self.stamp, wait_until_received(
            self.client, lambda: self.statuses[-1] if self.statuses else None, self.joints,
            self.poses, TRUTH))
        return self.node

    def feed(self, thetas: np.ndarray, seed: int, *, confirm: bool = True) -> None:
        """One dwell per row; with ``confirm`` each until the node reports its sample."""
        rng = np.random.default_rng(seed)

        def dwell(k: int, start: float) -> float:
            return publish_dwell(self.joints, self.poses, TRUTH, thetas[k], start,
                                 sigma_p=2e-5, sigma_o=2e-4, rng=rng)

        stamp = max(time.time(), self.stamp)
        if confirm:
            self.stamp = feed_dwells(self.client, self.samples, dwell, len(thetas), stamp)
            return
        for k in range(len(thetas)):
            stamp = dwell(k, stamp + 0.05)
        self.stamp = stamp

    def samples(self) -> int:
        return self.statuses[-1].samples if self.statuses else -1

    def close(self) -> None:
        self.client.close()
        if self.node is not None:
            self.node.stop()


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("resume")
    mp = pytest.MonkeyPatch()
    env = ros_environment(DOMAIN_ID, tmp / "ros_log")
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR"):
        mp.setenv(key, env[key])
    rig = Rig(tmp)
    try:
        yield rig
    finally:
        rig.close()
        mp.undo()
        shm_clean()


def test_sigkill_and_restart_lose_no_sample(rig):
    thetas = random_theta(TRUTH, 12, np.random.default_rng(31))
    node = rig.start()
    rig.feed(thetas[:8], 1)
    assert rig.samples() == 8, node.output()
    rig.feed(thetas[8:], 2, confirm=False)
    node.kill()  # SIGKILL while samples may still be arriving
    announced = len(re.findall(r"sample \d+ captured", node.output()))
    on_disk = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert announced >= 8
    assert len(on_disk) in (announced, announced + 1)  # killed between fsync and log line
    assert np.allclose(on_disk.theta, thetas[:len(on_disk)], atol=1e-12)

    node = rig.start("resume:=true")
    assert rig.client.spin_until(lambda: rig.samples() == len(on_disk), GUARD), \
        f"resumed {rig.samples()} of {len(on_disk)}:\n{node.output()}"
    assert f"resumed {len(on_disk)} samples" in rig.statuses[-1].last_message
    more = random_theta(TRUTH, 2, np.random.default_rng(32))
    rig.feed(more, 3)
    assert rig.samples() == len(on_disk) + 2
    after = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert np.allclose(after.theta, np.vstack([on_disk.theta, more]), atol=1e-12)


def test_reset_empties_the_buffer_and_keeps_the_log(rig):
    before = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    response = rig.client.call(Trigger, "/poe_calibration/reset", Trigger.Request())
    assert response.success, response.message
    archived = rig.log.with_name("samples.1.csv")
    assert str(archived) in response.message
    assert rig.client.spin_until(lambda: rig.samples() == 0, GUARD)
    kept = read_samples_csv(archived, TRUTH.joint_names, length_unit="mm")
    assert np.array_equal(kept.theta, before.theta)
    assert len(read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm",
                                allow_empty=True)) == 0


def test_restart_without_resume_archives_the_old_log(rig):
    # (reset re-arms the capture: the still pose the robot stands at may come first)
    thetas = random_theta(TRUTH, 2, np.random.default_rng(33))
    rig.feed(thetas, 4)
    rig.client.spin_for(0.3)
    count = rig.samples()
    assert count >= 2
    rig.node.stop()
    rig.start("resume:=false")
    assert rig.client.spin_until(lambda: rig.samples() == 0, GUARD)
    archived = read_samples_csv(rig.log.with_name("samples.2.csv"), TRUTH.joint_names,
                                length_unit="mm")
    assert len(archived) == count
    assert np.allclose(archived.theta[-2:], thetas, atol=1e-12)
