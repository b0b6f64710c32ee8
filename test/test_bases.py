"""Free error bases (eqs. 10-15) against the kernel of I - Ad computed numerically."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper, random_chain
from scipy.linalg import null_space

from poe_calibration.core.fit.bases import free_basis, free_blocks, free_widths, still_complementary
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3


def numeric_kernel(twist: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """ker(I − Ad_{exp(ξ̂θ)}) for two generic angles (it does not depend on θ), by SVD."""
    stacked = np.vstack([np.eye(6) - se3.adjoint(se3.exp(twist * t))
                         for t in rng.uniform(0.3, 2.0, 2)])
    return null_space(stacked, rcond=1e-9)


CHAINS = {
    "6dof": lambda: Chain.from_model(paper("6dof", "strict")),
    "scara": lambda: Chain.from_model(paper("scara", "strict")),
    "rprhr": lambda: Chain.from_model(random_chain("rprhr", 3)),
    "pprh": lambda: Chain.from_model(random_chain("pprh", 5)),
}


@pytest.mark.parametrize("name", CHAINS)
def test_free_blocks_are_orthonormal_complements_of_the_kernel(name: str) -> None:
    chain = CHAINS[name]()
    blocks, widths = free_blocks(chain.twists, chain.prismatic), free_widths(chain.prismatic)
    rng = np.random.default_rng(4)
    for k, (block, width) in enumerate(zip(blocks, widths, strict=True)):
        kernel = numeric_kernel(chain.twists[k], rng)
        assert kernel.shape[1] == 6 - width  # 2 for revolute/helical, 4 for prismatic
        b = block[:, :width]
        np.testing.assert_allclose(b.T @ b, np.eye(width), atol=1e-12)
        np.testing.assert_allclose(b.T @ kernel, 0.0, atol=1e-9)  # orthogonal complement
        assert np.all(block[:, width:] == 0.0)


def test_an_axis_through_the_origin_gets_a_fixed_perpendicular() -> None:
    twists = np.array([[0, 0, 0, 0, 0, 1.0], [0, 0, 0, 1.0, 0, 0]])
    blocks = free_blocks(twists, np.zeros(2, dtype=bool))
    for k in range(2):
        kernel = numeric_kernel(twists[k], np.random.default_rng(1))
        np.testing.assert_allclose(blocks[k].T @ kernel, 0.0, atol=1e-12)
        np.testing.assert_allclose(blocks[k].T @ blocks[k], np.eye(4), atol=1e-12)


@pytest.mark.parametrize("robot", ["6dof", "scara"])
def test_a_basis_complements_the_kernel_of_its_own_chain(robot: str) -> None:
    chain = Chain.from_model(paper(robot, "nominal"))  # the SCARA has a prismatic joint
    none = np.zeros(chain.n, dtype=bool)
    assert still_complementary(free_basis(chain, none, none), chain)


def test_a_kept_basis_is_refused_once_an_axis_has_turned() -> None:
    chain = Chain.from_model(paper("6dof", "nominal"))
    none = np.zeros(chain.n, dtype=bool)
    basis = free_basis(chain, none, none)
    assert still_complementary(basis, chain)
    for angle, kept in ((0.05, True), (1.2, False)):
        turn = se3.exp(np.r_[0, 0, 0, angle, 0, 0])  # about x, so the z axis of joint 1 turns
        twists = chain.twists.copy()
        twists[0] = se3.adjoint(turn) @ twists[0]
        moved = Chain(twists, chain.tool, chain.ratios, chain.pitch, chain.screw_of,
                      chain.prismatic)
        assert still_complementary(basis, moved) is kept
        if kept:  # then the kept block and the new kernel still span R⁶
            kernel = numeric_kernel(moved.twists[0], np.random.default_rng(2))
            both = np.hstack([basis.blocks[0], kernel])
            assert np.linalg.matrix_rank(both, tol=1e-6) == 6
