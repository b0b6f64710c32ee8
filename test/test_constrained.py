"""The constrained method against an independent solver of the same problem.

The reference below minimises the whitened spatial error (eq. 5) on the relations by
feasible Gauss–Newton in the full Adjoint-error parametrisation: the Jacobian of all
6n + 6 twist and tool errors (ratios and pitches where calibrated), the tangent space
of the relations from an SVD of their Jacobian, every step projected back onto them by
``constraints.project``. It shares no error basis, tangent, retraction or
Levenberg–Marquardt code with ``identify``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.fit.bases import Tangent, change_map, constrained_basis, free_basis
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.jacobian import Layout, calibration_jacobian, spatial_error
from poe_calibration.core.fit.problem import ratio_pitch_masks
from poe_calibration.core.fit.solver import METHOD_FTOL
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
FTOL = METHOD_FTOL["constrained"]  # the fit's stopping rule: a gain below ftol of the cost
EPS = float(np.finfo(float).eps)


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


class Reference(NamedTuple):
    """The independent solver's optimum and what bounds a comparison with it."""

    chain: Chain
    cost: float
    step: float  # length of its last Gauss–Newton step, scaled coordinates
    floor: float  # the length a step has from round-off alone, there
    resolution: float  # the round-off of the cost itself
    sigma_min: float  # smallest identifiable singular value of the Jacobian on the relations
    pull: float  # the cost's slope across the relations (the data break them)
    off: Callable[[Chain], float]  # how far a chain is off the relations, scaled coordinates


def _residual_roundoff(samples: Samples, white: np.ndarray, n: int) -> float:
    """A bound on how far round-off moves the whitened residual (its norm): forward
    kinematics multiplies n + 1 rigid motions, each rounding translations at ε of the
    poses' size and rotations at ε, and the whitening carries both into every row."""
    size = np.linalg.norm(samples.poses[:, :3, 3], axis=1)
    terms = np.c_[np.repeat(size[:, None], 3, axis=1), np.ones((size.size, 3))]
    return (n + 1) * EPS * float(np.linalg.norm(np.einsum("mij,mj->mi", np.abs(white), terms)))


def _relations(chain: Chain, rel: Relations, scale: np.ndarray, big_l: float,
               angle_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The relations' residual and Jacobian in the scaled coordinates (the twist and
    tool errors, then the common points), length rows over the chain's scale."""
    c, cx, cp = residual_and_jacobian(chain, rel, intersection_points(chain, rel))
    gx = np.zeros((cx.shape[0], scale.size))
    for k in range(chain.n):  # δξₖ = −ad(ξₖ) δηₖ
        gx[:, 6 * k:6 * k + 6] = cx[:, 6 * k:6 * k + 6] @ -se3.ad(chain.twists[k])
    g = np.hstack([gx * scale, cp])
    c = np.array(c, dtype=float)
    g[angle_rows:] /= big_l
    c[angle_rows:] /= big_l
    return c, g


def reference_optimum(model, samples: Samples, start: Chain) -> Reference:
    """Feasible Gauss–Newton from ``start`` until its step is round-off.

    With the residual's round-off bounded by δ (:func:`_residual_roundoff`), a step
    z = (AT)⁺ y carries round-off up to δ / σ_min (AT: the whitened Jacobian on the
    relations' tangent, in scaled coordinates: lengths over the chain's scale, angles),
    and the cost y·y up to 2‖y‖δ + δ². A step is taken when it does not raise the cost by
    more than that (near the optimum the cost cannot tell a real step from round-off:
    whitened residuals of 0.02 mm noise against metre-sized poses lose about five of
    their digits), halved while it does; it stops once the step is below δ / σ_min, or
    when no step can be taken.

    The relations hold only to round-off (``project``'s tolerance), and across them the
    cost is steep: it returns that slope, the normal part of the cost's gradient 2Aᵀy,
    and how far a chain is off the relations along the normal space (the least-squares
    move that zeroes their residual), so that a comparison can allow for both."""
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
    delta = _residual_roundoff(samples, white, n)
    y = _residual(chain, samples, white)
    for _ in range(60):
        a = (white @ calibration_jacobian(chain, samples.theta)[0][:, :, cols]).reshape(
            -1, cols.size) * scale
        _, g = _relations(chain, rel, scale, big_l, angle_rows)
        _, s, vt = np.linalg.svd(g)
        null = vt[int(np.sum(s > 1e-10 * s[0])):].T[:cols.size]
        u, s2, _ = np.linalg.svd(null, full_matrices=False)
        tangent = u[:, s2 > 1e-10]
        # the kernel of the Adjoint errors sits at round-off, far below the cut-off
        z, _, rank, sv = np.linalg.lstsq(a @ tangent, y, rcond=None)
        sigma_min = float(sv[rank - 1])
        cost, last_step = float(y @ y), float(np.linalg.norm(z))
        resolution = 2 * math.sqrt(cost) * delta + delta**2
        if last_step <= delta / sigma_min:
            break
        step = 1.0
        while step > 1e-6:  # halve a step that fits worse by more than round-off
            full = np.zeros(lay.size)
            full[cols] = tangent @ (step * z) * scale
            trial = project(chain.updated(*lay.split(full)), rel)
            y_trial = _residual(trial, samples, white)
            if y_trial @ y_trial <= cost + resolution:
                break
            step /= 2
        else:
            break
        chain, y = trial, y_trial

    def normal(v: np.ndarray) -> np.ndarray:
        return v - tangent @ (tangent.T @ v)

    def off(other: Chain) -> float:
        c_other, _ = _relations(other, rel, scale, big_l, angle_rows)
        return float(np.linalg.norm(normal(np.linalg.lstsq(g, c_other, rcond=None)[0][
            :cols.size])))

    pull = float(np.linalg.norm(normal(2 * a.T @ y)))
    return Reference(chain, cost, last_step, delta / sigma_min, resolution, sigma_min, pull,
                     off)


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
    """The paper's 6-DoF robot, 0.02 mm / 0.0002 rad: the same cost and model as the
    reference, to what the fit's own stopping rule promises.

    The fit stops when its next step predicts a gain below ftol of the cost, so its cost
    is within ftol·cost of the optimum, plus the round-off of either cost, plus what
    either model's distance off the relations (round-off) is worth across them, where
    the data pull hard; its parameters are within √(ftol·cost) / σ_min of it in scaled
    coordinates, and a twist or tool difference (ω, v / L, rotation, position / L) is at
    most twice that."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", variant)
    samples = simulated_samples(Setup(nominal, truth, calibration_poses=poses),
                                np.random.default_rng(seed))
    free = fit(nominal, samples, FIXED)
    cons = fit(nominal, samples, CONSTRAINED)
    ref = reference_optimum(nominal, samples, Chain.from_model(free.model))
    assert ref.step <= ref.floor  # the reference itself converged: its last step is round-off
    rel = Relations.from_model(nominal)
    assert violation(ref.chain, rel) < 1e-10
    got = Chain.from_model(cons.model)
    assert cons.converged and violation(got, rel) < 1e-10
    # the relations cost something: the free optimum is elsewhere
    assert free.cost_history[-1] < (1 - 1e-3) * ref.cost
    across = ref.pull * (ref.off(ref.chain) + ref.off(got))
    assert abs(cons.cost_history[-1] - ref.cost) <= (FTOL * ref.cost + 2 * ref.resolution
                                                      + across)
    bound = 2 * math.sqrt(FTOL * ref.cost) / ref.sigma_min + ref.floor
    for name, value in _differences(got, ref.chain).items():
        assert value <= bound, name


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
    # the step predicts a gain below ftol of the cost; taken, it may rise by as much
    assert abs(first - last) <= 2 * FTOL * first
