"""Ranks against the formula 4r + 2t + 6 (+ ratios, pitches) and the kernel of eqs. 14-15."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper, random_chain

from poe_calibration.core.analysis.identifiability import (
    paper_strategy,
    rank_of,
    sample_joints,
    study,
)
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import counts


@pytest.mark.parametrize(("robot", "expected", "constrained"),
                         [("6dof", 30, 21), ("scara", 25, 19)])
def test_paper_robots_reach_the_formula(robot: str, expected: int, constrained: int) -> None:
    model = paper(robot, "nominal")
    r, t = counts(model)
    geometric = 4 * r + 2 * t + 6
    for strategy in ("random", "paper"):
        rep = study(model, sample_joints(model, 60, strategy, seed=1))
        assert rep.expected_rank == expected
        assert rep.rank == expected, strategy
        assert rep.rank_adjoint == geometric
        assert rep.kernel_dimension == 2 * r + 4 * t
        # joint offsets add nothing beside Adjoint errors (eq. 7)
        assert rep.rank_all == rep.rank_adjoint
        assert rep.offset_dependence < 1e-10
        assert rep.free_basis_rank == rep.free_basis_size == expected
        # the paper's constrained bases: eq. (32) for the 6-DoF robot, eq. (47) for SCARA
        assert rep.constrained_rank == rep.constrained_size == constrained


@pytest.mark.parametrize("types", ["rrr", "rpr", "prp", "rrprr", "rhr", "hhp", "ppp"])
def test_other_chains_reach_4r_2t_6(types: str) -> None:
    model = random_chain(types, seed=len(types))
    rep = study(model, sample_joints(model, 50, "random", seed=0))
    r, t = types.count("r") + types.count("h"), types.count("p")
    assert rep.rank == 4 * r + 2 * t + 6
    assert rep.kernel_dimension == 2 * r + 4 * t


def test_ratios_and_screw_pitch_add_one_each() -> None:
    model = random_chain("rrph", seed=5, screw=True, ratios=True)
    rep = study(model, paper_strategy(model, np.random.default_rng(0)))
    assert rep.ratios == 4 and rep.pitches == 1
    assert rep.rank == 4 * 3 + 2 * 1 + 6 + 5 == rep.expected_rank


def test_paper_strategy_uses_2n_samples_and_is_full_rank() -> None:
    model = paper("6dof", "strict")
    theta = paper_strategy(model, np.random.default_rng(3))
    assert theta.shape == (12, 6)
    assert np.count_nonzero(theta, axis=1).tolist() == [1] * 12
    assert study(model, theta).rank == 30


def test_too_few_samples_are_rank_deficient() -> None:
    model = paper("6dof", "nominal")
    theta = sample_joints(model, 4, "random", seed=0)
    assert study(model, theta).rank < 30
    # one joint never moves: its axis cannot be found
    theta = sample_joints(model, 50, "random", seed=0)
    theta[:, 5] = 0.0
    samples = Samples(model.joint_names, theta, Chain.from_model(model).forward(theta))
    rank, size = rank_of(model, samples)
    assert size == 30 and rank < 30


UR5_URDF = """<?xml version="1.0"?>
<robot name="ur5">
  <link name="base_link"/><link name="shoulder"/><link name="upper_arm"/><link name="forearm"/>
  <link name="wrist_1"/><link name="wrist_2"/><link name="wrist_3"/><link name="tool0"/>
  <joint name="shoulder_pan" type="revolute"><parent link="base_link"/><child link="shoulder"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="shoulder_lift" type="revolute"><parent link="shoulder"/><child link="upper_arm"/>
    <origin xyz="0 0.13585 0" rpy="0 1.57079632679 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="wrist_1_joint" type="revolute"><parent link="forearm"/><child link="wrist_1"/>
    <origin xyz="0 0 0.39225" rpy="0 1.57079632679 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="wrist_2_joint" type="revolute"><parent link="wrist_1"/><child link="wrist_2"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="wrist_3_joint" type="revolute"><parent link="wrist_2"/><child link="wrist_3"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="tool_fixed" type="fixed"><parent link="wrist_3"/><child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="0 0 1.57079632679"/></joint>
</robot>
"""


def test_a_rounded_half_pi_urdf_is_full_rank_not_above_nor_deficient() -> None:
    """A UR5 URDF as users write it (rpy 1.57079632679, a π/2 rounded to 1e-11): a joint axis tilts
    by 1e-11, which made a column of pure round-off; scaled to unit norm it read as a
    31st direction, "rank 31 of 42 (DEFICIENT)" with a maximum of 30. The relative
    tolerance leaves such columns out; a rank above the maximum is an artefact, with
    its gap in the singular values, never a deficiency."""
    from poe_calibration.io.urdf import model_from_urdf

    model = model_from_urdf(UR5_URDF, "base_link", "tool0")
    assert abs(model.joints[4].twist[3]) > 1e-12  # the rounded π/2 tilts this axis
    theta = sample_joints(model, 100, "random", seed=0)
    report = study(model, theta)
    assert report.rank == report.expected_rank == 30
    assert report.kernel_dimension == 12 and report.free_basis_rank == 30
    text = report.text()
    assert "full" in text and "above 1e-09 x the largest" in text
    assert "DEFICIENT" not in text
    # a tolerance below round-off counts noise as rank: reported as above the maximum
    loose = study(model, theta, tol=1e-17)
    assert loose.rank > 30
    text = loose.text()
    assert "ABOVE the maximum 30" in text and "gap" in text and "DEFICIENT" not in text


def test_the_fit_says_which_threshold_its_rank_check_used() -> None:
    from poe_calibration.core.fit.fit import fit
    from poe_calibration.errors import InsufficientDataError

    model = paper("6dof", "nominal")
    theta = sample_joints(model, 50, "random", seed=0)
    theta[:, 5] = 0.0
    samples = Samples(model.joint_names, theta, Chain.from_model(model).forward(theta))
    with pytest.raises(InsufficientDataError, match=r"below 1e-07 x the largest = [0-9.e+-]+\)"):
        fit(model, samples)
    ok = fit(model, Samples(model.joint_names, theta := sample_joints(model, 50, "random",
                                                                            seed=1),
                                 Chain.from_model(model).forward(theta)))
    assert ok.rank == 30 and 0 < ok.rank_threshold < 1e-6 * ok.singular_values[0]


def test_the_command_counts_the_targets_a_model_is_measured_by(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A model with one reflector is measured by its positions, as calibrate fits it:
    4r + 2t + 3K = 27 for the 6-DoF robot, not the 30 of full poses."""
    import json
    import subprocess
    import sys
    from dataclasses import replace

    from poe_calibration.core.model.model import Target
    from poe_calibration.io.model_yaml import save_model

    model = replace(paper("6dof", "nominal"), targets=(Target("R", np.array([20.0, 0, 60])),))
    save_model(tmp_path / "m.yaml", model)
    cli = [sys.executable, "-m", "poe_calibration.cli.main", "identifiability",
           str(tmp_path / "m.yaml"), "--json"]
    points = json.loads(subprocess.run(cli, check=True, capture_output=True, text=True).stdout)
    poses = json.loads(subprocess.run([*cli, "--measure", "poses"], check=True,
                                      capture_output=True, text=True).stdout)
    assert (points["expected_rank"], points["free_basis_rank"]) == (27, 27)
    assert (poses["expected_rank"], poses["free_basis_rank"]) == (30, 30)
