"""A sample log that cannot be written (the disk full) loses no sample and breaks
nothing, checked against the real node over Fast DDS.

The running node is given a file-size limit (``RLIMIT_FSIZE`` with ``prlimit``: writes
beyond it fail with EFBIG, as a full disk fails them with ENOSPC; no mount, no mock)
just above its resumed log. The first new sample fits; the next ones cannot be written.
The node says so in ``~/status`` and its log, keeps every sample in memory
(``~/status`` counts them), the file keeps whole rows only (the half row the failed
write left is cut off), and the node goes on capturing. Once the limit is lifted (the
disk freed) the samples held are written, in order, and ~/status clears.
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import GUARD, feed_dwells, node_rig, publish_dwell, wait_until_received

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
RESUMED = 10_000  # rows: a log of about 3 MB, above any other file the node writes
NEW = 4


def _resumed_log(path: Path) -> int:
    """A log of RESUMED samples; the file-size limit that lets one more row in."""
    path.parent.mkdir(parents=True)
    rng = np.random.default_rng(51)
    theta = random_theta(TRUTH, RESUMED, rng)
    write_samples_csv(path, Samples(TRUTH.joint_names, theta,
                                    measure(TRUTH, theta, 0.02, 2e-4, rng),
                                    np.arange(RESUMED, dtype=float)), "mm")
    size = path.stat().st_size
    return size + int(1.5 * size / RESUMED)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("log_full")
    limit = _resumed_log(tmp / "session" / "samples.csv")
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
              "status_period:=0.1", "next_pose_candidates:=0"]
    with node_rig(tmp, DOMAIN_ID, params, "test_log_full_client") as client:
        assert client.spin_until(lambda: client.statuses and
                                 client.statuses[-1].samples == RESUMED, GUARD), \
            client.process.output()
        # from now on the node cannot make a file larger than this (its ROS log and
        # Fast DDS's files stay far below)
        # (the soft limit: lifted again later without privileges)
        resource.prlimit(client.process.pid, resource.RLIMIT_FSIZE,
                         (limit, resource.RLIM_INFINITY))
        client.last_stamp = wait_until_received(client, lambda: client.statuses[-1],
                                                client.joints, client.poses, TRUTH)
        yield client


def test_a_full_disk_keeps_the_samples_in_memory_until_it_is_freed(rig) -> None:
    thetas = random_theta(TRUTH, NEW, np.random.default_rng(52))
    rng = np.random.default_rng(53)

    def dwell(k: int, start: float) -> float:
        return publish_dwell(rig.joints, rig.poses, TRUTH, thetas[k], start, sigma_p=2e-5,
                             sigma_o=2e-4, rng=rng)

    feed_dwells(rig, lambda: rig.statuses[-1].samples, dwell, NEW, rig.last_stamp)
    assert rig.spin_until(lambda: "cannot be written" in rig.statuses[-1].last_message,
                          GUARD), rig.statuses[-1].last_message
    message = rig.statuses[-1].last_message
    assert str(rig.log) in message and "File too large" in message, message
    assert f"{NEW - 1} samples held in memory only" in message, message
    assert rig.statuses[-1].samples == RESUMED + NEW  # all of them, in memory
    assert rig.process.alive()
    text = rig.log.read_text()
    assert text.endswith("\n")  # whole rows: the half row of the failed write cut off
    on_disk = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert len(on_disk) == RESUMED + 1
    output = rig.process.output()
    assert "cannot be written" in output and "Traceback" not in output
    # the disk is freed: the next write (a retry, at most a second later) catches up
    resource.prlimit(rig.process.pid, resource.RLIMIT_FSIZE,
                     (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    deadline = time.monotonic() + GUARD
    while time.monotonic() < deadline:
        rig.spin_for(0.2)
        if len(read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")) == \
                RESUMED + NEW:
            break
    logged = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert len(logged) == RESUMED + NEW
    np.testing.assert_allclose(logged.theta[RESUMED:], thetas, atol=1e-12)  # in order
    assert rig.spin_until(lambda: "cannot be written" not in rig.statuses[-1].last_message,
                          GUARD)
