"""~/identify off the executor, on every rclpy, and what a shutdown or a kill during a
fit does (real Fast DDS, a node resuming a log large enough for a fit of seconds).

- With the stream pump off (``pump.POLLING = False``: an rclpy the pump was not checked
  on, where the executor runs the stream callbacks) a long ~/identify still never
  blocks the executor: ``~/status`` keeps coming and a dwell becomes a sample while the
  fit runs; its answer is of the samples held when it was called.
- SIGINT during a fit waits for it: the node exits 0 after RESULT.yaml is written, and
  says why it waits.
- SIGKILL during a fit loses no sample (each is in the log before it is announced), and
  the restarted node resumes them all and identifies again.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import yaml
from poe_calibration_msgs.srv import Identify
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
BUFFERED = 4000  # samples: a fit of seconds
PARAMS = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
          "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
          "status_period:=0.1", "next_pose_candidates:=0"]
NO_PUMP = ("import sys; from poe_calibration.ros import pump; pump.POLLING = False; "
           "from poe_calibration.ros.node import NODE_NAME, CalibrationNode; "
           "from poe_calibration.ros.runner import run; "
           "sys.exit(run(CalibrationNode, NODE_NAME, sys.argv))")


def session(tmp: Path, count: int = BUFFERED, seed: int = 61) -> Path:
    """A sample log of ``count`` simulated samples, as a node left it."""
    log = tmp / "session" / "samples.csv"
    log.parent.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    theta = random_theta(TRUTH, count, rng)
    write_samples_csv(log, Samples(TRUTH.joint_names, theta,
                                   measure(TRUTH, theta, 0.02, 2e-4, rng),
                                   np.arange(count, dtype=float)), "mm")
    return log


def started(client) -> None:
    """Wait until the node reports its resumed samples and counts both streams."""
    assert client.spin_until(lambda: client.statuses and client.statuses[-1].samples
                             >= BUFFERED, GUARD), client.process.output()
    client.last_stamp = wait_until_received(client, lambda: client.statuses[-1],
                                            client.joints, client.poses, TRUTH)


def test_without_the_pump_a_long_identify_never_blocks_the_executor(tmp_path: Path) -> None:
    session(tmp_path)
    with node_rig(tmp_path, DOMAIN_ID, PARAMS, "test_no_pump_client",
                  command=[sys.executable, "-c", NO_PUMP]) as rig:
        started(rig)
        future = rig.call_async(Identify, "/poe_calibration/identify", Identify.Request())
        assert rig.spin_until(lambda: rig.statuses[-1].identifying or future.done(), GUARD)
        assert not future.done(), "the fit ended too soon to show anything"
        during = len(rig.statuses)
        theta = random_theta(TRUTH, 1, np.random.default_rng(62))[0]
        rng = np.random.default_rng(63)

        def captured_or_answered() -> bool:
            return rig.statuses[-1].samples == BUFFERED + 1 or future.done()

        stamp = max(time.time(), rig.last_stamp + 0.05)
        deadline = time.monotonic() + GUARD
        while not captured_or_answered() and time.monotonic() < deadline:
            stamp = publish_dwell(rig.joints, rig.poses, TRUTH, theta, stamp + 0.05,
                                  sigma_p=2e-5, sigma_o=2e-4, rng=rng)
            rig.spin_until(captured_or_answered, 1.0)
        assert not future.done(), "the dwell was only captured after identify answered"
        assert rig.statuses[-1].samples == BUFFERED + 1
        # ~/status goes on meanwhile
        assert rig.spin_until(lambda: len(rig.statuses) > during + 5 or future.done(), GUARD)
        assert not future.done(), f"{len(rig.statuses) - during} statuses during the fit"
        assert rig.statuses[-1].identifying
        assert rig.spin_until(future.done, 10 * GUARD)
        response = future.result()
        assert response.success, response.message
        assert response.model.samples_used == BUFFERED  # the samples held at the call
    assert rig.exit_code == 0


def test_sigint_during_a_fit_waits_for_it(tmp_path: Path) -> None:
    session(tmp_path)
    result = tmp_path / "session" / "RESULT.yaml"
    with node_rig(tmp_path, DOMAIN_ID, PARAMS, "test_sigint_fit_client",
                  grace=10 * GUARD) as rig:
        started(rig)
        rig.call_async(Identify, "/poe_calibration/identify", Identify.Request())
        assert rig.spin_until(lambda: rig.statuses[-1].identifying, GUARD)
        assert not result.exists()
    # node_rig ended it with SIGINT while it identified
    output = rig.process.output()
    assert rig.exit_code == 0, output[-3000:]
    assert "waiting for the running identification to end" in output
    assert "Traceback" not in output
    fitted = yaml.safe_load(result.read_text())  # the fit ended and was written whole
    assert fitted["calibration"]["samples_used"] == BUFFERED


def test_sigkill_during_a_fit_loses_no_sample(tmp_path: Path) -> None:
    log = session(tmp_path)
    thetas = random_theta(TRUTH, 2, np.random.default_rng(64))
    rng = np.random.default_rng(65)
    with node_rig(tmp_path, DOMAIN_ID, PARAMS, "test_sigkill_fit_client") as rig:
        started(rig)
        feed_dwells(rig, lambda: rig.statuses[-1].samples,
                    lambda k, t: publish_dwell(rig.joints, rig.poses, TRUTH, thetas[k], t,
                                               sigma_p=2e-5, sigma_o=2e-4, rng=rng),
                    len(thetas), rig.last_stamp)
        # a sample is announced once it is in the log
        assert rig.spin_until(lambda: rig.process.output().count(" captured (")
                              == len(thetas), GUARD), rig.process.output()[-2000:]
        rig.call_async(Identify, "/poe_calibration/identify", Identify.Request())
        assert rig.spin_until(lambda: rig.statuses[-1].identifying, GUARD)
        rig.process.kill()
    logged = read_samples_csv(log, TRUTH.joint_names, length_unit="mm")
    assert len(logged) == BUFFERED + len(thetas)
    np.testing.assert_allclose(logged.theta[-2:], thetas, atol=1e-12)
    with node_rig(tmp_path, DOMAIN_ID, PARAMS, "test_sigkill_fit_client") as rig:
        assert rig.spin_until(lambda: rig.statuses and rig.statuses[-1].samples
                              == BUFFERED + len(thetas), GUARD), rig.process.output()
        response = rig.call(Identify, "/poe_calibration/identify", Identify.Request(),
                            timeout=10 * GUARD)
        assert response is not None and response.success, response
        assert response.model.samples_used == BUFFERED + len(thetas)
