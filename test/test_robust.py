"""Robust losses and outlier rejection against a simulated robot with bad samples."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper
from scipy.stats import chi2

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.choice.robust import (
    default_scale,
    find_outliers,
    fit_without_outliers,
    robust_identify,
)
from poe_calibration.core.fit.identify import Options, identify
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.errors import InsufficientDataError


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


def tracker_samples(seed: int, m: int = 108,
                    sigma: float = 0.02) -> tuple[Model, Model, Samples]:
    """A laser tracker following 3 reflectors in turn, one reflector a pose, 108 samples
    by default (36 sightings of each)."""
    from dataclasses import replace

    from poe_calibration.core.model.model import Target
    from poe_calibration.core.planning.simulate import measure_points

    targets = tuple(Target(f"T{i}", np.array([40.0 * i, -25.0 + 15 * i, 50.0 + 10 * i]))
                    for i in range(3))
    nominal = replace(paper("6dof", "nominal"), targets=targets)
    truth = replace(paper("6dof", "strict"), targets=targets)
    rng = np.random.default_rng(seed)
    theta = random_theta(truth, m, rng)
    x, markers = measure_points(truth, theta, sigma, rng)
    return nominal, truth, Samples.of_points(truth.joint_names, theta, x, markers)


def test_position_only_outliers_drop_only_the_planted_ones() -> None:
    """χ² with 3 degrees of freedom per point, reasons in mm, the planted outliers (and
    only they) dropped, on the tracker's own estimated noise."""
    nominal, truth, samples = tracker_samples(11)
    bad = np.array([5, 23, 40, 77, 101])
    x = samples.positions.copy()
    x[bad] += np.random.default_rng(12).normal(0, 0.25, (bad.size, 3))  # ~20 sigma
    dirty = Samples.of_points(samples.joint_names, samples.theta, x, samples.markers)
    result, dropped = fit_without_outliers(nominal, dirty)
    assert [o.index for o in dropped] == bad.tolist()
    for o in dropped:
        assert "chi-square 3" in o.reason and " mm" in o.reason
        assert "orientation" not in o.reason and np.isnan(o.orientation_error)
        assert o.position_error > 0.1
    assert result.samples_used == len(samples) - bad.size
    assert result.sigma_position == pytest.approx(0.02, rel=0.15)
    check = random_theta(nominal, 200, np.random.default_rng(13))
    markers = np.arange(200) % 3
    err = np.linalg.norm(Chain.from_model(result.model).points(check, markers)[0]
                         - Chain.from_model(truth).points(check, markers)[0], axis=1)
    assert err.max() < 0.05  # mm
    # robust losses on points take the 3-row scale and leave clean data alone
    assert default_scale(3) == pytest.approx(np.sqrt(chi2.ppf(0.99, 3)))
    clean = robust_identify(nominal, samples, loss="huber")
    plain = identify(nominal, samples)
    assert model_error(clean.model, plain.model, check).max() < 1e-3


def test_rejecting_too_many_is_an_error_naming_the_cause() -> None:
    """A tracker's 108 samples whitened with a stated sigma 10x too
    small would drop most of them; that is an error naming the cause, not a result."""
    nominal, _, samples = tracker_samples(14, sigma=0.2)
    fixed = Options(noise="fixed")  # the stated 0.02 mm against 0.2 mm of real noise
    with pytest.raises(InsufficientDataError, match=r"more than 20% may not be dropped.*"
                                                    r"sigma too small\? the residuals are"):
        fit_without_outliers(nominal, samples, fixed)
    with pytest.raises(InsufficientDataError, match="more than 1% may not be dropped"):
        fit_without_outliers(nominal, samples, fixed, max_fraction=0.01, alpha=0.5)
    result, dropped = fit_without_outliers(nominal, samples)  # noise estimated: nothing
    assert dropped == [] and result.sigma_position == pytest.approx(0.2, rel=0.15)
