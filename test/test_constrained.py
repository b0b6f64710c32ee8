"""The constrained method against an independent solver of the same problem.

The reference below minimises the whitened spatial error (eq. 5) on the relations by
feasible Gauss–Newton in the full Adjoint-error parametrisation: the Jacobian of all
6n + 6 twist and tool errors (ratios and pitches where calibrated), the tangent space
of the relations from an SVD of their Jacobian, every step projected back onto them by
``constraints.project``. It shares no error basis, tangent, retraction or
Levenberg–Marquardt code with ``identify``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.fit.bases import Tangent, change_map, constrained_basis, free_basis
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.jacobian import Layout, calibration_jacobian, spatial_error
from poe_calibration.core.fit.problem import ratio_pitch_masks
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import (
    Relations,
    chain_scale,
    intersection_points,
    project,
    residual_and_jacobian,
    violation,
)
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.core.spatial import se3

# the stated noise in every fit here: the tests are about the optimum at a given noise
FIXED = FitSpec(noise="fixed")
CONSTRAINED = FitSpec(method="constrained", noise="fixed")


def _whitening(positions: np.ndarray, sigma_p: float, sigma_o: float) -> np.ndarray:
    """[[I, −p̂], [0, I]] / σ per sample: noise in the measurement frame (core.measurement.noise)."""
    w = np.zeros((len(positions), 6, 6))
    w[:, :3, :3] = np.eye(3) / sigma_p
    w[:, :3, 3:] = -se3.skew(positions) / sigma_p
    w[:, 3:, 3:] = np.eye(3) / sigma_o
    return w


def _residual(chain: Chain, samples: Samples, white: np.ndarray) -> np.ndarray:
    err = spatial_error(samples.poses, chain.forward(samples.theta))
    return np.einsum("mij,mj->mi", white, err).reshape(-1)


def reference_optimum(model, samples: Samples, start: Chain) -> tuple[Chain, float, float]:
    """(chain, cost, length of the last Gauss–Newton step) of feasible Gauss–Newton from
    ``start``. It stops when the cost changes by at most 1e-15 of itself or no step
    lowers it (round-off: whitened residuals of 0.02 mm noise against metre-sized poses
    lose about five of their digits); the length of the last step, in the scaled
    coordinates (lengths over the chain's scale, angles), says whether that was the
    optimum."""
    rel = Relations.from_model(model)
    meas = model.default_measurement()
    white = _whitening(samples.poses[:, :3, 3], meas.sigma_position, meas.sigma_orientation)
    chain = project(start, rel)
    n, lay = chain.n, Layout.of(chain)
    ratios, pitches = ratio_pitch_masks(model)
    cols = np.r_[np.arange(6 * n + 6), [lay.ratio(j) for j in np.flatnonzero(ratios)],
                 [lay.pitch(j) for j in np.flatnonzero(pitches)]].astype(int)
    big_l = chain_scale(chain)
    angle_rows = len(rel.perpendicular) + 3 * len(rel.parallel)
    # unknowns [t; r] per factor and the tool with δv = L t: lengths and angles alike
    scale = np.r_[np.tile(np.r_[np.full(3, big_l), np.ones(3)], n + 1),
                  np.ones(cols.size - 6 * n - 6)]
    y = _residual(chain, samples, white)
    last_step = np.inf
    for _ in range(60):
        a = (white @ calibration_jacobian(chain, samples.theta)[0][:, :, cols]).reshape(
            -1, cols.size) * scale
        _, cx, cp = residual_and_jacobian(chain, rel, intersection_points(chain, rel))
        gx = np.zeros((cx.shape[0], cols.size))
        for k in range(n):  # δξₖ = −ad(ξₖ) δηₖ
            gx[:, 6 * k:6 * k + 6] = cx[:, 6 * k:6 * k + 6] @ -se3.ad(chain.twists[k])
        g = np.hstack([gx * scale, cp])
        g[angle_rows:] /= big_l
        _, s, vt = np.linalg.svd(g)
        null = vt[int(np.sum(s > 1e-10 * s[0])):].T[:cols.size]
        u, s2, _ = np.linalg.svd(null, full_matrices=False)
        tangent = u[:, s2 > 1e-10]
        z = np.linalg.lstsq(a @ tangent, y, rcond=None)[0]
        last_step = float(np.linalg.norm(z))
        cost, step = float(y @ y), 1.0
        while step > 1e-6:  # halve a step that fits worse
            full = np.zeros(lay.size)
            full[cols] = tangent @ (step * z) * scale
            trial = project(chain.updated(*lay.split(full)), rel)
            y_trial = _residual(trial, samples, white)
            if y_trial @ y_trial <= cost:
                break
            step /= 2
        else:
            break
        chain, y = trial, y_trial
        if abs(cost - y @ y) <= 1e-15 * cost:
            break
    return chain, float(y @ y), last_step


def _differences(got: Chain, want: Chain) -> dict[str, float]:
    """Largest differences: ω and the tool rotation absolute (unit vectors and
    matrices), v and the tool translation relative to the chain's length scale."""
    big_l = chain_scale(want)
    return {"omega": float(np.abs(got.twists[:, 3:] - want.twists[:, 3:]).max()),
            "v": float(np.abs(got.twists[:, :3] - want.twists[:, :3]).max() / big_l),
            "tool rotation": float(np.abs(got.tool[:3, :3] - want.tool[:3, :3]).max()),
            "tool position": float(np.abs(got.tool[:3, 3] - want.tool[:3, 3]).max() / big_l)}


@pytest.mark.parametrize("variant", ["strict", "relax"])
@pytest.mark.parametrize(("poses", "seed"), [(100, 0), (100, 3), (1000, 1)])
def test_constrained_fit_reaches_the_optimum_of_an_independent_solver(
        variant: str, poses: int, seed: int) -> None:
    """The paper's 6-DoF robot, 0.02 mm / 0.0002 rad: same cost and model to 1e-9."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", variant)
    samples = simulated_samples(Setup(nominal, truth, calibration_poses=poses),
                                np.random.default_rng(seed))
    free = fit(nominal, samples, FIXED)
    cons = fit(nominal, samples, CONSTRAINED)
    ref, ref_cost, ref_step = reference_optimum(nominal, samples, Chain.from_model(free.model))
    assert ref_step < 1e-12  # the reference itself converged: its last step is round-off
    rel = Relations.from_model(nominal)
    assert violation(ref, rel) < 1e-10
    got = Chain.from_model(cons.model)
    assert cons.converged and violation(got, rel) < 1e-10
    # the relations cost something: the free optimum is elsewhere
    assert free.cost_history[-1] < (1 - 1e-3) * ref_cost
    assert cons.cost_history[-1] == pytest.approx(ref_cost, rel=1e-9)
    for name, value in _differences(got, ref).items():
        assert value < 1e-9, name


@pytest.mark.parametrize("robot", ["6dof", "scara"])
def test_the_tangent_basis_spans_the_composed_constrained_basis(robot: str) -> None:
    """On the relations, the free basis restricted to their tangent space (what the fit
    steps in) moves the model exactly as the paper's composed basis does (III.A-E)."""
    nominal = paper(robot, "nominal")
    rel, masks = Relations.from_model(nominal), ratio_pitch_masks(nominal)
    chain = project(Chain.from_model(paper(robot, "relax")), rel)  # off the nominal
    composed = constrained_basis(chain, rel, *masks)
    assert composed.composed
    free = free_basis(chain, *masks)
    tangent = Tangent.at(chain, rel, free.matrix, intersection_points(chain, rel))
    assert tangent.size == composed.size == {"6dof": 21, "scara": 19}[robot]
    moves = change_map(chain)  # model changes: the kernel of the Jacobian drops out
    a, b = moves @ tangent.basis().matrix, moves @ composed.matrix
    assert np.linalg.matrix_rank(a, tol=1e-8) == tangent.size
    both = np.linalg.matrix_rank(np.hstack([a, b]), tol=1e-8)
    assert both == tangent.size  # the same span
    # and a tangent direction keeps every relation to first order
    x = tangent.null @ np.random.default_rng(0).normal(size=tangent.size)
    lay = Layout.of(chain)
    for eps in (1e-4, 1e-5):
        moved = chain.updated(*lay.split(free.matrix @ (eps * x)))
        assert violation(moved, rel) < 30 * eps**2 * chain_scale(chain)


def test_the_warm_start_lands_on_the_constrained_optimum() -> None:
    """The free solution moved onto the relations in the metric of the free Jacobian
    is the constrained Gauss–Newton step from it: one constrained iteration confirms
    it (counting the relations where they are broken, at the free solution, would
    take rows that are redundant on them and land far off)."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(3))
    free = fit(nominal, samples, FIXED)
    cons = fit(nominal, samples, CONSTRAINED, start=free.model)
    assert cons.iterations == 1 and cons.converged
    first, last = cons.cost_history[0], cons.cost_history[-1]
    assert abs(first - last) < 1e-9 * last
