"""Identifiability (section II): ranks of A_all, A and A_r, the kernel, a report.

- A_all = [l₁…lₙ, Q₁…Qₙ, Q_Γ] (eq. 3): every joint offset lᵢ is a combination of the
  Adjoint-error columns, lᵢ = (Qᵢ + … + Qₙ + Q_Γ) ξᵢ (eq. 7), so offsets add no rank.
- A = [Q₁…Qₙ, Q_Γ] (eq. 8): its kernel holds 𝒩ᵢ = ker(I − Adᵢ) per joint (eqs. 14–15),
  2 for a revolute joint and 4 for a prismatic one, leaving 4r + 2t + 6.
- A_r = [u₁…uₙ, Q…, Q_Γ] (eq. 36): each reduction ratio adds one (eq. 38), as does the
  pitch of a decomposed screw joint (eqs. 44–46).
- The 2n-sample strategy of eq. (16) attains the maximum rank.

Ranks are numerical: the columns are scaled to unit norm (units do not matter), a column
whose norm is below the tolerance times the largest is numerically zero (scaling it up
would turn its round-off into a spurious direction, e.g. a joint axis a rounded π/2 tilts
by 1e-11), and the singular values above the tolerance times the largest count. A rank
above 4r + 2t + 6 (+ ratios and pitches) is not information the data hold but a
numerical artefact (near-dependent columns): it is reported with the gap in the singular
values, never as a deficiency.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.fit import jacobian
from poe_calibration.core.fit.problem import linearised
from poe_calibration.core.fit.solver import RANK_TOLERANCE as FIT_RANK_TOLERANCE
from poe_calibration.core.fit.solver import numerical_rank as rank_of_singular_values
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import (
    Model,
    counts,
    identifiable_dimension,
    pitch_joints,
    random_theta,
)

Array = NDArray[np.float64]
RANK_TOLERANCE = 1e-9  # relative to the largest singular value, columns normalised


def numerical_rank(a: Array, tol: float = RANK_TOLERANCE) -> tuple[int, Array]:
    """Rank and singular values of ``a`` (rows × columns) with unit-norm columns; columns
    with a norm below ``tol`` times the largest are numerically zero and left out."""
    norms = np.linalg.norm(a, axis=0)
    keep = norms > tol * norms.max(initial=0.0)
    a = a[:, keep] / norms[keep]
    sv = np.linalg.svd(a, compute_uv=False) if a.size else np.zeros(0)
    return rank_of_singular_values(sv, tol)[0], sv


def paper_strategy(model: Model, rng: np.random.Generator) -> Array:
    """The 2n samples of eq. (16): joint i alone at two distinct non-zero values."""
    n = model.n
    theta = np.zeros((2 * n, n))
    for i, joint in enumerate(model.joints):
        lo, hi = joint.limits if joint.limits else (-np.pi, np.pi)
        u = np.array([rng.uniform(0.1, 0.45), rng.uniform(0.55, 0.9)])
        theta[2 * i:2 * i + 2, i] = lo + (hi - lo) * u
    return theta


def sample_joints(model: Model, samples: int, strategy: str, seed: int) -> Array:
    """Joint vectors for an identifiability study: ``random`` or ``paper`` (eq. 16)."""
    rng = np.random.default_rng(seed)
    return paper_strategy(model, rng) if strategy == "paper" else random_theta(model, samples,
                                                                              rng)


@dataclass(frozen=True)
class Report:
    """What the identifiability study found (``to_dict`` for JSON)."""

    model: str
    samples: int
    revolute: int
    prismatic: int
    ratios: int
    pitches: int
    parameters: int  # full error parameters: 6n + 6 Adjoint errors, ratios, pitches
    expected_rank: int  # 4r + 2t + 6 + ratios + pitches
    rank: int  # of A_r (A when no ratio or pitch is calibrated)
    rank_all: int  # of A_all, with joint offsets
    rank_adjoint: int  # of A
    kernel_dimension: int  # of A: 2r + 4t when sampled properly
    offset_dependence: float  # max relative |lᵢ − (Qᵢ+…+Q_Γ)ξᵢ| (eq. 7)
    free_basis_rank: int
    free_basis_size: int
    constrained_rank: int | None
    constrained_size: int | None
    singular_values: list[float]
    tolerance: float = RANK_TOLERANCE  # singular values above it × the largest count
    rank_singular_values: list[float] = field(default_factory=list)  # of A_r, unit columns
    compliance_terms: list[str] = field(default_factory=list)  # candidates (core.model.compliance)
    compliance_rank: int = 0  # how many of them the samples identify beside the geometry

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def _verdict(self) -> str:
        """Full, deficient, or above the maximum (an artefact, with the gap)."""
        if self.rank == self.expected_rank:
            return "full"
        if self.rank < self.expected_rank:
            return "DEFICIENT: add samples or spread them over every joint"
        sv, e = np.array(self.rank_singular_values), self.expected_rank
        gap = ""
        if sv.size > e:
            gap = (f"; singular values s{e} = {sv[e - 1] / sv[0]:.3g}, s{e + 1} = "
                   f"{sv[e] / sv[0]:.3g} of the largest (gap {sv[e - 1] / max(sv[e], 1e-300):.3g}x)"
                   + (f", s{self.rank} = {sv[self.rank - 1] / sv[0]:.3g}" if self.rank > e + 1
                      else ""))
        return (f"ABOVE the maximum {e} (4r + 2t + 6 and ratios/pitches): a numerical "
                f"artefact of near-dependent columns, not information in the data{gap}; "
                f"the free basis identification uses has rank {self.free_basis_rank} of "
                f"{self.free_basis_size}")

    def text(self) -> str:
        """A human-readable account, stating what is not identifiable and why."""
        r, t = self.revolute, self.prismatic
        geo = 4 * r + 2 * t + 6
        lines = [
            f"Identifiability of {self.model} from {self.samples} samples",
            f"  joints: {r} revolute (incl. helical), {t} prismatic; "
            f"{self.ratios} reduction ratios and {self.pitches} pitches calibrated",
            f"  identifiable dimension 4r + 2t + 6 = {geo} geometric"
            + (f" + {self.ratios + self.pitches} ratio/pitch = {self.expected_rank}"
               if self.ratios + self.pitches else ""),
            f"  rank of the Jacobian: {self.rank} of {self.parameters} error parameters "
            f"(unit columns; singular values above {self.tolerance:g} x the largest count): "
            + self._verdict(),
            f"  kernel of A (eq. 8): dimension {self.kernel_dimension}, expected 2r + 4t = "
            f"{2 * r + 4 * t}: per joint ker(I - Ad), rotation about and translation along "
            "a revolute axis (2), any translation and rotation about a prismatic axis (4)"
            + (" (smaller here only by the numerical artefact above)"
               if self.rank > self.expected_rank else ""),
            f"  joint offsets are not identifiable beside Adjoint errors: "
            f"lᵢ = (Qᵢ + … + Qₙ + Q_Γ)ξᵢ (eq. 7) holds to {self.offset_dependence:.1e}; "
            f"rank with offsets {self.rank_all} = rank without {self.rank_adjoint}",
            f"  free basis: rank {self.free_basis_rank} of {self.free_basis_size}",
        ]
        if self.constrained_size is not None:
            lines.append(f"  constrained basis: rank {self.constrained_rank} of "
                         f"{self.constrained_size} (the declared relations remove "
                         f"{self.free_basis_size - self.constrained_size})")
        if self.compliance_terms:
            lines.append(f"  joint compliance under gravity: {self.compliance_rank} of "
                         f"{len(self.compliance_terms)} coefficients identifiable beside the "
                         f"geometry ({', '.join(self.compliance_terms)}); "
                         f"{self.free_basis_rank + self.compliance_rank} parameters in all")
        else:
            lines.append("  joint compliance under gravity: no joint carries a varying "
                         "gravity torque (every loaded axis parallel to gravity)")
        sv = np.array(self.singular_values)
        lines.append(f"  singular values (unit columns, free basis): largest {sv[0]:.3g}, "
                     f"smallest {sv[-1]:.3g}, condition {sv[0] / max(sv[-1], 1e-300):.3g}")
        return "\n".join(lines)


@single_blas_thread
def study(model: Model, theta: Array, *, points: bool = False,
          tol: float = RANK_TOLERANCE) -> Report:
    """Ranks and kernel of the calibration Jacobian at the model for joints ``theta``;
    with ``points``, for position-only samples of the model's targets (one target a
    sample, in turn): the tool frame is absorbed and each target adds 3."""
    chain = Chain.from_model(model)
    lay = jacobian.Layout.of(chain)
    a_full, g = jacobian.calibration_jacobian(chain, theta)
    if points:
        markers = np.arange(theta.shape[0]) % max(len(model.targets), 1)
        return _point_study(model, chain, theta, a_full, g, markers, tol)
    a_full = a_full.reshape(-1, lay.size)
    adj = list(range(6 * model.n + 6))
    offsets = [lay.offset(k) for k in range(model.n)]
    ratio_cols = [lay.ratio(model.joint_names.index(n)) for n in sorted(model.calibrate_ratios)]
    pitch_cols = [lay.pitch(model.joint_names.index(n)) for n in pitch_joints(model)]
    rank_adj, _ = numerical_rank(a_full[:, adj], tol)
    rank_all, _ = numerical_rank(a_full[:, offsets + adj], tol)
    rank_r, sv_r = numerical_rank(a_full[:, ratio_cols + pitch_cols + adj], tol)
    # eq. (7): lᵢ = (Qᵢ + … + Qₙ + Q_Γ) ξᵢ
    dep = 0.0
    for i in range(model.n):
        tail = sum(a_full[:, lay.eta(k)] for k in range(i, model.n)) + a_full[:, lay.tool]
        li = a_full[:, lay.offset(i)]
        dep = max(dep, float(np.linalg.norm(li - tail @ chain.twists[i]) /
                             max(np.linalg.norm(li), 1e-300)))
    samples = Samples(model.joint_names, theta, g)
    j_free, b_free = linearised(model, samples, "free", "none")
    rank_free, sv = numerical_rank(j_free, tol)
    c_rank = c_size = None
    if model.constraints:
        j_c, b_c = linearised(model, samples, "constrained", "none")
        c_rank, c_size = numerical_rank(j_c, tol)[0], b_c.size
    comp_names, comp_rank = _compliance_rank(model, samples, rank_free, tol)
    r, t = counts(model)
    return Report(model=model.name, samples=len(theta), revolute=r, prismatic=t,
                  ratios=len(model.calibrate_ratios), pitches=len(pitch_joints(model)),
                  parameters=6 * model.n + 6 + len(ratio_cols) + len(pitch_cols),
                  expected_rank=identifiable_dimension(model), rank=rank_r, rank_all=rank_all,
                  rank_adjoint=rank_adj, kernel_dimension=6 * model.n + 6 - rank_adj,
                  offset_dependence=dep, free_basis_rank=rank_free,
                  free_basis_size=b_free.size, constrained_rank=c_rank,
                  constrained_size=c_size, singular_values=[float(x) for x in sv],
                  tolerance=tol, rank_singular_values=[float(x) for x in sv_r],
                  compliance_terms=comp_names, compliance_rank=comp_rank)


def _compliance_rank(model: Model, samples: Samples, rank_free: int,
                     tol: float) -> tuple[list[str], int]:
    """The candidate compliance coefficients (``core.model.compliance``) and how many of them
    raise the rank of the free Jacobian: those identifiable beside the geometry."""
    from poe_calibration.core.errors import ConfigError
    from poe_calibration.core.model.compliance import candidate

    try:
        comp_model = candidate(model, samples.theta)
    except ConfigError:
        return [], 0
    assert comp_model.compliance is not None
    j, _ = linearised(comp_model, samples, "free", "none")
    return (comp_model.compliance.labels(model.joint_names),
            numerical_rank(j, tol)[0] - rank_free)


def _point_study(model: Model, chain: Chain, theta: Array, a_full: Array, g: Array,
                 markers: NDArray[np.int_], tol: float = RANK_TOLERANCE) -> Report:
    """The study for target positions: [I, −x̂] rows, tool replaced by the targets."""
    if not model.targets:
        from poe_calibration.core.errors import ModelError
        raise ModelError("position-only identifiability needs the model's targets section")
    lay = jacobian.Layout.of(chain)
    rows, x = jacobian.point_jacobian(a_full, g, chain, markers)
    samples = Samples.of_points(model.joint_names, theta, x, markers)
    j_free, b_free = linearised(model, samples, "free", "none")
    rank_free, sv = numerical_rank(j_free, tol)
    cols = list(range(6 * model.n)) + list(range(9 * model.n + 6, lay.size))
    rank_adj, _ = numerical_rank(rows.reshape(-1, lay.size)[:, cols], tol)
    r, t = counts(model)
    expected = identifiable_dimension(model, points=True)
    c_rank = c_size = None
    if model.constraints:
        j_c, b_c = linearised(model, samples, "constrained", "none")
        c_rank, c_size = numerical_rank(j_c, tol)[0], b_c.size
    return Report(model=model.name, samples=len(theta), revolute=r, prismatic=t,
                  ratios=len(model.calibrate_ratios), pitches=len(pitch_joints(model)),
                  parameters=len(cols) + len(model.calibrate_ratios) + len(pitch_joints(model)),
                  expected_rank=expected, rank=rank_free, rank_all=rank_adj,
                  rank_adjoint=rank_adj, kernel_dimension=len(cols) - rank_adj,
                  offset_dependence=0.0, free_basis_rank=rank_free,
                  free_basis_size=b_free.size, constrained_rank=c_rank,
                  constrained_size=c_size, singular_values=[float(v) for v in sv],
                  tolerance=tol, rank_singular_values=[float(v) for v in sv])


def rank_of(model: Model, samples: Samples, method: str = "free") -> tuple[int, int]:
    """(rank, basis size) of a sample set for a method, at the model (node status)."""
    if len(samples) == 0:
        one = (Samples.of_points(model.joint_names, np.zeros((1, model.n)), np.zeros((1, 3)),
                                 np.zeros(1, dtype=int)) if samples.position_only
               else Samples(model.joint_names, np.zeros((1, model.n)), np.eye(4)[None]))
        return 0, linearised(model, one, method, "none")[1].size
    j, basis = linearised(model, samples, method, "whiten")
    return numerical_rank(j, FIT_RANK_TOLERANCE)[0], basis.size


__all__ = ["Report", "numerical_rank", "paper_strategy", "rank_of", "sample_joints",
           "study"]
