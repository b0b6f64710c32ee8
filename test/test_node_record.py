"""calibration_node's ``record_bag``: a live session recorded, then replayed offline.

The node runs from its console script over real Fast DDS and records the raw CDR bytes
it receives into an MCAP bag; after SIGINT the bag is closed, and ``poe-calibrate
replay`` of it (same model, stillness settings and method) must capture the same
samples as the node's sample log and give the same calibration as the node's own
RESULT.yaml (compared by what the two models predict, and both against the truth).
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from poe_calibration_msgs.srv import Identify
from ros_domain import domain_id
from ros_rig import feed_dwells, node_rig, publish_dwell, script, wait_until_received

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
NOMINAL, STRICT = CONFIG / "nominal.yaml", CONFIG / "strict.yaml"
SIGMA_P, SIGMA_O = 2e-6, 2e-5  # per message: m, rad
DWELLS = 30
STILLNESS = {"window": "0.1", "pose_still_tol_position": "4e-05",
             "pose_still_tol_orientation": "0.0004"}


def test_recorded_bag_replays_to_the_same_samples_and_calibration(tmp_path: Path) -> None:
    bag = tmp_path / "session_bag"
    params = (f"model:={NOMINAL}", f"record_bag:={bag}", f"sigma_position:={SIGMA_P}",
              f"sigma_orientation:={SIGMA_O}", "status_period:=0.2",
              *(f"{name}:={value}" for name, value in STILLNESS.items()))
    truth = load_model(STRICT)
    # a long grace: the recorder finishes the MCAP (summary, footer) on shutdown
    with node_rig(tmp_path, DOMAIN_ID, params, "test_record_client", grace=10) as client:
        statuses, joints, poses = client.statuses, client.joints, client.poses
        stamp = wait_until_received(client, lambda: statuses[-1] if statuses else None,
                                    joints, poses, truth, timeout=20)
        rng = np.random.default_rng(5)
        thetas = random_theta(truth, DWELLS, np.random.default_rng(6))

        def dwell(k: int, start: float) -> float:
            return publish_dwell(joints, poses, truth, thetas[k], start, sigma_p=SIGMA_P,
                                 sigma_o=SIGMA_O, rng=rng)

        feed_dwells(client, lambda: statuses[-1].samples, dwell, DWELLS,
                    max(time.time(), stamp))
        client.spin_for(0.5)  # nothing more arrives: the bag holds all the node saw
        assert statuses[-1].samples == DWELLS
        response = client.call(Identify, "/poe_calibration/identify",
                               Identify.Request(method="free"), timeout=30)
        assert response is not None and response.success, response and response.message
        log = client.log
    out = client.process.output()
    assert client.exit_code == 0, out
    assert "recorded" in out and str(bag) in out, out

    # a rosbag2 folder: metadata.yaml plus a finished MCAP (summary and footer written)
    assert (bag / "metadata.yaml").is_file()
    with open(bag / f"{bag.name}.mcap", "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    topics = {c.topic for c in summary.channels.values()}
    assert topics == {"/joint_states", "/tracker/pose"}
    assert summary.statistics.message_count >= 2 * DWELLS * 40

    replay_result, replay_samples = tmp_path / "replay.yaml", tmp_path / "replay.csv"
    cmd = [script("poe-calibrate"), "replay", str(bag), str(NOMINAL), "--method", "free",
           "--output", str(replay_result), "--samples-out", str(replay_samples),
           "--sigma-position", str(SIGMA_P * 1e3), "--sigma-orientation", str(SIGMA_O)]
    for name, value in STILLNESS.items():
        cmd += [f"--{name.replace('_', '-')}", value]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr

    nominal = load_model(NOMINAL)
    live = read_samples_csv(log, nominal.joint_names, length_unit="mm")
    replayed = read_samples_csv(replay_samples, nominal.joint_names, length_unit="mm")
    assert len(live) == len(replayed) == DWELLS
    np.testing.assert_array_equal(replayed.theta, live.theta)
    np.testing.assert_array_equal(replayed.stamps, live.stamps)
    np.testing.assert_array_equal(replayed.poses, live.poses)  # same messages, same order

    theta = random_theta(nominal, 500, np.random.default_rng(8))
    live_model = load_model(log.parent / "RESULT.yaml")
    replay_model = load_model(replay_result)
    assert model_error(live_model, replay_model, theta).max() < 1e-6  # mm, four points
    assert model_error(live_model, truth, theta).max() < 5e-3  # mm: both near the truth
