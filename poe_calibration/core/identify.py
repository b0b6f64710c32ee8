"""Identification: Levenberg–Marquardt on the spatial error of eq. (5).

Each iteration linearises y = vee(log(g_meas g⁻¹)) ≈ A B x with the Jacobian A of
eqs. (3)/(8)/(36) and an error basis B, solves the whitened, column-scaled
least-squares step, and updates the model exactly: ξₖ ← Ad_{exp(δηₖ)} ξₖ,
Γ ← exp(δη_Γ) Γ, r ← r + δr, h ← h + δh. B is the free basis; the constrained method
steps in its restriction to the tangent space of the relations at the current model
(``bases.Tangent``, one small SVD) and restores them after each step
(``retraction``); the projection method steps freely and projects (III).

The residuals are whitened with the measurement noise (``core.noise``): stated
(``noise="fixed"``) or estimated from the residuals by variance components and refitted
until they settle (``noise="auto"``, the default), in the frame where the noise lives.

Convergence: the scaled step is below ``xtol``, an accepted step lowers the cost by
less than ``ftol`` of itself, the next step is predicted to, or (free method) the
decrease still to come, extrapolated from the last two, is below ``ftol`` of the cost;
else at ``max_iter`` the result says it did not converge. A trial point is evaluated
by its residual alone; the Jacobian is formed only when the fit goes on from it.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core import bases, check_targets, jacobian, sanity, se3
from poe_calibration.core import noise as noise_model
from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.constraints import (
    Relations,
    check_nominal,
    intersection_points,
    project,
    violation,
)
from poe_calibration.core.errors import InsufficientDataError, ModelError
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import Model, pitch_joints
from poe_calibration.core.retraction import retract
from poe_calibration.core.samples import Samples

Array = NDArray[np.float64]
Method = Literal["free", "constrained", "projection"]
Weighting = Literal["whiten", "none"]
METHODS: tuple[str, ...] = ("free", "constrained", "projection")
# Free and constrained converge quadratically; the paper's projection method (a free
# step, then projection) is a fixed-point iteration that creeps linearly, so it stops
# when an iteration improves χ² by less than 1e-5 of itself, far below the noise.
METHOD_FTOL: dict[str, float] = {"free": 1e-10, "constrained": 1e-10, "projection": 1e-5}
WEIGHTINGS: tuple[str, ...] = ("whiten", "none")
NOISE_FRAME_CHOICES: tuple[str, ...] = (*noise_model.NOISE_FRAMES, "auto")
RANK_TOLERANCE = 1e-7  # singular values of the scaled Jacobian, relative to the largest
_TINY = float(np.finfo(float).tiny)
Sigma = float | tuple[float, ...] | None


@dataclass(frozen=True)
class Options:
    """Identification settings, plain values a node or a command line passes through.

    ``sigma_*``: the noise to whiten with, one number or three per axis (default: the
    model's measurement section). ``noise``: ``auto`` estimates the noise from the
    residuals (starting from those sigmas), ``fixed`` keeps them. ``noise_frame``:
    ``measurement`` or ``tool`` (``core.noise``); None takes the model's
    ``measurement.noise_frame``, and where that is not stated either ``auto`` picks
    the more likely of the two for full poses (``measurement`` otherwise); ``auto``
    asks for that choice explicitly. ``check_scale``: refuse samples whose units or
    frame cannot be the model's (``core.sanity``).
    """

    method: Method = "free"
    weighting: Weighting = "whiten"
    sigma_position: Sigma = None
    sigma_orientation: Sigma = None
    max_iter: int = 60
    warm_start: bool = True  # constrained: start from the free solution on the relations
    xtol: float = 1e-11
    ftol: float | None = None  # default 1e-10; projection 1e-5 (see METHOD_FTOL)
    noise: str = "auto"
    noise_frame: str | None = None
    check_scale: bool = True


@dataclass(frozen=True)
class ResidualStats:
    """Position and orientation residuals of a model against samples (model units)."""

    rms_position: float
    rms_orientation: float
    max_position: float
    max_orientation: float

    @staticmethod
    def of(measured: Array, model_poses: Array) -> ResidualStats:
        d = measured[:, :3, 3] - model_poses[:, :3, 3]
        rot = np.swapaxes(model_poses[:, :3, :3], 1, 2) @ measured[:, :3, :3]
        return ResidualStats.of_squares(se3.dot(d, d), se3.rotation_angle(rot) ** 2)

    @staticmethod
    def of_squares(position: Array, orientation: Array | None) -> ResidualStats:
        """From squared position and orientation errors per sample (m,); orientation
        NaN when None (target positions)."""
        a2 = np.full(1, np.nan) if orientation is None else orientation
        return ResidualStats(math.sqrt(position.mean()), math.sqrt(a2.mean()),
                             math.sqrt(position.max()), math.sqrt(a2.max()))


@dataclass(frozen=True)
class Result:
    """What an identification gives back."""

    model: Model
    method: Method
    weighting: Weighting
    samples_used: int
    parameters: int  # columns of the error basis
    rank: int  # numerical rank of the whitened Jacobian in that basis
    iterations: int
    converged: bool
    reason: str
    before: ResidualStats
    after: ResidualStats
    singular_values: Array  # of the whitened Jacobian with unit-norm columns
    constraint_violation: float
    basis_composed: bool  # constrained: False, the fit steps in the tangent basis (Tangent)
    cost_history: list[float] = field(default_factory=list)
    sigma_position: float = float("nan")  # the noise the residuals were whitened with
    sigma_orientation: float = float("nan")  # (RMS over axes and targets)
    noise: noise_model.Estimate | None = None  # how that noise came about
    check_targets: tuple[str, ...] = ()  # targets carried through, never measured
    rank_threshold: float = float("nan")  # singular values above it count in ``rank``
    position_only: bool = False  # fitted to target positions (3 rows a sample)


def ratio_pitch_masks(model: Model) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which ratios and pitches are identified."""
    names, screws = model.joint_names, pitch_joints(model)
    ratios = np.array([n in model.calibrate_ratios for n in names])
    pitches = np.array([n in screws for n in names])
    return ratios, pitches


@dataclass(frozen=True)
class _Point:
    """The whitened residual of the problem at one chain."""

    chain: Chain
    residual: Array  # (dm,), d = 6 rows a pose, 3 a target position
    error: Array  # the same unwhitened (m, d): spatial errors or position errors
    poses: Array  # the model's tool poses (m, 4, 4)
    positions: Array | None  # the model's target positions (m, 3), position-only data

    @cached_property
    def cost(self) -> float:
        return float(self.residual @ self.residual)


@dataclass(frozen=True)
class _Linearisation:
    """The whitened problem linearised at one point."""

    point: _Point
    basis: bases.ErrorBasis  # the basis the method steps in
    jacobian: Array  # (dm, p) in ``basis``; constrained: (dm, p_free) in the free basis
    # constrained method: the relations linearised in the free basis; the step is taken
    # in the coordinates of its tangent space, ``basis`` = B_f N
    tangent: bases.Tangent | None = None

    @cached_property
    def gram(self) -> tuple[Array, Array]:
        """JᵀJ and Jᵀr of ``jacobian``; (A B_f)ᵀ(A B_f) is the retraction's metric."""
        return self.jacobian.T @ self.jacobian, self.jacobian.T @ self.residual

    def normal_equations(self) -> tuple[Array, Array]:
        """JᵀJ and Jᵀr in the coordinates of ``basis``: NᵀJᵀJN and NᵀJᵀr for the
        constrained method, whose Jacobian in B_f N is never formed."""
        jtj, jtr = self.gram
        if self.tangent is None:
            return jtj, jtr
        null = self.tangent.null
        return null.T @ jtj @ null, null.T @ jtr

    def basis_jacobian(self) -> Array:
        """The whitened Jacobian (dm, p) in the coordinates of ``basis``: ``jacobian``,
        times N for the constrained method (the redundancy numbers of the noise
        estimation need it; the fit itself uses only ``normal_equations``)."""
        return self.jacobian if self.tangent is None else self.jacobian @ self.tangent.null

    @property
    def chain(self) -> Chain:
        return self.point.chain

    @property
    def residual(self) -> Array:
        return self.point.residual

    @property
    def cost(self) -> float:
        return self.point.cost


class _Problem:
    """The whitened least-squares problem for one sample set and method: 6 rows a
    sample for full poses (eq. 5), 3 for a target position."""

    def __init__(self, samples: Samples, weighting: str, noise: noise_model.Noise,
                 method: str, rel: Relations, masks: tuple[NDArray[np.bool_], ...],
                 weights: Array | None = None):
        self.theta = samples.theta
        self.poses = samples.poses
        # g_meas⁻¹ of the spatial error (eq. 5)
        self.inverse = None if samples.position_only else se3.inverse(samples.poses)
        self.markers = samples.markers
        self.rows = 3 if samples.position_only else 6
        self.white: Array | None = (noise_model.whitening(noise, samples)
                                    if weighting == "whiten" else None)
        if weights is not None:  # per-sample weights of a robust (IRLS) fit
            root = np.sqrt(np.asarray(weights, dtype=float))[:, None, None]
            self.white = root * (np.eye(self.rows) if self.white is None else self.white)
        self.method, self.rel, self.masks = method, rel, masks
        self._free: bases.ErrorBasis | None = None
        # constrained: the chain the last retraction left and its intersection points
        self._centres: tuple[Chain, Array] | None = None
        self.relation_rank: int | None = None  # independent relations (on them)
        self._free_terms: jacobian.BasisTerms | None = None  # prepared with the free basis
        # the factors' functions of θ: fixed unless a ratio or pitch is identified
        self._coefficients: tuple[Array, Array, Array] | None = None

    def for_method(self, method: str) -> _Problem:
        """The same whitened samples for another method (the constrained fit's free
        warm start): the whitening, g_meas⁻¹ and the factor coefficients are shared,
        the method's own state (kept basis, intersection points) starts afresh."""
        other = copy.copy(self)
        other.method = method
        other._free = other._free_terms = other._centres = other.relation_rank = None
        return other

    def _apply(self, rows: Array) -> Array:
        """Whiten (m, d, k) rows sample by sample."""
        return rows if self.white is None else self.white @ rows

    def coefficients(self, chain: Chain) -> Array:
        """``Chain.coefficients`` of the samples, kept while the chain's ratios and
        pitches (all they depend on) stay those they were computed with."""
        kept = self._coefficients
        if kept is None or not (_same(kept[0], chain.ratios) and _same(kept[1], chain.pitch)):
            kept = self._coefficients = (chain.ratios, chain.pitch,
                                         chain.coefficients(self.theta))
        return kept[2]

    def free_basis(self, chain: Chain) -> bases.ErrorBasis:
        """The free basis, kept from an earlier chain while it still complements the
        kernel (``bases.still_complementary``)."""
        if self._free is None or not bases.still_complementary(self._free, chain):
            self._free = bases.free_basis(chain, *self.masks,
                                          points=self.markers is not None)
            self._free_terms = jacobian.BasisTerms.of(self._free.matrix,
                                                      jacobian.Layout.of(chain))
        return self._free

    def basis(self, chain: Chain) -> bases.ErrorBasis:
        """The method's error basis as the analyses see it (``linearised``): the
        composed constrained basis (III.A–E), else the free one (projection steps
        freely, eq. III). The fit itself steps in the tangent basis (``linearise``)."""
        if self.method != "constrained" or self.rel.empty:
            return self.free_basis(chain)
        return bases.constrained_basis(chain, self.rel, *self.masks,
                                       points=self.markers is not None)

    def centres(self, chain: Chain) -> Array:
        """The intersection points of ``chain``: those the retraction that made it
        solved for, else the least-squares points of its axes."""
        kept = self._centres
        if kept is not None and kept[0] is chain:
            return kept[1]
        return intersection_points(chain, self.rel)

    def onto_relations(self, chain: Chain, near: _Linearisation | None = None) -> Chain:
        """``chain`` (a free solution) moved onto the relations by the retraction, in
        the metric of ``near``, a free linearisation at or near it (made here if None)."""
        if near is None:
            point = self.evaluate(chain)
            free = self.free_basis(chain)
            near = _Linearisation(point, free, self.jacobian_in(point, free))
        points = intersection_points(chain, self.rel)
        tangent = bases.Tangent.at(chain, self.rel, near.basis.matrix, points,
                                   self.relation_rank)
        out, points = retract(chain, self.rel, tangent, near.gram[0], points)
        self._centres = (out, points)
        return out

    def warm_start(self, chain: Chain, opt: Options, samples: Samples, model: Model,
                   start: Model | None) -> tuple[Chain, int, _Point | None]:
        """The constrained fit's start: the free solution (``start``, else fitted here
        from ``chain``, the nominal model) moved onto the relations in the metric of
        the free Jacobian; the free fit's iterations and its first point."""
        free, near, iterations, first = self.for_method("free"), None, 0, None
        if start is not None:
            chain = Chain.from_model(start)
        self.coefficients(chain)  # computed once, for both fits
        if start is None:
            run = _levenberg_marquardt(free, chain, opt, samples, model)
            chain, near, iterations, first = (run.point.chain, run.state, run.iterations,
                                              run.start)
        self._free, self._free_terms = free._free, free._free_terms  # kept while valid
        return self.onto_relations(chain, near), iterations, first

    def constrain(self, chain: Chain, state: _Linearisation) -> Chain:
        """After a step: restore the relations (constrained), or project onto them
        (the paper's projection method); the free method leaves the chain as it is."""
        if self.method == "constrained" and state.tangent is not None:
            out, points = retract(chain, self.rel, state.tangent, state.gram[0],
                                  self.centres(state.chain))
            self._centres = (out, points)
            return out
        if self.method == "projection":  # loosely while iterating; exactly at the end
            return project(chain, self.rel, tol=1e-10)
        return chain

    def evaluate(self, chain: Chain) -> _Point:
        """The whitened residual at ``chain``: spatial errors (eq. 5) or errors of the
        target positions."""
        g = chain.forward(self.theta, self.coefficients(chain))
        if self.markers is None:
            x, err = None, jacobian.spatial_error(self.poses, g, self.inverse)
        else:
            x = np.einsum("mij,mj->mi", g[:, :3, :3], chain.targets[self.markers]) + g[:, :3, 3]
            err = self.poses[:, :3, 3] - x
        y = err if self.white is None else np.einsum("mij,mj->mi", self.white, err)
        return _Point(chain, y.reshape(-1), err, g, x)

    def stats(self, point: _Point) -> ResidualStats:
        """Residual statistics at ``point``, from its unwhitened errors: |ω| of the
        spatial error is the rotation angle between model and measurement."""
        if point.positions is not None:
            return ResidualStats.of_squares(se3.dot(point.error, point.error), None)
        d = self.poses[:, :3, 3] - point.poses[:, :3, 3]
        w = point.error[:, 3:]
        return ResidualStats.of_squares(se3.dot(d, d), se3.dot(w, w))

    def norms(self, chain: Chain) -> Array:
        """Whitened error norm of every sample (m,)."""
        return np.linalg.norm(self.evaluate(chain).residual.reshape(-1, self.rows), axis=1)

    def linearise(self, point: _Point) -> _Linearisation:
        """The Jacobian at ``point`` in the free basis, kept while it complements the
        kernel; for the constrained method also the relations linearised in it, whose
        tangent space the step is taken in (no basis is composed per iteration)."""
        chain = point.chain
        free = self.free_basis(chain)
        if self.method != "constrained" or self.rel.empty:
            return _Linearisation(point, free, self.jacobian_in(point, free))
        tangent = bases.Tangent.at(chain, self.rel, free.matrix, self.centres(chain),
                                   self.relation_rank)
        if self.relation_rank is None:
            self.relation_rank = tangent.rank
        return _Linearisation(point, tangent.basis(), self.jacobian_in(point, free), tangent)

    def jacobian_in(self, point: _Point, basis: bases.ErrorBasis) -> Array:
        """The whitened Jacobian (dm, p) at ``point`` in ``basis``."""
        chain = point.chain
        cols = basis.matrix
        terms: jacobian.BasisTerms | Array = cols
        if basis is self._free and self._free_terms is not None:  # prepared with it
            terms = self._free_terms
        if self.markers is None:  # whitened in the product itself
            rows = jacobian.jacobian_times(chain, self.theta, terms, self.coefficients(chain),
                                           left=self.white)
        else:
            rows = jacobian.jacobian_times(chain, self.theta, terms, self.coefficients(chain))
            rows = self._apply(jacobian.point_jacobian(rows, point.poses, chain,
                                                       self.markers, cols)[0])
        return rows.reshape(-1, cols.shape[1])


def _same(a: Array, b: Array) -> bool:
    """Equal arrays; a step that leaves them alone passes the very same array on."""
    return a is b or np.array_equal(a, b)


def stated_noise(model: Model, samples: Samples, sigma_position: Sigma = None,
                 sigma_orientation: Sigma = None, frame: str | None = None) -> noise_model.Noise:
    """The noise as stated: the sigmas given, else the model's, in ``frame`` (else the
    model's noise frame, else the measurement frame)."""
    stated = model.measurement.noise_frame if model.measurement is not None else None
    return noise_model.initial(model, samples, frame or stated or "measurement",
                               sigma_position, sigma_orientation)


def _problem(model: Model, samples: Samples, method: str, weighting: str,
             sigma_position: Sigma = None, sigma_orientation: Sigma = None,
             noise: noise_model.Noise | None = None) -> _Problem:
    noise = noise or stated_noise(model, samples, sigma_position, sigma_orientation)
    return _Problem(samples, weighting, noise, method, Relations.from_model(model),
                    ratio_pitch_masks(model))


@single_blas_thread
def linearised(model: Model, samples: Samples, method: str = "free",
               weighting: str = "whiten", noise: noise_model.Noise | None = None,
               ) -> tuple[Array, bases.ErrorBasis]:
    """The whitened Jacobian (dm, p) of ``samples`` at the model, in a method's basis
    (whitened with ``noise``, default the model's stated noise)."""
    problem = _problem(model, samples, method, weighting, noise=noise)
    point = problem.evaluate(Chain.from_model(model))
    basis = problem.basis(point.chain)
    return problem.jacobian_in(point, basis), basis


def sample_residuals(model: Model, samples: Samples, weighting: str = "whiten",
                     sigma_position: Sigma = None, sigma_orientation: Sigma = None,
                     noise: noise_model.Noise | None = None) -> Array:
    """Whitened residual norm of every sample (m,): about √6 (√3 for a target
    position) for pure noise. ``noise`` (e.g. a fit's ``result.noise.noise``) takes
    precedence over the sigmas."""
    problem = _problem(model, samples, "free", weighting, sigma_position, sigma_orientation,
                       noise)
    return problem.norms(Chain.from_model(model))


def _step(chain: Chain, basis: Array, x: Array) -> Chain:
    lay = jacobian.Layout.of(chain)
    return chain.updated(*lay.split(basis @ x))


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


def residual_stats(chain: Chain, samples: Samples) -> ResidualStats:
    """Residuals of a chain on samples; orientation is NaN for target positions."""
    if not samples.position_only:
        return ResidualStats.of(samples.poses, chain.forward(samples.theta))
    x = chain.points(samples.theta, samples.target_index)[0]
    d = samples.positions - x
    return ResidualStats.of_squares(se3.dot(d, d), None)


def _check_targets(model: Model, samples: Samples) -> None:
    """Position-only samples need targets in the model, and markers among them (targets
    no sample sees are check targets, carried through: ``core.check_targets``)."""
    if samples.markers is None:
        return
    k = len(model.targets)
    if k == 0:
        raise ModelError("the samples are target positions but the model has no targets "
                         "section (the tool-frame positions of the reflectors)")
    bad = samples.markers[(samples.markers < 0) | (samples.markers >= k)]
    if bad.size:
        raise ModelError(f"marker {int(bad[0])} is not a target of the model (it has {k})")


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
class _Run:
    """The outcome of one Levenberg–Marquardt run."""

    point: _Point  # where it stopped
    basis: bases.ErrorBasis  # the basis of its last linearisation
    iterations: int
    converged: bool
    reason: str
    history: list[float]
    singular_values: Array
    start: _Point | None = None  # the point it started from
    state: _Linearisation | None = None  # its last linearisation (at or next to ``point``)


def _scaled_normal_equations(state: _Linearisation) -> tuple[Array, Array, Array]:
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


def _levenberg_marquardt(problem: _Problem, chain: Chain, opt: Options, samples: Samples,
                         model: Model) -> _Run:
    """Minimise the whitened spatial error from ``chain`` in the problem's method."""
    start = problem.evaluate(chain)
    state = problem.linearise(start)
    p = state.basis.size
    if problem.rows * len(samples) < p:
        need = needed_samples(p, problem.rows)
        raise InsufficientDataError(
            f"{len(samples)} samples give {problem.rows * len(samples)} equations for {p} "
            f"parameters: need at least {need} samples ({need - len(samples)} more)",
            needed=need, have=len(samples))
    run = _Run(start, state.basis, 0, False, "maximum iterations reached", [start.cost],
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
                _step(state.chain, state.basis.matrix, dx / scale), state))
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


def _take_last_step(problem: _Problem, state: _Linearisation, step: Array, run: _Run,
                    tolerance: float) -> None:
    """The constrained method's last, negligible step, taken unless it fits worse by
    more than ``tolerance`` (ftol of the cost).

    From the free solution moved onto the relations (the warm start) the fit is already
    within ftol of the optimum: the Gauss–Newton step predicts no gain worth another
    linearisation, but it still moves the parameters by up to a few 1e-9 of their
    scale. One retraction and one residual take them to the optimum. At this level the
    cost itself is round-off: the relations hold to about 1e-16 L, and across them the
    cost is steep when the data break them (it can rise by 1e-10 of itself)."""
    trial = problem.evaluate(problem.constrain(_step(state.chain, state.basis.matrix, step),
                                               state))
    if trial.cost <= state.cost + tolerance:
        run.point = trial
        run.history.append(trial.cost)


def _projection_stop(problem: _Problem, state: _Linearisation, h: Array,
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


def _check_options(opt: Options) -> None:
    if opt.method not in METHODS:
        raise ModelError(f"unknown method {opt.method!r}; expected one of {', '.join(METHODS)}")
    if opt.weighting not in WEIGHTINGS:
        raise ModelError(f"unknown weighting {opt.weighting!r}; expected whiten or none")
    if opt.noise not in noise_model.NOISE_MODES:
        raise ModelError(f"unknown noise {opt.noise!r}; expected one of "
                         f"{', '.join(noise_model.NOISE_MODES)}")
    if opt.noise_frame is not None and opt.noise_frame not in NOISE_FRAME_CHOICES:
        raise ModelError(f"unknown noise frame {opt.noise_frame!r}; expected one of "
                         f"{', '.join(NOISE_FRAME_CHOICES)}")


@single_blas_thread
def identify(model: Model, samples: Samples, options: Options | None = None,
             weights: Array | None = None, start: Model | None = None, *,
             noise: noise_model.Noise | None = None) -> Result:
    """Calibrate ``model`` from ``samples`` (joint names must be the model's).

    ``weights`` (m,) scale each sample's whitened residual squared (robust fits).
    ``start``: a free fit of the same samples to warm-start the constrained method
    from (it is computed here when not given).
    ``noise``: the noise to start the estimation from (``noise="auto"``) or to whiten
    with (``"fixed"``) instead of the stated one, e.g. an earlier fit's estimate.

    The constrained method starts from the free solution moved onto the relations
    (``warm_start``) in the metric of the free Jacobian. The free problem is nearly
    linear and its solution makes the cost's gradient vanish, so that move is the
    constrained Gauss–Newton step from it: one or two constrained iterations finish.
    With ``noise="auto"`` each refit starts from the previous solution. Targets of the
    model that no sample sees are carried through as check targets (``core.check_targets``).
    """
    opt = options or Options()
    _check_options(opt)
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    _check_targets(model, samples)
    if samples.position_only and np.unique(samples.target_index).size < len(model.targets):
        return _with_check_targets(model, samples, opt, weights, start, noise)
    if opt.check_scale:
        sanity.check_scale(model, samples)
    iterations = [0]
    last: list[_Point] = []  # where the latest fit ended

    def fit(nz: noise_model.Noise, warm: _Point | None) -> tuple[Result, Array, Array, _Point]:
        # the redundancy numbers take the fit's last Jacobian: at its final point or one
        # converged step before it, which changes them by nothing that matters
        result, point, jac = _fit(model, samples, opt, nz, weights, start,
                                  None if warm is None else warm.chain)
        iterations[0] += result.iterations
        last[:] = [point]
        return result, point.residual.reshape(len(samples), -1), jac, point

    if opt.weighting != "whiten":
        result = _fit(model, samples, opt, noise or stated_noise(model, samples), weights,
                      start, None)[0]
        return replace(result, sigma_position=float("nan"), sigma_orientation=float("nan"))
    frames, choice = _noise_frames(model, samples, opt, noise)
    nz = (replace(noise, frame=frames[0]) if noise is not None else
          stated_noise(model, samples, opt.sigma_position, opt.sigma_orientation, frames[0]))
    if opt.noise == "fixed":
        result, est = noise_model.fixed(fit, nz, samples, choice)
    else:
        result, est = noise_model.estimate(fit, nz, samples, choice)
    if len(frames) > 1:
        result, est = _other_frame(fit, samples, result, est, last[0])
    return replace(result, noise=est, sigma_position=est.noise.sigma_position,
                   sigma_orientation=est.noise.sigma_orientation, iterations=iterations[0])


def _other_frame(fit: noise_model.Fit[Result], samples: Samples, result: Result,
                 est: noise_model.Estimate, point: _Point) -> tuple[Result, noise_model.Estimate]:
    """The measurement-frame estimate, or the tool frame's where it explains the
    residuals better (a higher likelihood).

    The tool frame is fitted only when the residuals of the measurement-frame solution,
    with each frame's variance components at their maximum for them, do not already
    favour the measurement frame by more than twice the parameter count, the most a
    refit in the other frame's weighting could gain on −2 log L."""
    here, _ = noise_model.profile(est.noise, samples, point.error, est.noise.frame)
    there, start = noise_model.profile(est.noise, samples, point.error, "tool")
    if there - here > 2 * result.parameters:
        return result, replace(est, frame_choice=(
            f"likelihood: the residuals favour {est.noise.frame} over tool "
            f"(-2 log L lower by {there - here:.4g} at the same solution)"))
    if est.mode == "fixed":
        other, other_est = noise_model.fixed(fit, replace(est.noise, frame="tool"), samples,
                                             "")
    else:
        other, other_est = noise_model.estimate(fit, start, samples, "", warm=point)
    better = other_est.neg2_log_likelihood < est.neg2_log_likelihood
    win, lose = (other_est, est) if better else (est, other_est)
    sentence = (f"likelihood: {win.noise.frame} over {lose.noise.frame} (-2 log L "
                f"{win.neg2_log_likelihood:.6g} vs {lose.neg2_log_likelihood:.6g})")
    return (other, replace(other_est, frame_choice=sentence)) if better else (
        result, replace(est, frame_choice=sentence))


def _noise_frames(model: Model, samples: Samples, opt: Options,
                  noise: noise_model.Noise | None) -> tuple[tuple[str, ...], str]:
    """The noise frames to try, and why: given, the model's, or (auto) both."""
    if noise is not None and opt.noise_frame in (None, noise.frame):
        return (noise.frame,), "as the noise given"
    if opt.noise_frame in noise_model.NOISE_FRAMES:
        return (opt.noise_frame,), "given"
    stated = model.measurement.noise_frame if model.measurement is not None else None
    if opt.noise_frame is None and stated is not None:
        return (stated,), "the model's measurement.noise_frame"
    if samples.position_only:
        return ("measurement",), "target positions: the measurement frame"
    if samples.covariance is not None:
        return ("measurement",), "default for per-sample covariances"
    if opt.noise_frame == "auto" or opt.noise == "auto":
        return noise_model.NOISE_FRAMES, "likelihood"
    return ("measurement",), "default"


def _with_check_targets(model: Model, samples: Samples, opt: Options, weights: Array | None,
                        start: Model | None, noise: noise_model.Noise | None) -> Result:
    """Fit the measured targets only, then carry the others (``core.check_targets``)."""
    sub, measured, seen = check_targets.measured_only(model, samples)
    sub_start = None if start is None else check_targets.measured_only(start, samples)[0]
    sub_noise = None if noise is None else replace(
        noise, position=np.atleast_2d(noise.position)[seen]
        if np.atleast_2d(noise.position).shape[0] == len(model.targets) else noise.position)
    result = identify(sub, measured, opt, weights, sub_start, noise=sub_noise)
    carried = tuple(t.name for i, t in enumerate(model.targets) if i not in set(seen.tolist()))
    est = result.noise
    if est is not None:  # a check target's σ: the measured targets' (RMS), never estimated
        pos = np.full((len(model.targets), 3), est.noise.sigma_position)
        pos[seen] = np.atleast_2d(est.noise.position)
        est = replace(est, noise=replace(est.noise, position=pos))
    return replace(result, model=check_targets.carry(model, result.model, seen),
                   check_targets=carried, noise=est)


def _fit(model: Model, samples: Samples, opt: Options, noise: noise_model.Noise,
         weights: Array | None, start: Model | None,
         warm: Chain | None) -> tuple[Result, _Point, Array]:
    """One identification with a given noise; ``warm``: a solution to start from (a
    refit with other noise), else the nominal model (constrained: its free solution)."""
    unprojected = chain = Chain.from_model(model)
    # the free method uses no relations
    rel = Relations.from_model(model) if opt.method != "free" else Relations.NONE
    if opt.method != "free":
        check_nominal(model, chain, rel)
        chain = project(chain, rel)  # the very chain when it satisfies them already
    nominal = chain  # the residuals "before" are the nominal model's (on the relations)
    masks = ratio_pitch_masks(model)
    iterations = 0
    problem = _Problem(samples, opt.weighting, noise, opt.method, rel, masks, weights)
    first = None  # the first point evaluated
    if opt.method == "constrained" and not rel.empty:
        problem.relation_rank = bases.relation_count(nominal, rel)
    if warm is not None:
        chain = warm
    elif opt.method == "constrained" and opt.warm_start and not rel.empty:
        chain, iterations, first = problem.warm_start(unprojected, opt, samples, model, start)
    run = _levenberg_marquardt(problem, chain, opt, samples, model)
    first = first or run.start
    # the residuals before: of the first point when the fit started from the nominal model
    before = (problem.stats(first) if first is not None and first.chain is nominal
              else residual_stats(nominal, samples))
    chain, basis, sv = run.point.chain, run.basis, run.singular_values
    assert run.state is not None, "the Levenberg-Marquardt loop linearises at least once"
    point, jac = run.point, run.state.basis_jacobian()
    if opt.method == "projection":
        chain = project(chain, rel)
        point = problem.evaluate(chain)
        after = residual_stats(chain, samples)
    else:
        after = problem.stats(run.point)
    rank, threshold = numerical_rank(sv)
    return Result(
        model=model.with_chain(chain), method=opt.method, weighting=opt.weighting,
        samples_used=len(samples), parameters=basis.size,
        rank=rank, iterations=iterations + run.iterations,
        converged=run.converged, reason=run.reason, before=before,
        after=after,
        singular_values=sv,
        constraint_violation=violation(chain, rel) if opt.method != "free" else 0.0,
        basis_composed=basis.composed, cost_history=run.history,
        sigma_position=noise.sigma_position, sigma_orientation=noise.sigma_orientation,
        rank_threshold=threshold, position_only=samples.position_only), point, jac
