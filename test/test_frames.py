"""Closed-form base/tool frame estimation (AX = YB) ahead of the POE iterations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.frames import apply_frames, closed_form, estimate_frames
from poe_calibration.core.measurement.residuals import ResidualStats
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.spatial import se3
from poe_calibration.errors import InsufficientDataError, ModelError
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parents[1]


def transform(axis: list[float], degrees: float, position: list[float]) -> np.ndarray:
    g = np.eye(4)
    g[:3, :3] = Rotation.from_rotvec(np.deg2rad(degrees) * np.asarray(axis)
                                     / np.linalg.norm(axis)).as_matrix()
    g[:3, 3] = position
    return g


X_TRUE = transform([1, 2, 3], 40.0, [1200.0, -1500.0, 600.0])  # mm: 2.0 m, 40°
Y_TRUE = transform([3, -1, 2], 15.0, [30.0, -20.0, 80.0])


@pytest.fixture(scope="module")
def paper() -> tuple:
    nominal = load_model(ROOT / "config/paper_6dof/nominal.yaml")
    strict = load_model(ROOT / "config/paper_6dof/strict.yaml")
    return nominal, strict


def test_exact_frames_are_recovered_for_a_perfect_model(paper: tuple) -> None:
    nominal, _ = paper
    rng = np.random.default_rng(0)
    theta = random_theta(nominal, 30, rng)
    g_nom = Chain.from_model(nominal).forward(theta)
    x, y = closed_form(g_nom, X_TRUE @ g_nom @ Y_TRUE)
    np.testing.assert_allclose(x, X_TRUE, atol=1e-8)
    np.testing.assert_allclose(y, Y_TRUE, atol=1e-8)
    moved = apply_frames(nominal, (x, y))
    np.testing.assert_allclose(Chain.from_model(moved).forward(theta),
                               X_TRUE @ g_nom @ Y_TRUE, atol=1e-8)


def test_far_off_measurement_frame_converges_after_apply_frames(paper: tuple) -> None:
    """Truth = X·strict·Y with X a 2 m / 40° offset; nominal + frames → identify reaches
    micrometres on held-out poses without noise."""
    nominal, strict = paper
    rng = np.random.default_rng(1)
    truth = apply_frames(strict, (X_TRUE, Y_TRUE))
    theta = random_theta(nominal, 60, rng)
    samples = Samples(nominal.joint_names, theta, Chain.from_model(truth).forward(theta))
    est = estimate_frames(nominal, samples)
    assert np.linalg.norm(est.base[:3, 3] - X_TRUE[:3, 3]) < 100.0  # robot differs ~0.1 m
    assert est.after.rms_position < 0.1 * est.before.rms_position
    start = apply_frames(nominal, est)
    result = fit(start, samples, FitSpec(method="free", weighting="whiten"))
    assert result.converged
    check = random_theta(nominal, 200, rng)
    stats = ResidualStats.of(Chain.from_model(truth).forward(check),
                             Chain.from_model(result.model).forward(check))
    assert stats.max_position < 1e-3  # mm: micrometre level, noise-free
    assert stats.max_orientation < 1e-8


def test_noisy_frames_are_close(paper: tuple) -> None:
    nominal, _ = paper
    rng = np.random.default_rng(2)
    theta = random_theta(nominal, 40, rng)
    g = X_TRUE @ Chain.from_model(nominal).forward(theta) @ Y_TRUE
    noise = np.array([se3.exp(np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 5e-4, 3)])
                      for _ in theta])
    est = estimate_frames(nominal, Samples(nominal.joint_names, theta, g @ noise))
    assert np.linalg.norm(est.base[:3, 3] - X_TRUE[:3, 3]) < 1.0
    angle = Rotation.from_matrix(est.base[:3, :3].T @ X_TRUE[:3, :3]).magnitude()
    assert angle < 1e-3
    assert est.after.rms_position < 0.2


def test_frames_of_a_large_session_are_recovered(paper: tuple) -> None:
    """20 000 samples (a long logged session): the closed form stays linear in the
    samples (a full SVD of its 180 000 × 18 system would need a 240 GB factor) and its
    error shrinks with them, against the true frames."""
    nominal, _ = paper
    rng = np.random.default_rng(5)
    theta = random_theta(nominal, 20_000, rng)
    g = X_TRUE @ Chain.from_model(nominal).forward(theta) @ Y_TRUE
    noise = se3.exp(np.c_[rng.normal(0, 0.05, (len(theta), 3)),
                          rng.normal(0, 5e-4, (len(theta), 3))])
    x, y = closed_form(Chain.from_model(nominal).forward(theta), g @ noise)
    # 40 samples of this noise give ~1 mm / 1 mrad (above); 500x the samples, ~1/22
    assert np.linalg.norm(x[:3, 3] - X_TRUE[:3, 3]) < 0.1
    assert Rotation.from_matrix(x[:3, :3].T @ X_TRUE[:3, :3]).magnitude() < 1e-4
    assert Rotation.from_matrix(y[:3, :3].T @ Y_TRUE[:3, :3]).magnitude() < 1e-4


def test_bad_inputs(paper: tuple) -> None:
    nominal, _ = paper
    theta = np.zeros((2, 6))
    with pytest.raises(InsufficientDataError, match="at least 3"):
        estimate_frames(nominal, Samples(nominal.joint_names, theta, np.tile(np.eye(4),
                                                                             (2, 1, 1))))
    with pytest.raises(ModelError, match="samples have joints"):
        estimate_frames(nominal, Samples(("a",) * 6, np.zeros((3, 6)),
                                         np.tile(np.eye(4), (3, 1, 1))))
    one_axis = np.zeros((10, 6))
    one_axis[:, 0] = np.linspace(-1, 1, 10)
    g = Chain.from_model(nominal).forward(one_axis)
    with pytest.raises(InsufficientDataError, match="do not determine the frame rotations"):
        estimate_frames(nominal, Samples(nominal.joint_names, one_axis, g))


def _targets(model: Model, shift: float = 0.0) -> Model:
    from dataclasses import replace

    from poe_calibration.core.model.model import Target
    return replace(model, targets=tuple(
        Target(f"T{i}", np.array([40.0 * i, -25.0 + 15 * i, 50.0 + 10 * i]) + shift)
        for i in range(3)))


def test_point_frames_converge_from_a_base_frame_nominal(paper: tuple) -> None:
    """A laser tracker 2 m and 40° away from the robot's base, the nominal model in the
    base frame: the registration of the measured to the predicted target positions,
    then identification, reach the tracker's noise."""
    from poe_calibration.core.analysis.metrics import evaluate
    from poe_calibration.core.planning.simulate import measure_points

    nominal, strict = _targets(paper[0]), _targets(paper[1], shift=0.3)
    truth = apply_frames(strict, (X_TRUE, np.eye(4)))
    rng = np.random.default_rng(3)
    theta = random_theta(nominal, 120, rng)
    x, markers = measure_points(truth, theta, 0.02, rng)
    samples = Samples.of_points(nominal.joint_names, theta, x, markers)
    est = estimate_frames(nominal, samples)
    # "before" is the nominal model's own point residual, not a pose comparison
    predicted = Chain.from_model(nominal).points(theta, markers)[0]
    assert est.before.rms_position == pytest.approx(
        float(np.sqrt(np.mean(np.sum((x - predicted) ** 2, axis=1)))))
    assert np.isnan(est.before.rms_orientation) and np.isnan(est.after.rms_orientation)
    # the rest is the nominal model's own error (its tool is ~130 mm off the truth's)
    assert est.before.rms_position > 1500.0 and est.after.rms_position < 200.0  # mm
    angle = Rotation.from_matrix(est.base[:3, :3].T @ X_TRUE[:3, :3]).magnitude()
    assert angle < np.deg2rad(3.0)  # the nominal model itself is off by degrees
    np.testing.assert_array_equal(est.tool, np.eye(4))
    result = fit(apply_frames(nominal, est), samples)
    assert result.converged
    check = random_theta(nominal, 200, rng)
    x_v, m_v = measure_points(truth, check, 0.0, rng)
    held = evaluate(result.model, Samples.of_points(nominal.joint_names, check, x_v, m_v))
    assert held.max_error < 0.05  # mm, against the noise-free truth


def test_point_frames_need_spread_targets(paper: tuple) -> None:
    nominal = _targets(paper[0])
    theta = np.zeros((5, 6))
    points = Chain.from_model(nominal).points(theta, np.zeros(5, dtype=int))[0]
    with pytest.raises(InsufficientDataError, match="on one line"):
        estimate_frames(nominal, Samples.of_points(nominal.joint_names, theta, points,
                                                   np.zeros(5, dtype=int)))
