"""Bad streams cannot break calibration_node (real Fast DDS): clean dwells with a bad
message after every clean pair, of every kind the node must drop.

Each dwell is published with, after each joint state and pose of it, one bad message in
turn: NaN and inf joints, a missing joint, a short position array, a joint named twice
(with another value: accepted, the joint would look as if it moved), no positions,
stamps an hour ahead of the node's clock (at another pose: accepted, every clean message
after them would be out of order), stamps 5 s back, zero and non-unit quaternions, NaN
positions, and poses in another frame than the tracker's (at another pose). A 100 000-
element JointState comes first. The clean poses carry the paper's tracker noise. Every
dwell must still give its sample, at its exact joints; each bad kind is counted under
its reason; the log holds no NaN; ~/status keeps coming, no traceback reaches the log,
and ~/identify works after.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from poe_calibration_msgs.srv import Identify
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    feed_dwells,
    module_rig,
    tool_pose_si,
    tracker_noise,
)

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.ros.conversions import joint_state_msg, pose_stamped_msg

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
NAMES = list(TRUTH.joint_names)
DWELLS = 14
HOUR = 3600.0
RATE, DURATION = 200.0, 0.2  # clean messages of a dwell: Hz, s


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
              "status_period:=0.1"]
    yield from module_rig(tmp_path_factory, "bad_streams", params, TRUTH, DOMAIN_ID)


def bad_messages(stamp: float, theta: np.ndarray, elsewhere: np.ndarray,
                 g: np.ndarray, g_elsewhere: np.ndarray) -> list[tuple[str, Any, str]]:
    """(stream, message, the reason it must be dropped for) of each bad kind, at
    ``stamp``; ``elsewhere``: another pose (bad data that would spoil the dwell)."""
    zero_q = pose_stamped_msg(stamp, "tracker", g)
    q = zero_q.pose.orientation
    q.x = q.y = q.z = q.w = 0.0
    long_q = pose_stamped_msg(stamp, "tracker", g)
    q = long_q.pose.orientation
    q.x, q.y, q.z, q.w = 1.5 * q.x, 1.5 * q.y, 1.5 * q.z, 1.5 * q.w
    nan_p = pose_stamped_msg(stamp, "tracker", g)
    nan_p.pose.position.y = math.nan
    return [
        ("joints", joint_state_msg(stamp, NAMES, [math.nan, *theta[1:]]), "nan"),
        ("joints", joint_state_msg(stamp, NAMES, [*theta[:-1], math.inf]), "nan"),
        ("joints", joint_state_msg(stamp, NAMES[1:], theta[1:]), "missing_joint"),
        ("joints", joint_state_msg(stamp, NAMES, theta[:-2]), "length_mismatch"),
        ("joints", joint_state_msg(stamp, [*NAMES, NAMES[2]], [*theta, theta[2] + 0.3]),
         "duplicate_joint"),
        ("joints", joint_state_msg(stamp, NAMES, []), "no_positions"),
        ("joints", joint_state_msg(stamp + HOUR, NAMES, elsewhere), "future_stamp"),
        ("poses", pose_stamped_msg(stamp + HOUR, "tracker", g_elsewhere), "future_stamp"),
        ("joints", joint_state_msg(stamp - 5.0, NAMES, elsewhere), "out_of_order"),
        ("poses", pose_stamped_msg(stamp - 5.0, "tracker", g_elsewhere), "out_of_order"),
        ("poses", zero_q, "unnormalised_quaternion"),
        ("poses", long_q, "unnormalised_quaternion"),
        ("poses", nan_p, "nan"),
        ("poses", pose_stamped_msg(stamp, "camera", g_elsewhere), "wrong_frame"),
    ]


def test_clean_dwells_amid_bad_messages_all_become_samples(rig) -> None:
    chain = Chain.from_model(TRUTH)
    thetas = random_theta(TRUTH, DWELLS, np.random.default_rng(5))
    elsewhere = random_theta(TRUTH, 1, np.random.default_rng(6))[0]
    g_elsewhere = tool_pose_si(chain, TRUTH, elsewhere)
    sent: Counter[str] = Counter()
    noise = np.random.default_rng(7)
    before = dict(zip(rig.statuses[-1].rejected_reasons, rig.statuses[-1].rejected_counts,
                      strict=True))
    statuses_at_start = len(rig.statuses)
    huge = joint_state_msg(time.time(), [f"extra_{i}" for i in range(100_000)],
                           np.zeros(100_000))
    rig.joints.publish(huge)  # a missing_joint of 100 000 elements (best effort: or lost)
    sent["missing_joint"] += 1

    def publish(k: int, first: float) -> float:
        # stamps never ahead of the wall clock (the node's clock): at most now
        start = max(first, time.time() - DURATION)
        lead = start + DURATION - time.time()
        if lead > 0:
            time.sleep(lead)
        g = tool_pose_si(chain, TRUTH, thetas[k])
        stamp = start
        for i in range(round(DURATION * RATE)):
            stamp = start + i / RATE
            rig.joints.publish(joint_state_msg(stamp, NAMES, thetas[k]))
            rig.poses.publish(pose_stamped_msg(stamp, "tracker",
                                               tracker_noise(g, 2e-5, 2e-4, noise)))
            kinds = bad_messages(stamp, thetas[k], elsewhere, g, g_elsewhere)
            stream, msg, reason = kinds[(i + k) % len(kinds)]
            (rig.joints if stream == "joints" else rig.poses).publish(msg)
            sent[reason] += 1
            time.sleep(0.0005)
        return stamp

    def samples() -> int:
        return rig.statuses[-1].samples if rig.statuses else 0

    feed_dwells(rig, samples, publish, DWELLS, rig.last_stamp, timeout=5.0,
                explain=lambda: rig.statuses[-1].last_message)
    assert rig.spin_until(lambda: len(rig.statuses) > statuses_at_start + 5, GUARD)
    assert rig.process.alive()

    def counts() -> dict[str, int]:
        last = rig.statuses[-1]
        return {r: c - before.get(r, 0) for r, c in zip(last.rejected_reasons,
                                                        last.rejected_counts, strict=True)}

    rig.spin_for(0.5)  # the last messages counted
    got = counts()
    print(f"sent {dict(sent)}; rejected {got}")
    for reason, count in sent.items():
        assert 0 < got[reason] <= count, (reason, got, dict(sent))
    assert got["bad_shape"] == got["unknown_target"] == 0, got
    logged = read_samples_csv(rig.log, TRUTH.joint_names, length_unit="mm")
    assert len(logged) == DWELLS
    assert np.isfinite(logged.theta).all() and np.isfinite(logged.poses).all()
    np.testing.assert_allclose(logged.theta, thetas, atol=1e-12)  # each dwell's own joints
    g_true = chain.forward(thetas)
    assert np.abs(logged.poses[:, :3, 3] - g_true[:, :3, 3]).max() < 0.02  # mm: noise only
    output = rig.process.output()
    assert "Traceback" not in output
    assert 1 <= output.count("dropped a ") < 30, "the warnings are not throttled"
    response = rig.call(Identify, "/poe_calibration/identify", Identify.Request(),
                        timeout=GUARD)
    assert response is not None and response.success, response
    assert response.model.samples_used == DWELLS


def test_bad_identify_requests_are_answered_and_refused(rig) -> None:
    """A peer's request text is checked before use: an unknown method or compliance
    mode is answered (never left hanging), quoted back only in part."""
    for request in (Identify.Request(method="x" * 10_000),
                    Identify.Request(compliance="bogus")):
        response = rig.call(Identify, "/poe_calibration/identify", request, timeout=GUARD)
        assert response is not None, "no answer"
        assert not response.success and response.message.startswith("unknown "), response
        assert len(response.message) < 300
    assert rig.process.alive()
