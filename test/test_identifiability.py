"""Ranks against the formula 4r + 2t + 6 (+ ratios, pitches) and the kernel of eqs. 14-15."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper, random_chain

from poe_calibration.core.identifiability import paper_strategy, rank_of, sample_joints, study
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import counts
from poe_calibration.core.samples import Samples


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
