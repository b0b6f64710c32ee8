"""Outliers set aside and robust losses, against a simulated robot with bad samples."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper, tracker_samples
from scipy.stats import chi2

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.robust import default_scale, find_outliers, robust_fit
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.errors import InsufficientDataError


def corrupted(seed: int) -> tuple[Samples, np.ndarray]:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(seed))
    bad = np.array([3, 17, 42, 60, 88])
    poses = samples.poses.copy()
    poses[bad, :3, 3] += np.random.default_rng(seed + 1).normal(0, 2.0, (bad.size, 3))  # mm
    return Samples(samples.joint_names, samples.theta, poses), bad


GEOMETRIC = Options(method="free", compliance="off")  # one method: the outliers alone


def test_outliers_are_found_reported_and_dropped() -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples, bad = corrupted(5)
    theta_v = random_theta(nominal, 300, np.random.default_rng(6))
    plain = fit(nominal, samples)
    result = identify(nominal, samples, GEOMETRIC)
    assert [o.index for o in result.outliers] == bad.tolist()
    assert all("studentized residual" in o.reason and o.position_error > 0.5
               for o in result.outliers)
    e_plain = model_error(plain.model, truth, theta_v).max()
    e_clean = model_error(result.model, truth, theta_v).max()
    assert e_clean < 0.05 < e_plain  # mm
    assert result.samples_used == len(samples) - bad.size
    assert result.samples_given == len(samples)
    kept = identify(nominal, samples, Options(method="free", compliance="off",
                                              outliers="off"))
    assert kept.outliers == () and kept.samples_used == len(samples)


def test_robust_losses_resist_outliers_and_leave_clean_data_alone() -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples, _ = corrupted(7)
    theta_v = random_theta(nominal, 300, np.random.default_rng(8))
    e_plain = model_error(fit(nominal, samples).model, truth, theta_v).max()
    for loss in ("huber", "cauchy"):
        e = model_error(robust_fit(nominal, samples, FitSpec(), loss).model, truth, theta_v)
        assert e.max() < 0.5 * e_plain, loss
    clean = simulated_samples(Setup(nominal, truth), np.random.default_rng(9))
    a = fit(nominal, clean)
    assert a.noise is not None
    assert find_outliers(a.model, clean, a.noise.noise) == []
    b = robust_fit(nominal, clean, FitSpec(), "huber").model
    assert model_error(a.model, b, theta_v).max() < 0.01


def test_position_only_outliers_drop_only_the_planted_ones() -> None:
    """χ² with 3 degrees of freedom per point, reasons in mm, the planted outliers (and
    only they) set aside, on the tracker's own estimated noise."""
    nominal, truth, samples = tracker_samples(11)
    bad = np.array([5, 23, 40, 77, 101])
    x = samples.positions.copy()
    way = np.random.default_rng(12).normal(0, 1, (bad.size, 3))
    x[bad] += 0.5 * way / np.linalg.norm(way, axis=1, keepdims=True)  # 0.5 mm, 25 sigma
    dirty = Samples.of_points(samples.joint_names, samples.theta, x, samples.markers)
    result = identify(nominal, dirty, GEOMETRIC)
    assert [o.index for o in result.outliers] == bad.tolist()
    for o in result.outliers:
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
    clean = robust_fit(nominal, samples, FitSpec(), "huber")
    plain = fit(nominal, samples)
    assert model_error(clean.model, plain.model, check).max() < 1e-3


def test_setting_aside_too_many_is_an_error_naming_the_cause() -> None:
    """Ten gross outliers among a tracker's 108 samples (9 %) are more than the 5 % that
    may be set aside: an error naming the cause, not a result; a larger cap takes
    them, each named."""
    nominal, _, samples = tracker_samples(14)
    bad = np.arange(3, 108, 11)[:10]
    x = samples.positions.copy()
    x[bad, 2] += 5.0  # mm
    dirty = Samples.of_points(samples.joint_names, samples.theta, x, samples.markers)
    with pytest.raises(InsufficientDataError, match=r"of 108 samples are outliers \(more "
                                                    r"than 5% may not be set aside\)"):
        identify(nominal, dirty, GEOMETRIC)
    result = identify(nominal, dirty, Options(method="free", compliance="off",
                                              max_rejected=0.1))
    assert [o.index for o in result.outliers] == bad.tolist()


def test_a_stated_noise_far_too_small_sets_nothing_aside() -> None:
    """The test scales the studentized residuals by their median: a sigma stated ten
    times too small (noise fixed) makes every residual large, and none an outlier."""
    nominal, _, samples = tracker_samples(14, sigma=0.2)
    result = identify(nominal, samples, Options(method="free", compliance="off",
                                                noise="fixed"))
    assert result.outliers == ()
