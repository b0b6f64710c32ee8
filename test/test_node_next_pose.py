"""calibration_node suggests the next best pose in ~/status.

The node (subprocess, real Fast DDS) keeps a fixed seeded candidate set; for the
samples it buffered (read back from its sample log) the test recomputes every
candidate's gain log det(M + JₖᵀJₖ) − log det M directly, with plain determinants
(not the node's determinant-lemma update), and checks that the suggestion is a
candidate with the largest gain.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from ros_domain import domain_id
from ros_rig import GUARD, feed_dwells, node_rig, publish_dwell, wait_until_received

from poe_calibration.core.fit.problem import linearised
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.poses import candidates_within_limits, pose_jacobians
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
CANDIDATES, SEED = 300, 17


def direct_gains(model, samples, candidates) -> np.ndarray:
    """log det(M + JₖᵀJₖ) − log det M for every candidate, by slogdet."""
    jac, _ = linearised(model, samples, "free", "whiten")
    info = jac.T @ jac
    base = np.linalg.slogdet(info)
    assert base[0] > 0, "the samples must determine every parameter for this check"
    blocks = pose_jacobians(model, candidates, "free")
    out = np.empty(len(candidates))
    for k, block in enumerate(blocks):
        sign, value = np.linalg.slogdet(info + block.T @ block)
        out[k] = value - base[1] if sign > 0 else -np.inf
    return out


def test_status_suggests_the_candidate_with_the_largest_gain(tmp_path: Path) -> None:
    nominal, truth = load_model(CONFIG / "nominal.yaml"), load_model(CONFIG / "strict.yaml")
    params = (f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
              "status_period:=0.1", "next_pose_period:=0.3",
              f"next_pose_candidates:={CANDIDATES}", f"next_pose_seed:={SEED}")
    candidates = candidates_within_limits(nominal, CANDIDATES, SEED)
    with node_rig(tmp_path, DOMAIN_ID, params, "test_next_pose_client") as client:
        statuses = client.statuses
        stamp = wait_until_received(client, lambda: statuses[-1] if statuses else None,
                                    client.joints, client.poses, truth, timeout=20)
        first = statuses[-1]
        assert first.next_pose_samples == 0 and len(first.next_pose) == nominal.n
        assert np.isclose(candidates, first.next_pose, rtol=0, atol=1e-12).all(axis=1).any()

        thetas = random_theta(truth, 10, np.random.default_rng(3))
        rng = np.random.default_rng(4)

        def dwell(k: int, start: float) -> float:
            return publish_dwell(client.joints, client.poses, truth, thetas[k], start,
                                 sigma_p=2e-5, sigma_o=2e-4, rng=rng)

        feed_dwells(client, lambda: statuses[-1].samples, dwell, len(thetas),
                    max(time.time(), stamp))

        def settled() -> bool:
            s = statuses[-1]
            return s.samples == len(thetas) and s.next_pose_samples == len(thetas)

        assert client.spin_until(settled, GUARD), \
            f"status {statuses[-1].samples} / {statuses[-1].next_pose_samples}:\n" \
            f"{client.process.output()[-3000:]}"
        status = statuses[-1]
        log = client.log

    samples = read_samples_csv(log, nominal.joint_names, length_unit="mm")
    assert len(samples) == len(thetas)
    gains = direct_gains(nominal, samples, candidates)
    suggested = np.asarray(status.next_pose)  # SI = model units here (all revolute)
    match = np.flatnonzero(np.isclose(candidates, suggested, rtol=0, atol=1e-12).all(axis=1))
    assert len(match) == 1, "the suggestion is not one of the candidates"
    k = int(match[0])
    assert np.isclose(status.next_pose_gain, gains[k], rtol=1e-6, atol=1e-9)
    assert gains[k] >= gains.max() - 1e-9 * max(1.0, abs(gains.max()))
    assert status.next_pose_gain > 0
