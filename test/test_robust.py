"""Robust losses and outlier rejection against a simulated robot with bad samples."""

from __future__ import annotations

import numpy as np
from conftest import paper

from poe_calibration.core.identify import Options, identify
from poe_calibration.core.metrics import model_error
from poe_calibration.core.model import random_theta
from poe_calibration.core.robust import find_outliers, fit_without_outliers, robust_identify
from poe_calibration.core.samples import Samples
from poe_calibration.core.simulate import Setup, simulated_samples


def corrupted(seed: int) -> tuple[Samples, np.ndarray]:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(seed))
    bad = np.array([3, 17, 42, 60, 88])
    poses = samples.poses.copy()
    poses[bad, :3, 3] += np.random.default_rng(seed + 1).normal(0, 2.0, (bad.size, 3))  # mm
    return Samples(samples.joint_names, samples.theta, poses), bad


def test_outliers_are_found_reported_and_dropped() -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples, bad = corrupted(5)
    theta_v = random_theta(nominal, 300, np.random.default_rng(6))
    plain = identify(nominal, samples)
    result, dropped = fit_without_outliers(nominal, samples)
    assert [o.index for o in dropped] == bad.tolist()
    assert all("whitened residual" in o.reason and o.position_error > 0.5 for o in dropped)
    e_plain = model_error(plain.model, truth, theta_v).max()
    e_clean = model_error(result.model, truth, theta_v).max()
    assert e_clean < 0.05 < e_plain  # mm
    assert result.samples_used == len(samples) - bad.size


def test_robust_losses_resist_outliers_and_leave_clean_data_alone() -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples, _ = corrupted(7)
    theta_v = random_theta(nominal, 300, np.random.default_rng(8))
    e_plain = model_error(identify(nominal, samples).model, truth, theta_v).max()
    for loss in ("huber", "cauchy"):
        e = model_error(robust_identify(nominal, samples, loss=loss).model, truth, theta_v)
        assert e.max() < 0.5 * e_plain, loss
    clean = simulated_samples(Setup(nominal, truth), np.random.default_rng(9))
    assert find_outliers(identify(nominal, clean).model, clean) == []
    a = identify(nominal, clean).model
    b = robust_identify(nominal, clean, Options(), loss="huber").model
    assert model_error(a, b, theta_v).max() < 0.01
