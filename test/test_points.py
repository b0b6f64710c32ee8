"""Position-only measurement: laser-tracker targets on the tool."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.analysis.identifiability import study
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.jacobian import Layout, calibration_jacobian, point_jacobian
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target, counts, random_theta
from poe_calibration.core.planning.simulate import measure_points
from poe_calibration.errors import ModelError, SampleError
from poe_calibration.io.model_yaml import load_model, save_model
from poe_calibration.io.samples_csv import read_samples_csv, write_points_csv


def with_targets(model: Model, k: int, shift: float = 0.0) -> Model:
    targets = tuple(Target(f"T{i}", np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]) + shift)
                    for i in range(k))
    return replace(model, targets=targets)


def point_samples(truth: Model, m: int, seed: int, sigma: float = 0.0) -> Samples:
    rng = np.random.default_rng(seed)
    theta = random_theta(truth, m, rng)
    x, markers = measure_points(truth, theta, sigma, rng)
    return Samples.of_points(truth.joint_names, theta, x, markers)


def test_point_jacobian_matches_finite_differences() -> None:
    model = with_targets(paper("6dof", "strict"), 2)
    chain = Chain.from_model(model)
    theta = random_theta(model, 6, np.random.default_rng(0))
    markers = np.array([0, 1, 0, 1, 1, 0])
    a, g = calibration_jacobian(chain, theta)
    rows, _ = point_jacobian(a, g, chain, markers)
    lay = Layout.of(chain)
    for col in range(lay.size):
        p = np.zeros(lay.size)
        p[col] = 1e-6
        up = chain.updated(*lay.split(p)).points(theta, markers)[0]
        down = chain.updated(*lay.split(-p)).points(theta, markers)[0]
        np.testing.assert_allclose(rows[:, :, col], (up - down) / 2e-6, atol=2e-5)


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("robot", ["6dof", "scara"])
def test_each_target_adds_three(robot: str, k: int) -> None:
    model = with_targets(paper(robot, "nominal"), k)
    r, t = counts(model)
    extra = len(model.calibrate_ratios) + (1 if robot == "scara" else 0)
    rep = study(model, random_theta(model, 80, np.random.default_rng(k)), points=True)
    assert rep.rank == rep.expected_rank == 4 * r + 2 * t + 3 * k + extra


@pytest.mark.parametrize("method", ["free", "constrained"])
def test_targets_and_kinematics_are_recovered(method: str) -> None:
    nominal = with_targets(paper("6dof", "nominal"), 3)
    truth = with_targets(paper("6dof", "strict"), 3, shift=0.4)
    res = fit(nominal, point_samples(truth, 90, 1), FitSpec(method=method))
    theta = random_theta(nominal, 100, np.random.default_rng(2))
    markers = np.arange(100) % 3
    got = Chain.from_model(res.model).points(theta, markers)[0]
    want = Chain.from_model(truth).points(theta, markers)[0]
    assert np.abs(got - want).max() < 1e-8  # mm
    assert np.isnan(res.after.rms_orientation) and res.after.rms_position < 1e-9


def test_noisy_tracker_reaches_micrometres() -> None:
    nominal = with_targets(paper("6dof", "nominal"), 3)
    truth = with_targets(paper("6dof", "strict"), 3, shift=0.4)
    res = fit(nominal, point_samples(truth, 150, 3, sigma=0.02))
    theta = random_theta(nominal, 300, np.random.default_rng(4))
    markers = np.arange(300) % 3
    err = np.linalg.norm(Chain.from_model(res.model).points(theta, markers)[0]
                         - Chain.from_model(truth).points(theta, markers)[0], axis=1)
    assert err.max() < 0.05  # mm


def test_files_round_trip_and_bad_markers(tmp_path: Path) -> None:
    nominal = with_targets(paper("6dof", "nominal"), 2)
    save_model(tmp_path / "m.yaml", nominal)
    back = load_model(tmp_path / "m.yaml")
    assert [t.name for t in back.targets] == ["T0", "T1"]
    samples = point_samples(with_targets(paper("6dof", "strict"), 2), 20, 5)
    write_points_csv(tmp_path / "p.csv", samples, "mm", ["T0", "T1"])
    read = read_samples_csv(tmp_path / "p.csv", nominal.joint_names, target_names=["T0", "T1"])
    np.testing.assert_array_equal(read.markers, samples.markers)
    np.testing.assert_allclose(read.positions, samples.positions, atol=1e-12)
    text = (tmp_path / "p.csv").read_text().replace(",T1,", ",T9,", 1)
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(SampleError, match=r"bad.csv:\d+: column marker: unknown target 'T9'"):
        read_samples_csv(tmp_path / "bad.csv", nominal.joint_names, target_names=["T0", "T1"])
    with pytest.raises(ModelError, match="no targets section"):
        fit(paper("6dof", "nominal"), samples)


def test_check_targets_are_carried_with_the_rigid_change(tmp_path: Path) -> None:
    """A reflector never measured (CHECK) is carried through the fit with the rigid part
    of the measured targets' change: where the true robot puts it is predicted to the
    tracker's noise, while left at its nominal tool-frame position it is millimetres off.
    Tool and targets of the truth differ from the nominal by a
    rigid motion (the targets' plate is machined, the tool mounting is not known)."""
    from poe_calibration.core.measurement.check_targets import rigid_change
    from poe_calibration.core.spatial import se3
    from poe_calibration.io.result import save_result

    layout = tuple(Target(f"T{i}", np.array(p)) for i, p in enumerate(
        [[0.0, -20.0, 40.0], [45.0, 10.0, 40.0], [-10.0, 30.0, 60.0]]))  # not on one line
    check = Target("CHECK", np.array([25.0, 35.0, 70.0]))
    nominal = replace(paper("6dof", "nominal"), targets=(*layout, check))
    strict = paper("6dof", "strict")
    truth = replace(strict, tool=strict.tool @ se3.exp(np.array([1.0, -2.0, 0.5, 0.01, -0.02,
                                                                 0.015])),
                    targets=nominal.targets)
    measured = point_samples(replace(truth, targets=layout), 150, 6, sigma=0.02)
    res = fit(nominal, measured)
    assert res.check_targets == ("CHECK",)
    assert [t.name for t in res.model.targets] == ["T0", "T1", "T2", "CHECK"]
    theta = random_theta(nominal, 200, np.random.default_rng(7))
    seen = np.full(200, 3)
    want = Chain.from_model(truth).points(theta, seen)[0]
    carried = np.linalg.norm(Chain.from_model(res.model).points(theta, seen)[0] - want, axis=1)
    left = replace(res.model, targets=(*res.model.targets[:3], check))
    stale = np.linalg.norm(Chain.from_model(left).points(theta, seen)[0] - want, axis=1)
    assert carried.max() < 0.05 < 1.0 < stale.min()  # mm
    save_result(tmp_path / "r.yaml", res)
    section = load_model(tmp_path / "r.yaml").extra["calibration"]
    assert section["check_targets"]["targets"] == ["CHECK"]  # type: ignore[index]
    assert set(section["noise"]["sigma_position_per_target"]) == {"T0", "T1", "T2"}  # type: ignore[index]
    assert section["identifiable_dimension"] == 4 * 6 + 3 * 3  # type: ignore[index]
    # the rigid part itself: exact for 3 points, a translation for 1, the shortest
    # rotation for 2
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0]])
    g = se3.exp(np.array([0.3, -0.2, 0.1, 0.2, 0.1, -0.3]))
    rot, d = rigid_change(pts, pts @ g[:3, :3].T + g[:3, 3])
    np.testing.assert_allclose(rot, g[:3, :3], atol=1e-12)
    np.testing.assert_allclose(d, g[:3, 3], atol=1e-12)
    rot, d = rigid_change(pts[:1], pts[:1] + np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(rot, np.eye(3))
    np.testing.assert_allclose(d, [1.0, 2.0, 3.0])
    rot, _ = rigid_change(pts[:2], np.array([[0.0, 0, 0], [0, 1, 0]]))
    np.testing.assert_allclose(rot @ [1.0, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot @ [0, 0, 1.0], [0, 0, 1], atol=1e-12)  # shortest
    line = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0]])  # on one line: as two points
    rot, _ = rigid_change(line, line @ g[:3, :3].T)
    np.testing.assert_allclose(rot @ [1.0, 0, 0], g[:3, :3] @ [1.0, 0, 0], atol=1e-12)
