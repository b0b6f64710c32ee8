"""The whitened least-squares problem of identification: eq. (5)'s spatial error per
sample (or a target position's error), whitened with the measurement noise
(``core.measurement.noise``), and its Jacobian in an error basis (eqs. 3, 8, 36;
``core.fit.jacobian``).

A :class:`Problem` holds one sample set for one method; :class:`Point` is its residual
at one chain and :class:`Linearisation` the Jacobian there. The solver
(``core.fit.solver``) steps through them; ``core.fit.fit`` runs one fit.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.fit import bases, jacobian
from poe_calibration.core.fit.prior import Prior
from poe_calibration.core.fit.retraction import retract
from poe_calibration.core.fit.spec import REDUCED_METHODS
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.residuals import ResidualStats
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import Relations, intersection_points, project
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, pitch_joints
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
Sigma = float | tuple[float, ...] | None



def ratio_pitch_masks(model: Model) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which ratios and pitches are identified."""
    names, screws = model.joint_names, pitch_joints(model)
    ratios = np.array([n in model.calibrate_ratios for n in names])
    pitches = np.array([n in screws for n in names])
    return ratios, pitches


@dataclass(frozen=True)
class Point:
    """The whitened residual of the problem at one chain."""

    chain: Chain
    residual: Array  # (dm,), d = 6 rows a pose, 3 a target position
    error: Array  # the same unwhitened (m, d): spatial errors or position errors
    poses: Array  # the model's tool poses (m, 4, 4)
    positions: Array | None  # the model's target positions (m, 3), position-only data
    prior: Array | None = None  # the prior's whitened rows (``core.fit.prior``), MAP fits

    @cached_property
    def cost(self) -> float:
        data = float(self.residual @ self.residual)
        return data if self.prior is None else data + float(self.prior @ self.prior)


@dataclass(frozen=True)
class Linearisation:
    """The whitened problem linearised at one point."""

    point: Point
    basis: bases.ErrorBasis  # the basis the method steps in
    jacobian: Array  # (dm, p) in ``basis``; constrained: (dm, p_free) in the free basis
    # constrained method: the relations linearised in the free basis; the step is taken
    # in the coordinates of its tangent space, ``basis`` = B_f N
    tangent: bases.Tangent | None = None
    prior: Array | None = None  # (k, p + c) the prior's rows in the Jacobian's columns

    @property
    def extra(self) -> int:
        """Columns after the basis's: the compliance coefficients (``core.model.compliance``)."""
        return self.jacobian.shape[1] - (self.basis.size if self.tangent is None
                                         else self.tangent.null.shape[0])

    @property
    def size(self) -> int:
        """Parameters stepped in: the basis's and the compliance coefficients."""
        return self.basis.size + self.extra

    @property
    def geometric_gram(self) -> Array:
        """JᵀJ of the basis columns alone: the retraction's metric."""
        p = self.jacobian.shape[1] - self.extra
        return self.gram[0][:p, :p]

    def _null(self) -> Array:
        """N extended by the identity on the compliance columns (they have no relations)."""
        assert self.tangent is not None
        null, c = self.tangent.null, self.extra
        if not c:
            return null
        out = np.zeros((null.shape[0] + c, null.shape[1] + c))
        out[:null.shape[0], :null.shape[1]] = null
        out[null.shape[0]:, null.shape[1]:] = np.eye(c)
        return out

    @cached_property
    def gram(self) -> tuple[Array, Array]:
        """JᵀJ and Jᵀr of ``jacobian`` (and of the prior's rows, MAP); (A B_f)ᵀ(A B_f)
        is the retraction's metric."""
        jtj, jtr = self.jacobian.T @ self.jacobian, self.jacobian.T @ self.residual
        if self.prior is not None and self.point.prior is not None:
            jtj = jtj + self.prior.T @ self.prior
            jtr = jtr + self.prior.T @ self.point.prior
        return jtj, jtr

    def normal_equations(self) -> tuple[Array, Array]:
        """JᵀJ and Jᵀr in the coordinates of ``basis``: NᵀJᵀJN and NᵀJᵀr for the
        constrained method, whose Jacobian in B_f N is never formed."""
        jtj, jtr = self.gram
        if self.tangent is None:
            return jtj, jtr
        null = self._null()
        return null.T @ jtj @ null, null.T @ jtr

    def basis_jacobian(self) -> Array:
        """The whitened Jacobian (dm, p) in the coordinates of ``basis``: ``jacobian``,
        times N for the constrained method (the redundancy numbers of the noise
        estimation need it; the fit itself uses only ``normal_equations``)."""
        return self.jacobian if self.tangent is None else self.jacobian @ self._null()

    @property
    def chain(self) -> Chain:
        return self.point.chain

    @property
    def residual(self) -> Array:
        return self.point.residual

    @property
    def cost(self) -> float:
        return self.point.cost


class Problem:
    """The whitened least-squares problem for one sample set and method: 6 rows a
    sample for full poses (eq. 5), 3 for a target position."""

    def __init__(self, samples: Samples, weighting: str, noise: noise_model.Noise,
                 method: str, rel: Relations, masks: tuple[NDArray[np.bool_], ...],
                 weights: Array | None = None, prior: Prior | None = None):
        self.theta = samples.theta
        self.prior = prior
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
        self._deflected: tuple[Array, Array] | None = None  # (β, coefficients) with them
        self._weights: tuple[Array, Array, Array, jacobian.JointWeights] | None = None

    def for_method(self, method: str) -> Problem:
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
            plain = replace(chain, compliance=None) if chain.compliance is not None else chain
            kept = self._coefficients = (chain.ratios, chain.pitch,
                                         plain.coefficients(self.theta))
            self._deflected = None
        if chain.compliance is None or not chain.compliance.size:
            return kept[2]
        beta, deflected = chain.compliance.coefficients, self._deflected
        if deflected is None or not _same(deflected[0], beta):
            deflected = self._deflected = (beta, chain.coefficients(self.theta, kept[2]))
        return deflected[1]

    def compliance_weights(self, chain: Chain) -> jacobian.JointWeights | None:
        """``jacobian.compliance_weights`` of the samples, kept while the chain's ratios
        and pitches and its term's regressors (all they depend on) stay the same."""
        comp = chain.compliance
        if comp is None or not comp.size:
            return None
        kept = self._weights
        if kept is None or not (_same(kept[0], chain.ratios) and _same(kept[1], chain.pitch)
                                and kept[2] is comp.regressors(self.theta)):
            weights = jacobian.compliance_weights(chain, self.theta)
            assert weights is not None
            kept = self._weights = (chain.ratios, chain.pitch, comp.regressors(self.theta),
                                    weights)
        return kept[3]

    def free_basis(self, chain: Chain) -> bases.ErrorBasis:
        """The free basis, kept from an earlier chain while it still complements the
        kernel (``bases.still_complementary``); for the reduced methods (frames,
        offsets) their basis, which is the same at every chain of the fit."""
        if self.method in REDUCED_METHODS:
            if self._free is None:
                self._free = bases.reduced_basis(chain, self.method,
                                                 points=self.markers is not None)
                self._free_terms = jacobian.BasisTerms.of(self._free.matrix,
                                                          jacobian.Layout.of(chain))
            return self._free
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

    def onto_relations(self, chain: Chain, near: Linearisation | None = None) -> Chain:
        """``chain`` (a free solution) moved onto the relations by the retraction, in
        the metric of ``near``, a free linearisation at or near it (made here if None)."""
        if near is None:
            point = self.evaluate(chain)
            free = self.free_basis(chain)
            near = Linearisation(point, free, self.jacobian_in(point, free))
        points = intersection_points(chain, self.rel)
        tangent = bases.Tangent.at(chain, self.rel, near.basis.matrix, points,
                                   self.relation_rank)
        out, points = retract(chain, self.rel, tangent, near.geometric_gram, points)
        self._centres = (out, points)
        return out

    def keep_free_basis(self, other: Problem) -> None:
        """Take ``other``'s free basis (a free fit of the same samples), kept while it
        complements the kernel."""
        self._free, self._free_terms = other._free, other._free_terms

    def constrain(self, chain: Chain, state: Linearisation) -> Chain:
        """After a step: restore the relations (constrained), or project onto them
        (the paper's projection method); the free method leaves the chain as it is."""
        if self.method == "constrained" and state.tangent is not None:
            out, points = retract(chain, self.rel, state.tangent, state.geometric_gram,
                                  self.centres(state.chain))
            self._centres = (out, points)
            return out
        if self.method == "projection":  # loosely while iterating; exactly at the end
            return project(chain, self.rel, tol=1e-10)
        return chain

    def evaluate(self, chain: Chain) -> Point:
        """The whitened residual at ``chain``: spatial errors (eq. 5) or errors of the
        target positions."""
        g = chain.forward(self.theta, self.coefficients(chain))
        if self.markers is None:
            x, err = None, jacobian.spatial_error(self.poses, g, self.inverse)
        else:
            x = np.einsum("mij,mj->mi", g[:, :3, :3], chain.targets[self.markers]) + g[:, :3, 3]
            err = self.poses[:, :3, 3] - x
        y = err if self.white is None else np.einsum("mij,mj->mi", self.white, err)
        prior = None if self.prior is None else self.prior.residual(chain)
        return Point(chain, y.reshape(-1), err, g, x, prior)

    def stats(self, point: Point) -> ResidualStats:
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

    def linearise(self, point: Point) -> Linearisation:
        """The Jacobian at ``point`` in the free basis, kept while it complements the
        kernel; for the constrained method also the relations linearised in it, whose
        tangent space the step is taken in (no basis is composed per iteration)."""
        chain = point.chain
        free = self.free_basis(chain)
        jac = self.jacobian_in(point, free)
        prior = None if self.prior is None else self.prior.jacobian(
            chain, free.matrix, jac.shape[1] - free.size)
        if self.method != "constrained" or self.rel.empty:
            return Linearisation(point, free, jac, prior=prior)
        tangent = bases.Tangent.at(chain, self.rel, free.matrix, self.centres(chain),
                                   self.relation_rank)
        if self.relation_rank is None:
            self.relation_rank = tangent.rank
        return Linearisation(point, tangent.basis(), jac, tangent, prior)

    def jacobian_in(self, point: Point, basis: bases.ErrorBasis) -> Array:
        """The whitened Jacobian (dm, p + c) at ``point`` in ``basis``, then the c
        compliance coefficients of the chain's term (none for a geometric chain)."""
        chain = point.chain
        cols = basis.matrix
        terms: jacobian.BasisTerms | Array = cols
        if basis is self._free and self._free_terms is not None:  # prepared with it
            terms = self._free_terms
        weights = self.compliance_weights(chain)
        if self.markers is None:  # whitened in the product itself
            rows = jacobian.jacobian_times(chain, self.theta, terms, self.coefficients(chain),
                                           left=self.white, joint_weights=weights)
        else:
            rows = jacobian.jacobian_times(chain, self.theta, terms, self.coefficients(chain),
                                           joint_weights=weights)
            if weights is not None:  # the compliance columns move no target
                cols = np.hstack([cols, np.zeros((cols.shape[0], weights[1].shape[2]))])
            rows = self._apply(jacobian.point_jacobian(rows, point.poses, chain,
                                                       self.markers, cols)[0])
        return rows.reshape(-1, rows.shape[2])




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


def problem_for(model: Model, samples: Samples, method: str, weighting: str,
             sigma_position: Sigma = None, sigma_orientation: Sigma = None,
             noise: noise_model.Noise | None = None) -> Problem:
    noise = noise or stated_noise(model, samples, sigma_position, sigma_orientation)
    return Problem(samples, weighting, noise, method, Relations.from_model(model),
                    ratio_pitch_masks(model))


@single_blas_thread
def linearised(model: Model, samples: Samples, method: str = "free",
               weighting: str = "whiten", noise: noise_model.Noise | None = None,
               ) -> tuple[Array, bases.ErrorBasis]:
    """The whitened Jacobian (dm, p) of ``samples`` at the model, in a method's basis
    (whitened with ``noise``, default the model's stated noise)."""
    problem = problem_for(model, samples, method, weighting, noise=noise)
    point = problem.evaluate(Chain.from_model(model))
    basis = problem.basis(point.chain)
    return problem.jacobian_in(point, basis), basis


def sample_residuals(model: Model, samples: Samples, weighting: str = "whiten",
                     sigma_position: Sigma = None, sigma_orientation: Sigma = None,
                     noise: noise_model.Noise | None = None) -> Array:
    """Whitened residual norm of every sample (m,): about √6 (√3 for a target
    position) for pure noise. ``noise`` (e.g. a fit's ``result.noise.noise``) takes
    precedence over the sigmas."""
    problem = problem_for(model, samples, "free", weighting, sigma_position, sigma_orientation,
                       noise)
    return problem.norms(Chain.from_model(model))


def take_step(chain: Chain, basis: Array, x: Array) -> Chain:
    """The chain moved by step ``x``: the basis coordinates first, then the compliance
    coefficients (any entries after the basis's columns)."""
    lay = jacobian.Layout.of(chain)
    p = basis.shape[1]
    return chain.updated(*lay.split(basis @ x[:p]), d_compliance=x[p:])
