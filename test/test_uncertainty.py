"""Covariance and predicted accuracy, against Monte Carlo."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.analysis.uncertainty import (
    covariance,
    predicted_accuracy,
    predicted_four_point,
)
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Measurement, random_theta
from poe_calibration.core.planning.simulate import Setup, measure, simulated_samples
from poe_calibration.errors import ModelError

SIGMA_P, SIGMA_O = 0.02, 2e-4  # the paper's noise, mm and rad


def test_covariance_shape_and_s2_near_one() -> None:
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, strict, calibration_poses=60),
                                np.random.default_rng(3))
    fixed = FitSpec(noise="fixed")  # whitened with the stated noise, as the test is about
    res = fit(nominal, samples, fixed)
    cov = covariance(nominal, samples, res)
    assert cov.matrix.shape == (res.parameters, res.parameters) == (30, 30)
    assert cov.rank == 30 and cov.dof == 6 * 60 - 30
    np.testing.assert_allclose(cov.matrix, cov.matrix.T, atol=1e-12 * np.abs(cov.matrix).max())
    assert np.all(np.linalg.eigvalsh(cov.matrix) > 0)
    # right sigmas: s² ~ χ²(dof)/dof, within 3 standard deviations sqrt(2/dof) of 1
    assert abs(cov.s2 - 1) < 3 * np.sqrt(2 / cov.dof)
    assert "consistent with 1" in cov.sentence()
    # stated noise half the real one: s² ≈ 4, and the sentence says so
    half = replace(nominal, measurement=Measurement(SIGMA_P / 2, SIGMA_O / 2))
    res_half = fit(half, samples, fixed)
    cov_half = covariance(half, samples, res_half)
    assert cov_half.s2 == pytest.approx(4 * cov.s2, rel=0.05)
    assert "above 1" in cov_half.sentence()
    # the scaled covariance does not depend on the stated scale
    np.testing.assert_allclose(cov_half.matrix, cov.matrix, rtol=0.05,
                               atol=0.05 * np.abs(cov.matrix).max())
    # sigmas passed to FitSpec rather than the model: tell covariance() the same
    res_opt = fit(nominal, samples, FitSpec(sigma_position=SIGMA_P / 2,
                                                 sigma_orientation=SIGMA_O / 2, noise="fixed"))
    cov_opt = covariance(nominal, samples, res_opt, sigma_position=SIGMA_P / 2,
                         sigma_orientation=SIGMA_O / 2)
    assert cov_opt.s2 == pytest.approx(cov_half.s2, rel=1e-6)
    # noise estimated (the default) from the half-stated start: the real noise is found,
    # s² is 1 by construction, and the covariance is the one of the right sigmas
    res_auto = fit(half, samples)
    assert res_auto.noise is not None and res_auto.noise.mode == "auto"
    assert res_auto.sigma_position == pytest.approx(SIGMA_P, rel=0.15)
    assert res_auto.sigma_orientation == pytest.approx(SIGMA_O, rel=0.15)
    cov_auto = covariance(half, samples, res_auto)
    assert cov_auto.s2 == pytest.approx(1.0, rel=1e-3)
    np.testing.assert_allclose(cov_auto.matrix, cov.matrix, rtol=0.3,
                               atol=0.1 * np.abs(cov.matrix).max())


def test_predicted_tool_position_std_matches_monte_carlo() -> None:
    """Predicted std of the calibrated tool position vs the spread over 200 fits with
    fresh noise at fixed poses (free method, 50 poses of the strict 6-DoF robot)."""
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    rng = np.random.default_rng(1)
    theta = random_theta(nominal, 50, rng)
    grid = random_theta(nominal, 5, rng)
    positions, first, start = [], None, nominal
    for _ in range(200):
        samples = Samples(nominal.joint_names, theta,
                          measure(strict, theta, SIGMA_P, SIGMA_O, rng))
        res = fit(start, samples)
        if first is None:  # later fits start from the first solution: fewer iterations
            first, start = (samples, res), res.model
        positions.append(Chain.from_model(res.model).forward(grid)[:, :3, 3])
    pos = np.array(positions)  # (200, 5, 3)
    empirical = np.sqrt(np.mean(np.sum((pos - pos.mean(axis=0)) ** 2, axis=2), axis=0))
    predicted = predicted_accuracy(nominal, *first, grid)
    assert predicted.shape == (5,)
    assert 0.005 < predicted.min() and predicted.max() < 0.05  # mm, a fraction of σ√3
    np.testing.assert_allclose(predicted / empirical, 1.0, atol=0.2)
    # the four points: the origin first, the 100 mm points carry the rotation error too
    four = predicted_four_point(nominal, *first, grid)
    assert four.shape == (5, 4)
    np.testing.assert_allclose(four[:, 0], predicted, rtol=1e-12)
    assert np.all(four[:, 1:].max(axis=1) > four[:, 0])


def test_constrained_fit_predicts_a_smaller_error_on_the_strict_robot() -> None:
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, strict, calibration_poses=40),
                                np.random.default_rng(5))
    grid = random_theta(nominal, 100, np.random.default_rng(6))
    free = fit(nominal, samples)
    cons = fit(nominal, samples, FitSpec(method="constrained"))
    assert covariance(nominal, samples, cons).parameters == 21
    p_free = predicted_accuracy(nominal, samples, free, grid, use_s2=False)
    p_cons = predicted_accuracy(nominal, samples, cons, grid, use_s2=False)
    # nested: fewer parameters can only shrink the first-order covariance
    assert np.all(p_cons <= p_free * (1 + 1e-9))
    assert np.median(p_cons / p_free) < 0.95


def test_covariance_rejects_mismatched_samples() -> None:
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, strict, calibration_poses=20),
                                np.random.default_rng(0))
    res = fit(nominal, samples)
    with pytest.raises(ModelError, match="fitted to 20 samples"):
        covariance(nominal, samples.subset(slice(0, 10)), res)
