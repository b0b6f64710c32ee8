"""Pose planning: choose calibration poses by an observability criterion.

The paper takes its calibration poses at random over the workspace and names the
optimisation of the sample strategy as future work (section V). Here the poses are
chosen from candidates (random joint vectors within the limits, or any set the user
gives) to make the whitened calibration Jacobian J = W A B (eqs. 3/8/36 in the free or
constrained error basis B, whitened by the measurement noise as in ``identify``) as
informative as possible:

- D-optimality: maximise log det(JᵀJ) = log det Σₖ Jₖᵀ Jₖ, i.e. minimise the volume of
  the parameter confidence ellipsoid (``uncertainty.covariance`` is (JᵀJ)⁻¹).
- O1 (Borm & Menq; Sun & Hollerbach): (σ₁ ⋯ σ_p)^(1/p) / √m over the singular values
  of J. Since σ₁ ⋯ σ_p = det(JᵀJ)^(1/2), O1 = exp(log det(JᵀJ) / 2p) / √m: for a fixed
  number of poses it ranks pose sets exactly as D-optimality does, so both criteria
  select the same poses; they differ only in the value reported.

Selection is greedy with exchange passes (Fedorov). Adding a pose with 6 × p block Jₖ
to the information matrix M changes log det M by log det(I₆ + Jₖ M⁻¹ Jₖᵀ) (the matrix
determinant lemma), evaluated for all candidates at once; M⁻¹ follows by the Woodbury
identity (a rank-6 update), so no step solves a p × p system per candidate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import (
    ConfigError,
    InsufficientDataError,
    ModelError,
    SampleError,
)
from poe_calibration.core.fit.problem import linearised
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta

Array = NDArray[np.float64]
Criterion = Literal["D", "O1"]
CRITERIA: tuple[str, ...] = ("D", "O1")
_RIDGE = 1e-6  # regulariser of the empty design, relative to the scaled information


def candidates_within_limits(model: Model, count: int,
                             rng: np.random.Generator | int | None = None) -> Array:
    """``count`` random joint vectors (count, n), uniform within the joint limits
    (±π where a joint has none), the candidates of :func:`select_poses`."""
    if count < 1:
        raise ConfigError(f"the candidate count must be at least 1, got {count}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return random_theta(model, count, gen)


def _check_theta(model: Model, theta: Array, what: str) -> Array:
    arr = np.asarray(theta, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != model.n:
        raise SampleError(f"{what} must be (count, {model.n}) joint vectors, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SampleError(f"{what} contain non-finite joint values")
    return arr


def pose_jacobians(model: Model, theta: Array, method: str = "free") -> Array:
    """Whitened Jacobian blocks (c, 6, p) of joint vectors ``theta`` (c, n) at ``model``
    in the method's error basis; whitened with the model's measurement noise at the
    positions the model predicts (the poses are not measured yet)."""
    theta = _check_theta(model, theta, "joint vectors")
    g = Chain.from_model(model).forward(theta)
    jac, _ = linearised(model, Samples(model.joint_names, theta, g), method, "whiten")
    return jac.reshape(len(theta), 6, -1)  # the basis, then any compliance coefficients


def with_candidate_compliance(model: Model, theta: Array) -> Model:
    """``model`` with the compliance term a fit of samples at ``theta`` would try
    (``core.model.compliance``, unit masses from the geometry unless the model has its own),
    so that a plan also determines its coefficients; the model itself where no joint
    carries a varying gravity torque."""
    from poe_calibration.core.model.compliance import candidate

    try:
        return candidate(model, theta)
    except ConfigError:
        return model


def _logdet(info: Array) -> float:
    sign, value = np.linalg.slogdet(info)
    return float(value) if sign > 0 else float("-inf")


def criterion_value(jac: Array, criterion: Criterion = "D") -> float:
    """log det(JᵀJ) ("D") or the O1 index ("O1") of stacked blocks ``jac`` (m, 6, p)
    (-inf / 0 when JᵀJ is singular)."""
    if criterion not in CRITERIA:
        raise ConfigError(f"unknown criterion {criterion!r}; expected D or O1")
    flat = jac.reshape(-1, jac.shape[-1])
    if criterion == "D":
        return _logdet(flat.T @ flat)
    sv = np.linalg.svd(flat, compute_uv=False)
    if sv[-1] <= 1e-12 * sv[0]:
        return 0.0
    return float(np.exp(np.mean(np.log(sv))) / np.sqrt(jac.shape[0]))


def candidate_gains(jac: Array, minv: Array) -> Array:
    """The D-criterion gain of adding each candidate pose to a set with information
    matrix M: log det(M + JₖᵀJₖ) - log det M = log det(I₆ + Jₖ M⁻¹ Jₖᵀ) (matrix
    determinant lemma), for candidate Jacobian blocks ``jac`` (c, 6, p) and ``minv`` =
    M⁻¹ (p, p); vectorised over the candidates (c,), -inf where not positive."""
    c, _, p = jac.shape
    jm = (jac.reshape(c * 6, p) @ minv).reshape(c, 6, p)
    s = np.einsum("kip,kjp->kij", jm, jac) + np.eye(6)
    sign, value = np.linalg.slogdet(s)
    return np.where(sign > 0, value, -np.inf)


def _update(minv: Array, block: Array, sign: float) -> Array:
    """(M ± JᵀJ)⁻¹ from M⁻¹ by the Woodbury identity (rank-6 update or downdate)."""
    k = minv @ block.T  # (p, 6)
    s = np.eye(6) + sign * (block @ k)
    out = minv - sign * k @ np.linalg.solve(s, k.T)
    return 0.5 * (out + out.T)


@dataclass(frozen=True)
class Plan:
    """Selected poses and their criterion."""

    indices: NDArray[np.int_]  # into the candidates, in selection order
    theta: Array  # (count, n)
    log_det: float  # log det(JᵀJ) of the selection
    o1: float  # O1 index of the selection
    criterion: str
    method: str
    exchanges: int  # swaps made by the exchange passes


def plan_poses(model: Model, candidates: Array, count: int, criterion: Criterion = "D",
               method: str = "free", seed: int | None = None,
               exchange_passes: int = 2) -> Plan:
    """Greedy D-optimal (or O1) choice of ``count`` distinct candidates, then up to
    ``exchange_passes`` passes of Fedorov exchange (each selected pose swapped for the
    candidate that raises log det the most, while any does).

    ``seed`` only breaks ties between equally good candidates. The empty design is
    regularised by a ridge of 1e-6 of the mean information per (column-scaled)
    parameter, so the first p/6 poses already span the parameters evenly; the
    criterion reported is that of the unregularised JᵀJ.
    """
    if criterion not in CRITERIA:
        raise ConfigError(f"unknown criterion {criterion!r}; expected D or O1")
    jac_all = pose_jacobians(model, candidates, method)
    c, _, p = jac_all.shape
    if not 1 <= count <= c:
        raise ConfigError(f"cannot choose {count} poses from {c} candidates")
    if 6 * count < p:
        need = -(-p // 6)
        raise InsufficientDataError(
            f"{count} poses give {6 * count} equations for {p} parameters: plan at least "
            f"{need}", needed=need, have=count)
    # column scaling (log det changes by a constant): the ridge treats parameters alike
    scale = np.sqrt(np.mean(np.sum(jac_all**2, axis=1), axis=0))
    scale[scale == 0] = 1.0
    jac = jac_all / scale
    rng = np.random.default_rng(seed)
    jitter = 1e-12 * rng.random((c,))  # tie-breaking only
    minv = np.eye(p) / _RIDGE
    chosen = np.zeros(c, dtype=bool)
    order: list[int] = []
    for _ in range(count):
        gains = np.where(chosen, -np.inf, candidate_gains(jac, minv) + jitter)
        best = int(np.argmax(gains))
        order.append(best)
        chosen[best] = True
        minv = _update(minv, jac[best], +1.0)
    swaps = 0
    for _ in range(exchange_passes):
        changed = False
        for slot in range(count):
            out = order[slot]
            reduced = _update(minv, jac[out], -1.0)
            gains = candidate_gains(jac, reduced) + jitter
            gains[chosen] = -np.inf
            best = int(np.argmax(gains))
            keep_gain = float(candidate_gains(jac[out:out + 1], reduced)[0]) + jitter[out]
            if gains[best] > keep_gain + 1e-9:
                chosen[out], chosen[best] = False, True
                order[slot] = best
                minv = _update(reduced, jac[best], +1.0)
                swaps += 1
                changed = True
        if not changed:
            break
    idx = np.array(order, dtype=int)
    sel = jac_all[idx]
    return Plan(indices=idx, theta=np.asarray(candidates, dtype=float)[idx],
                log_det=criterion_value(sel, "D"), o1=criterion_value(sel, "O1"),
                criterion=criterion, method=method, exchanges=swaps)


def select_poses(model: Model, candidates: Array, count: int, criterion: Criterion = "D",
                 method: str = "free", seed: int | None = None) -> NDArray[np.int_]:
    """Indices (count,) into ``candidates`` (c, n) of the planned poses; see
    :func:`plan_poses`."""
    return plan_poses(model, candidates, count, criterion, method, seed).indices


class NextBestPose:
    """The next best pose, kept up to date as samples arrive (what the node's status uses).

    The candidates' whitened Jacobian blocks are computed once; the samples' information
    M = JᵀJ is a sum over samples, so :meth:`add` only linearises the new ones and
    :meth:`best` costs one vectorised gain evaluation over the candidates (about a
    millisecond for 500 candidates of a 6-joint robot). :func:`next_best_pose` is this
    class used once.

    Args:
        model: the model the Jacobians are taken at (the samples' model).
        candidates: (c, n) joint vectors (model units).
        method: error basis (free, constrained, projection).
    """

    def __init__(self, model: Model, candidates: Array, method: str = "free") -> None:
        self.model = model
        self.method = method
        self.candidates = _check_theta(model, candidates, "candidates")
        cand = pose_jacobians(model, self.candidates, method)
        scale = np.sqrt(np.mean(np.sum(cand**2, axis=1), axis=0))
        scale[scale == 0] = 1.0
        self._scale = scale
        self._cand = cand / scale
        self.parameters = int(cand.shape[2])
        self._info = np.zeros((self.parameters, self.parameters))
        self.samples = 0

    def add(self, samples: Samples) -> None:
        """Add the information of full-pose ``samples`` (the model's joints)."""
        if samples.joint_names != self.model.joint_names:
            raise ModelError(f"samples have joints {samples.joint_names}, the model "
                             f"{self.model.joint_names}")
        if samples.position_only:
            raise SampleError("next best pose: position-only samples are not supported "
                              "(the candidates are full poses)")
        if not len(samples):
            return
        jac, _ = linearised(self.model, samples, self.method, "whiten")
        self._info += jac.T @ jac
        self.samples += len(samples)

    def reset(self) -> None:
        """Forget the samples added (a new sample set)."""
        self._info[:] = 0.0
        self.samples = 0

    def gains(self) -> Array:
        """log det(M + JₖᵀJₖ) − log det M of every candidate (c,); see
        :func:`next_best_pose` for the regularisation while M is singular."""
        p = self.parameters
        info_s = self._info / np.outer(self._scale, self._scale)
        tol = 1e-9 * max(1.0, float(np.abs(info_s).max()))
        ridge = _RIDGE if np.linalg.matrix_rank(info_s, tol=tol) < p else 0.0
        minv = np.linalg.inv(info_s + ridge * np.eye(p))
        return candidate_gains(self._cand, 0.5 * (minv + minv.T))

    def best(self) -> tuple[int, float]:
        """(index into the candidates, gain) of the most informative candidate."""
        gains = self.gains()
        best = int(np.argmax(gains))
        return best, float(gains[best])


def next_best_pose(model: Model, samples: Samples, candidates: Array,
                   method: str = "free") -> tuple[int, float]:
    """The candidate that adds the most information to ``samples``: (index, gain).

    gain = log det(I₆ + Jₖ M⁻¹ Jₖᵀ) = log det(M + JₖᵀJₖ) − log det M, with M = JᵀJ of the
    samples at ``model`` (the current estimate, whitened with its measurement noise):
    how much the pose would shrink the parameter confidence volume (a factor e^(gain/2)).
    While the samples do not yet determine every parameter, M is regularised as in
    :func:`plan_poses` and the gain is dominated by the undetermined directions.
    """
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    planner = NextBestPose(model, candidates, method)
    planner.add(samples)
    return planner.best()
