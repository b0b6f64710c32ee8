"""Pose planning: gains vs brute force, planned vs random poses, the plan command."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import CONFIG, paper

from poe_calibration.cli.main import main
from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.poses import (
    candidate_gains,
    candidates_within_limits,
    criterion_value,
    next_best_pose,
    plan_poses,
    pose_jacobians,
    select_poses,
)
from poe_calibration.core.planning.simulate import measure
from poe_calibration.errors import ConfigError, InsufficientDataError, SampleError

SIGMA_P, SIGMA_O = 0.02, 2e-4


def test_vectorised_gain_is_the_log_det_increase() -> None:
    nominal = paper("6dof", "nominal")
    rng = np.random.default_rng(0)
    jac = pose_jacobians(nominal, candidates_within_limits(nominal, 20, rng))
    base = jac[:8].reshape(-1, 30)
    info = base.T @ base
    gains = candidate_gains(jac[8:], np.linalg.inv(info))
    for k, block in enumerate(jac[8:]):
        want = criterion_value(np.concatenate([jac[:8], block[None]]), "D") - np.linalg.slogdet(
            info)[1]
        assert gains[k] == pytest.approx(want, rel=1e-8, abs=1e-8)


def test_next_best_pose_matches_brute_force() -> None:
    nominal = paper("6dof", "nominal")
    rng = np.random.default_rng(1)
    theta = random_theta(nominal, 10, rng)
    # measured on the model itself: whitening at measured and predicted positions agrees
    samples = Samples(nominal.joint_names, theta, measure(nominal, theta, SIGMA_P, SIGMA_O,
                                                          rng))
    cand = candidates_within_limits(nominal, 50, rng)
    index, gain = next_best_pose(nominal, samples, cand)
    # brute force from the stacked blocks at the model's positions
    sample_jac = pose_jacobians(nominal, theta)
    base = criterion_value(sample_jac, "D")
    brute = [criterion_value(np.concatenate([sample_jac, pose_jacobians(nominal, c[None])]),
                             "D") - base for c in cand]
    assert index == int(np.argmax(brute))
    assert gain == pytest.approx(max(brute), rel=1e-3)
    # too few samples to determine the parameters: still a finite, positive gain
    idx2, gain2 = next_best_pose(nominal, samples.subset(slice(0, 2)), cand)
    assert 0 <= idx2 < 50 and np.isfinite(gain2) and gain2 > 0


def test_o1_selects_the_d_optimal_poses() -> None:
    nominal = paper("6dof", "nominal")
    cand = candidates_within_limits(nominal, 200, 3)
    d = plan_poses(nominal, cand, 10, "D")
    o1 = plan_poses(nominal, cand, 10, "O1")
    np.testing.assert_array_equal(np.sort(d.indices), np.sort(o1.indices))
    assert o1.o1 == pytest.approx(np.exp(d.log_det / 60) / np.sqrt(10), rel=1e-9)
    assert len(set(d.indices.tolist())) == 10


def test_planned_poses_beat_random_ones() -> None:
    """12 poses of 400 candidates, strict 6-DoF truth, paper noise, free method, 5 seeds.
    Measured: log det +8 to +17 over the plan's random counterpart (20 seeds); median
    four-point max error over 300 held-out poses 0.069 mm planned vs 0.090 mm random in
    these 5 seeds (0.064 vs 0.099 over 20)."""
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    planned_err, random_err = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        cand = candidates_within_limits(nominal, 400, rng)
        plan = plan_poses(nominal, cand, 12, seed=seed)
        rnd = rng.choice(len(cand), 12, replace=False)
        assert plan.log_det > criterion_value(pose_jacobians(nominal, cand[rnd])) + 3
        theta_v = random_theta(nominal, 300, rng)
        for idx, out in ((plan.indices, planned_err), (rnd, random_err)):
            theta = cand[idx]
            samples = Samples(nominal.joint_names, theta,
                              measure(strict, theta, SIGMA_P, SIGMA_O, rng))
            out.append(model_error(fit(nominal, samples).model, strict, theta_v).max())
    assert np.median(planned_err) < 0.9 * np.median(random_err), (planned_err, random_err)


def test_constrained_planning_and_bad_input() -> None:
    nominal = paper("6dof", "nominal")
    cand = candidates_within_limits(nominal, 100, 4)
    idx = select_poses(nominal, cand, 5, method="constrained")  # 21 parameters: 4 suffice
    assert idx.shape == (5,)
    with pytest.raises(InsufficientDataError, match="plan at least 5"):
        select_poses(nominal, cand, 4)
    with pytest.raises(ConfigError, match="cannot choose 101"):
        select_poses(nominal, cand, 101)
    with pytest.raises(ConfigError, match="unknown criterion"):
        select_poses(nominal, cand, 6, criterion="A")  # type: ignore[arg-type]
    with pytest.raises(SampleError, match=r"\(count, 6\)"):
        select_poses(nominal, cand[:, :5], 6)


def test_plan_command_writes_joint_csv(tmp_path, capsys) -> None:
    out = tmp_path / "poses.csv"
    model = str(CONFIG / "paper_6dof" / "nominal.yaml")
    code = main(["plan", model, "--count", "8", "--candidates", "200", "--seed", "2",
                 "--output", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "log det" in text and "random" in text
    rows = list(csv.reader(out.open()))
    nominal = paper("6dof", "nominal")
    assert tuple(rows[0]) == nominal.joint_names and len(rows) == 9
    theta = np.array(rows[1:], dtype=float)
    lo = np.array([j.limits[0] for j in nominal.joints])
    hi = np.array([j.limits[1] for j in nominal.joints])
    assert np.all((theta >= lo) & (theta <= hi))
    assert main(["plan", model, "--count", "2", "--compliance", "off"]) == 2  # 30 parameters
    assert "plan at least 5" in capsys.readouterr().err
    # with the three candidate compliance coefficients (the default): 33, 6 poses
    assert main(["plan", model, "--count", "2"]) == 2
    assert "plan at least 6" in capsys.readouterr().err
