"""The solver of identification: Levenberg–Marquardt on the whitened problem
(``core.fit.problem``), with exact model updates ξₖ ← Ad_{exp(δηₖ)} ξₖ (eq. 8) and the
constrained method's retraction or the projection method's projection after each step.

Convergence: the scaled step is below ``xtol``, an accepted step lowers the cost by
less than ``ftol`` of itself, the next step is predicted to, or (free method) the
decrease still to come, extrapolated from the last two, is below ``ftol`` of the cost;
else at ``max_iter`` the run says it did not converge. A trial point is evaluated by
its residual alone; the Jacobian is formed only when the fit goes on from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import InsufficientDataError
from poe_calibration.core.fit import bases
from poe_calibration.core.fit.problem import Linearisation, Point, Problem, take_step
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

if TYPE_CHECKING:
    from poe_calibration.core.fit.spec import FitSpec

Array = NDArray[np.float64]
# Free and constrained converge quadratically; the paper's projection method (a free
# step, then projection) is a fixed-point iteration that creeps linearly, so it stops
# when an iteration improves χ² by less than 1e-5 of itself, far below the noise.
METHOD_FTOL: dict[str, float] = {"free": 1e-10, "constrained": 1e-10, "projection": 1e-5,
                                 "offsets": 1e-10, "frames": 1e-10}
RANK_TOLERANCE = 1e-7  # singular values of the scaled Jacobian, relative to the largest
_TINY = float(np.finfo(float).tiny)


def needed_samples(parameters: int, rows: int = 6) -> int:
    """Fewest samples for ``parameters`` unknowns (6 equations a pose, 3 a position)."""
    return -(-parameters // rows)


def poorly_excited(samples: Samples, model: Model) -> list[str]:
    """Joints whose coordinate barely varies over the samples (< 0.05 rad, or 1 % of
    the reach for prismatic joints)."""
    spread = np.ptp(samples.theta, axis=0) * np.array([j.ratio for j in model.joints])
    reach = float(np.max(np.abs(model.tool[:3, 3]), initial=1.0))
    tol = np.array([0.01 * reach if j.type == "prismatic" else 0.05 for j in model.joints])
    return [j.name for j, s, t in zip(model.joints, spread, tol, strict=True) if s < t]



def numerical_rank(sv: Array, tol: float = RANK_TOLERANCE) -> tuple[int, float]:
    """(rank, threshold) of singular values ``sv`` (descending): those above ``tol``
    times the largest count; a relative tolerance, so units and scale do not matter."""
    threshold = float(tol * sv[0]) if sv.size else 0.0
    return int(np.sum(sv > threshold)), threshold


def _check_rank(sv: Array, p: int, samples: Samples, model: Model) -> None:
    """Refuse a rank-deficient problem, saying what is missing."""
    rank, threshold = numerical_rank(sv)
    if rank < p:
        need = max(needed_samples(p, 3 if samples.position_only else 6), 2 * model.n)
        raise InsufficientDataError(
            f"the samples determine only {rank} of {p} parameters (rank-deficient Jacobian: "
            f"{p - rank} singular values of the scaled, whitened Jacobian below "
            f"{RANK_TOLERANCE:g} x the largest = {threshold:.3g}); poorly excited joints: "
            f"{', '.join(poorly_excited(samples, model)) or 'none'}; add samples spread over "
            f"every joint's range (at least {need} in all)",
            needed=max(need, len(samples) + 1), have=len(samples))


@dataclass
class Run:
    """The outcome of one Levenberg–Marquardt run."""

    point: Point  # where it stopped
    basis: bases.ErrorBasis  # the basis of its last linearisation
    iterations: int
    converged: bool
    reason: str
    history: list[float]
    singular_values: Array
    start: Point | None = None  # the point it started from
    state: Linearisation | None = None  # its last linearisation (at or next to ``point``)


def _scaled_normal_equations(state: Linearisation) -> tuple[Array, Array, Array]:
    """JᵀJ and Jᵀr with unit-norm columns (Jacobi scaling), and the column norms."""
    jtj, jtr = state.normal_equations()
    scale = np.sqrt(np.maximum(jtj.diagonal(), _TINY))  # a zero column stays zero
    inverse = 1.0 / scale
    return jtj * inverse * inverse[:, None], jtr * inverse, scale


def _solve_damped(a: Array, b: Array) -> Array:
    """a⁻¹ b for the damped normal matrix: numpy's LU, least squares if it is singular.
    (LAPACK's Cholesky dposv is a little faster per solve, but scipy.linalg for it
    took longer to import than all of a command's other work: benchmarks/STARTUP.md.)"""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(a, b, rcond=None)[0]


def _remaining_gain(history: list[float]) -> float:
    """The cost decrease still to come, extrapolated as a geometric series from the
    last two decreases (inf while there are fewer or they do not contract).

    The free method converges quadratically (or linearly at a tiny rate: the residuals
    are noise, small against the lever arms), so this overestimates what is left and
    stopping on it saves linearising once more only to see a negligible step. The
    projection method is not used with it: its projection makes it converge linearly
    at a rate that can grow near the end; nor the constrained one, which stops on the
    predicted change so that it can take its last step (``_take_last_step``)."""
    if len(history) < 3:
        return np.inf
    last, before = history[-2] - history[-1], history[-3] - history[-2]
    if not 0 < last < before:
        return np.inf
    rate = last / before
    return last * rate / (1 - rate)


def levenberg_marquardt(problem: Problem, chain: Chain, opt: FitSpec, samples: Samples,
                         model: Model) -> Run:
    """Minimise the whitened spatial error from ``chain`` in the problem's method."""
    start = problem.evaluate(chain)
    state = problem.linearise(start)
    p = state.size
    if problem.rows * len(samples) < p:
        need = needed_samples(p, problem.rows)
        raise InsufficientDataError(
            f"{len(samples)} samples give {problem.rows * len(samples)} equations for {p} "
            f"parameters: need at least {need} samples ({need - len(samples)} more)",
            needed=need, have=len(samples))
    run = Run(start, state.basis, 0, False, "maximum iterations reached", [start.cost],
               np.zeros(0), start=start, state=state)
    ftol = opt.ftol if opt.ftol is not None else METHOD_FTOL[problem.method]

    def negligible(change: float, cost: float) -> bool:
        # relative, with a floor at round-off of the starting cost (noise-free data)
        return change <= ftol * cost + 1e-24 * run.history[0]

    lam, nu = 1e-9, 2.0
    eye = np.eye(p)
    for it in range(1, opt.max_iter + 1):
        run.iterations = it
        h, g, scale = _scaled_normal_equations(state)
        if it == 1:
            run.singular_values = np.sqrt(np.clip(np.linalg.eigvalsh(h)[::-1], 0, None))
            _check_rank(run.singular_values, p, samples, model)
        step = 1.0  # projection method: halved while the projected step fits worse
        for _ in range(20):  # Levenberg–Marquardt with Nielsen's damping update
            dx = step * _solve_damped(h + lam * eye, g)
            predicted = float(dx @ (2 * g - h @ dx))
            if negligible(predicted, state.cost):
                break  # even the model predicts no gain: converged
            trial = problem.evaluate(problem.constrain(
                take_step(state.chain, state.basis.matrix, dx / scale), state))
            gain = (state.cost - trial.cost) / predicted
            if problem.method == "projection":
                # the paper's projection: a Gauss–Newton step, projected; halved until the
                # projected model fits better (else it can run away from a poor start)
                if trial.cost <= state.cost:
                    break
                step /= 2
                if step < 0.1:  # step-and-project can do no better from here
                    run.reason, run.converged = _projection_stop(problem, state, h, g)
                    return run
                continue
            if trial.cost <= state.cost and gain > 0:
                lam *= max(1 / 3, 1 - (2 * gain - 1) ** 3)
                nu = 2.0
                break
            lam, nu = lam * nu, nu * 2
        else:
            run.reason, run.converged = "no step lowers the cost (converged to precision)", True
            break
        if negligible(predicted, state.cost):
            run.reason, run.converged = "predicted cost change below ftol", True
            if problem.method == "constrained":
                _take_last_step(problem, state, dx / scale, run, ftol * state.cost)
            break
        small_step = math.sqrt(dx @ dx) <= opt.xtol * (1 + math.sqrt(state.cost))
        small_gain = negligible(abs(state.cost - trial.cost), state.cost)
        run.point = trial
        run.history.append(trial.cost)
        if small_step or small_gain or trial.cost == 0.0:
            run.reason = "step below xtol" if small_step else "cost change below ftol"
            run.converged = True
            break
        if problem.method == "free" and negligible(_remaining_gain(run.history), trial.cost):
            run.reason, run.converged = "extrapolated remaining cost change below ftol", True
            break
        state = problem.linearise(trial)
        run.basis, run.state = state.basis, state
    return run


def _take_last_step(problem: Problem, state: Linearisation, step: Array, run: Run,
                    tolerance: float) -> None:
    """The constrained method's last, negligible step, taken unless it fits worse by
    more than ``tolerance`` (ftol of the cost).

    From the free solution moved onto the relations (the warm start) the fit is already
    within ftol of the optimum: the Gauss–Newton step predicts no gain worth another
    linearisation, but it still moves the parameters by up to a few 1e-9 of their
    scale. One retraction and one residual take them to the optimum. At this level the
    cost itself is round-off: the relations hold to about 1e-16 L, and across them the
    cost is steep when the data break them (it can rise by 1e-10 of itself)."""
    trial = problem.evaluate(problem.constrain(take_step(state.chain, state.basis.matrix, step),
                                               state))
    if trial.cost <= state.cost + tolerance:
        run.point = trial
        run.history.append(trial.cost)




def _projection_stop(problem: Problem, state: Linearisation, h: Array,
                     g: Array) -> tuple[str, bool]:
    """Why the projection method stopped where no shortened projected step fits better,
    and whether that is convergence.

    It is when the point is the method's fixed point: the free Gauss-Newton step from
    it would lower χ² only by what projecting onto k relations costs when they hold,
    about χ²(k) (k + 6·sqrt(2k) allowed, in units of the cost per degree of freedom
    where that exceeds 1: noise stated too small). A larger free gain means the
    projection keeps undoing a step worth far more (seen on target positions, whose
    target coordinates the projection of the twists does not follow): not converged,
    said so."""
    free_gain = float(g @ _solve_damped(h, g))
    k = bases.relation_count(state.chain, problem.rel) if not problem.rel.empty else 0
    dof = max(state.residual.size - g.size, 1)
    allowed = (k + 6 * math.sqrt(2 * k)) * max(1.0, state.cost / dof)
    if free_gain <= allowed:
        return "projection reached a fixed point", True
    return (f"projection stalled: no projected step fits better, but the free step would "
            f"still lower chi-square by {free_gain:.4g} (about {k} for the {k} relations "
            "alone): not the optimum on the relations; use the constrained method"), False


def warm_start(problem: Problem, chain: Chain, opt: FitSpec, samples: Samples, model: Model,
               start: Model | None) -> tuple[Chain, int, Point | None]:
    """The constrained fit's start: the free solution (``start``, else fitted here from
    ``chain``, the nominal model) moved onto the relations in the metric of the free
    Jacobian; the free fit's iterations and its first point."""
    free, near, iterations, first = problem.for_method("free"), None, 0, None
    if start is not None:
        chain = Chain.from_model(start)
    problem.coefficients(chain)  # computed once, for both fits
    if start is None:
        run = levenberg_marquardt(free, chain, opt, samples, model)
        chain, near, iterations, first = (run.point.chain, run.state, run.iterations,
                                          run.start)
    problem.keep_free_basis(free)
    return problem.onto_relations(chain, near), iterations, first
