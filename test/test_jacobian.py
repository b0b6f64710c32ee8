"""The analytic calibration Jacobian (eqs. 2-5, 35-36) against central differences of
the exact update ξ ← Ad_exp(δη) ξ, Γ ← exp(δη_Γ)Γ, offsets, ratios and pitches."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper, random_chain

from poe_calibration.core.fit.jacobian import Layout, calibration_jacobian, spatial_error
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.spatial import se3


def finite_difference(chain: Chain, theta: np.ndarray, column: int, eps: float) -> np.ndarray:
    lay = Layout(chain.n)
    g0 = chain.forward(theta)

    def moved(sign: float) -> np.ndarray:
        p = np.zeros(lay.size)
        p[column] = sign * eps
        return spatial_error(chain.updated(*lay.split(p)).forward(theta), g0)

    return (moved(1.0) - moved(-1.0)) / (2 * eps)


MODELS = {
    "6dof": lambda: paper("6dof", "strict"),
    "scara": lambda: paper("scara", "strict"),
    "rprhr": lambda: random_chain("rprhr", 3),
    "screw": lambda: random_chain("rrph", 4, screw=True, ratios=True),
}


@pytest.mark.parametrize("name", MODELS)
def test_jacobian_matches_finite_differences(name: str) -> None:
    model: Model = MODELS[name]()
    chain = Chain.from_model(model)
    theta = random_theta(model, 7, np.random.default_rng(1))
    a, g = calibration_jacobian(chain, theta)
    np.testing.assert_allclose(g, chain.forward(theta), atol=1e-12)
    lay = Layout(chain.n)
    scale = max(1.0, float(np.abs(chain.twists[:, :3]).max()))
    checked = 0
    for col in range(lay.size):
        analytic = a[:, :, col]
        numeric = finite_difference(chain, theta, col, 1e-6)
        assert np.allclose(analytic, numeric, atol=1e-6 * scale, rtol=1e-6), (
            f"{name}: column {col} differs by {np.abs(analytic - numeric).max():.3g}")
        checked += int(np.abs(analytic).max() > 0)
    # every Adjoint, tool and offset column is non-trivial
    assert checked >= 7 * chain.n + 6


def test_spatial_error_is_the_update_twist() -> None:
    """y = vee(log(g_meas g⁻¹)) recovers a known spatial perturbation (eq. 5)."""
    model = paper("6dof", "nominal")
    g = Chain.from_model(model).forward(random_theta(model, 5, np.random.default_rng(2)))
    delta = np.random.default_rng(3).normal(scale=[1, 1, 1, 0.01, 0.01, 0.01], size=(5, 6))
    np.testing.assert_allclose(spatial_error(se3.exp(delta) @ g, g), delta, atol=1e-10)


@pytest.mark.parametrize("types,screw", [("rprhr", False), ("rrph", True), ("pph", False)])
def test_factor_series_match_the_matrix_exponential(types: str, screw: bool) -> None:
    """exp(ξ̂q) and Ad_{exp(ξ̂q)} from the series matrices (Chain.factors) against
    scipy's expm of ξ̂q and of ad_ξ q, for revolute, prismatic and helical factors with
    and without their pitch (an undecomposed helical factor keeps it)."""
    from scipy.linalg import expm

    chain = Chain.from_model(random_chain(types, 6, screw=screw))
    theta = np.random.default_rng(8).uniform(-3, 3, (4, chain.n))
    q = chain.coordinates(theta)
    coefficients = chain.coefficients(theta)
    e, e_ad = chain.factors(coefficients), chain.factor_adjoints(coefficients)
    for k in range(chain.n):
        for j in range(q.shape[0]):
            xi = chain.twists[k] * q[j, k]
            np.testing.assert_allclose(e[k, j], expm(se3.hat(xi)), atol=1e-12)
            np.testing.assert_allclose(e_ad[k, j], expm(se3.ad(xi)), atol=1e-12)
    if not screw:  # the undecomposed helical factor does carry its pitch
        assert np.abs(np.sum(chain.twists[:, :3] * chain.twists[:, 3:], axis=1)).max() > 1e-3


def test_cumulative_adjoints_are_the_adjoints_of_the_cumulative_products() -> None:
    chain = Chain.from_model(paper("scara", "strict"))
    theta = random_theta(paper("scara", "strict"), 9, np.random.default_rng(5))
    ads = chain.cumulative_adjoints(theta)
    e = chain.factors(chain.coefficients(theta))
    c = np.broadcast_to(np.eye(4), e.shape[1:])
    for k in range(chain.n + 1):
        np.testing.assert_allclose(ads[:, :, k], se3.adjoint(c), atol=1e-9)
        if k < chain.n:
            c = c @ e[k]
    np.testing.assert_allclose(c @ chain.tool, chain.forward(theta), atol=1e-9)


def test_a_left_map_folds_into_the_product() -> None:
    """jacobian_times(..., left=W) = W (A B), ratio and pitch columns included, also
    across the blocks of CHUNK samples."""
    from poe_calibration.core.fit import jacobian

    model = paper("scara", "strict")
    chain = Chain.from_model(model)
    rng = np.random.default_rng(6)
    for m in (9, jacobian.CHUNK + 5):
        theta = random_theta(model, m, rng)
        basis = rng.normal(size=(Layout.of(chain).size, 11))
        left = rng.normal(size=(m, 6, 6))
        plain = jacobian.jacobian_times(chain, theta, basis)
        np.testing.assert_allclose(jacobian.jacobian_times(chain, theta, basis, left=left),
                                   left @ plain, rtol=1e-10, atol=1e-9)
