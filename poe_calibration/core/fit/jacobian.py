"""The calibration Jacobian built from Adjoint maps, eqs. (2)–(5), (8), (35)–(36).

For samples j = 1…m and cumulative products Cₖ = exp(ξ̂₁q₁)⋯exp(ξ̂ₖqₖ), the spatial
error y = vee(log(g_meas g⁻¹)) (eq. 5) is linear in the error parameters:

- Adjoint error δηₖ of factor k:  Qₖ = Ad_{Cₖ₋₁} − Ad_{Cₖ}      (eq. 2d)
- tool error δη_Γ:                Q_Γ = Ad_{Cₙ}                 (eq. 2e)
- coordinate offset δqₖ:          lₖ = Ad_{Cₖ₋₁} ξₖ              (eq. 2c)
- reduction ratio δrⱼ:            uⱼ = θⱼ lⱼ (+ hθⱼ l_screw)     (eq. 35)
- pitch δhⱼ of a screw joint:     rⱼθⱼ l_screw                   (eqs. 44–46)

The full parameter vector is laid out by :class:`Layout`; an error basis (see
``bases``) selects the identifiable combinations.

Position-only samples (a laser tracker's target k at x = g tₖ) map the spatial error
through δx = [I, −x̂] y, and add the target's own error δtₖ with Jacobian R_g.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Layout:
    """Column layout of the full parameter vector p_full for an n-joint chain with K
    targets: [δη₁ … δηₙ (6n) | δη_Γ (6) | δq₁ … δqₙ | δr₁ … δrₙ | δh₁ … δhₙ | δt (3K)]."""

    n: int
    k: int = 0

    @staticmethod
    def of(chain: Chain) -> Layout:
        return Layout(chain.n, int(chain.targets.shape[0]))

    @property
    def size(self) -> int:
        return 9 * self.n + 6 + 3 * self.k

    def eta(self, k: int) -> slice:
        return slice(6 * k, 6 * k + 6)

    @property
    def tool(self) -> slice:
        return slice(6 * self.n, 6 * self.n + 6)

    def offset(self, k: int) -> int:
        return 6 * self.n + 6 + k

    def ratio(self, j: int) -> int:
        return 7 * self.n + 6 + j

    def pitch(self, j: int) -> int:
        return 8 * self.n + 6 + j

    def target(self, i: int) -> slice:
        start = 9 * self.n + 6 + 3 * i
        return slice(start, start + 3)

    def split(self, p: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
        """(δη (n, 6), δη_Γ (6,), δq (n,), δr (n,), δh (n,), δt (K, 3)) of a full vector."""
        n = self.n
        return (p[:6 * n].reshape(n, 6), p[6 * n:6 * n + 6], p[6 * n + 6:7 * n + 6],
                p[7 * n + 6:8 * n + 6], p[8 * n + 6:9 * n + 6], p[9 * n + 6:].reshape(-1, 3))


@dataclass(frozen=True)
class BasisTerms:
    """What the Jacobian needs of a basis B (Layout.size, p), prepared once per basis:
    the constant Mⱼ = B_ηⱼ₊₁ − B_ηⱼ (+ B_Γ for j = n) stacked (6(n+1), p), and the offset,
    ratio and pitch rows of B where any is non-zero (else None)."""

    stacked: Array
    offsets: Array | None
    ratios: Array | None
    pitches: Array | None

    @staticmethod
    def of(basis: Array, lay: Layout) -> BasisTerms:
        n = lay.n
        eta = basis[:6 * n].reshape(n, 6, -1)
        consts = np.zeros((n + 1, 6, basis.shape[1]))
        consts[:n] += eta
        consts[1:] -= eta
        consts[n] += basis[lay.tool]

        def rows(start: int) -> Array | None:
            block = basis[start:start + n]
            return block if np.any(block) else None

        return BasisTerms(consts.reshape(6 * (n + 1), -1), rows(lay.offset(0)),
                          rows(lay.ratio(0)), rows(lay.pitch(0)))


JointWeights = tuple[NDArray[np.int_], Array]  # (factors, W (m, factors, c))
CHUNK = 1024  # samples per block: the stacked Adjoints of a block stay in cache


def jacobian_times(chain: Chain, theta: Array, basis: Array | BasisTerms,
                   coefficients: Array | None = None, left: Array | None = None,
                   joint_weights: JointWeights | None = None) -> Array:
    """A B (m, 6, p) for a basis B (Layout.size, p), or its prepared BasisTerms.

    A is a sum over the cumulative products: A B = Σⱼ Ad_{Cⱼ} Mⱼ with constant
    Mⱼ = B_ηⱼ₊₁ − B_ηⱼ (+ B_Γ for j = n, + ξⱼ₊₁ B_qⱼ₊₁ for offsets), eqs. (2c)–(2e); the
    ratio and pitch columns scale with θ (eq. 35) and are added per sample. Large
    sample sets go in blocks of CHUNK (each block's intermediates stay in cache).
    ``coefficients``: the chain's ``Chain.coefficients(theta)``, if already known.
    ``left`` (m, 6, 6): per-sample maps applied in front, W A B (the whitening), folded
    into the first of the cumulative Adjoints at no cost.
    ``joint_weights`` (factors k, W (m, len(k), c)): c more columns Σₖ lₖ Wₖ after the p
    of the basis, the lines lₖ = Ad_{Cₖ₋₁} ξₖ of those factor coordinates weighted per
    sample (the compliance coefficients: ∂qₖ/∂β, ``compliance_weights``)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    terms = basis if isinstance(basis, BasisTerms) else BasisTerms.of(basis, Layout.of(chain))
    if coefficients is None:
        coefficients = chain.coefficients(theta)
    if theta.shape[0] <= CHUNK:
        return _jacobian_block(chain, theta, terms, coefficients, left, joint_weights)
    extra = 0 if joint_weights is None else joint_weights[1].shape[2]
    out = np.empty((theta.shape[0], 6, terms.stacked.shape[1] + extra))
    for i in range(0, theta.shape[0], CHUNK):
        out[i:i + CHUNK] = _jacobian_block(
            chain, theta[i:i + CHUNK], terms, coefficients[:, i:i + CHUNK],
            None if left is None else left[i:i + CHUNK],
            None if joint_weights is None else (joint_weights[0],
                                                joint_weights[1][i:i + CHUNK]))
    return out


def compliance_weights(chain: Chain, theta: Array) -> JointWeights | None:
    """∂q/∂β of the chain's compliance term on the factors it moves: rₖ φ on the
    deflected joint's coordinate, plus h rₖ φ on its screw axis (eq. 46); (factors k,
    W (m, len(k), c)), None without a term."""
    comp = chain.compliance
    if comp is None or not comp.size:
        return None
    theta = np.atleast_2d(theta)
    phi = comp.regressors(theta)
    rows = chain.deflected_rows
    out = np.zeros((theta.shape[0], rows.size, comp.size))
    for c, j in enumerate(comp.joints):
        out[:, np.searchsorted(rows, j), c] = chain.ratios[j] * phi[:, c]
        s = chain.screw_of[j]
        if s >= 0:
            out[:, np.searchsorted(rows, s), c] += chain.pitch[j] * chain.ratios[j] * phi[:, c]
    return rows, out


def _jacobian_block(chain: Chain, theta: Array, terms: BasisTerms, coefficients: Array,
                    left: Array | None, joint_weights: JointWeights | None = None) -> Array:
    n, m = chain.n, theta.shape[0]
    ads = chain.cumulative_adjoints(theta, coefficients, left)
    consts = terms.stacked
    if terms.offsets is not None:  # + ξⱼ₊₁ B_qⱼ₊₁ on the blocks j = 0 … n−1
        consts = consts.copy()
        consts[:6 * n] += (chain.twists[:, :, None] * terms.offsets[:, None]).reshape(6 * n, -1)
    # Ad_{C₀} … Ad_{Cₙ} side by side (6m, 6(n+1)) times the stacked Mⱼ: one product
    out = (ads.reshape(6 * m, 6 * (n + 1)) @ consts).reshape(m, 6, -1)
    if joint_weights is not None:  # the lines of the deflected factors only
        rows, weights = joint_weights
        moved = np.einsum("mikj,kj->mik", ads[:, :, rows], chain.twists[rows])
        out = np.concatenate([out, moved @ weights], axis=2)
    if terms.ratios is None and terms.pitches is None:
        return out
    # lines lₖ = Ad_{Cₖ₋₁} ξₖ (m, 6, n); ratio and pitch columns of eqs. (35), (44)-(46)
    lines = np.einsum("mikj,kj->mik", ads[:, :, :n], chain.twists)
    p = terms.stacked.shape[1]
    theta = chain.effective(theta)
    cols = theta[:, None, :] * lines
    pitch_cols = np.zeros_like(cols)
    for jj in np.flatnonzero(chain.screw_of >= 0):
        s = chain.screw_of[jj]
        cols[:, :, jj] += (chain.pitch[jj] * theta[:, jj, None]) * lines[:, :, s]
        pitch_cols[:, :, jj] = (chain.ratios[jj] * theta[:, jj, None]) * lines[:, :, s]
    zero = np.zeros((n, p))
    out[:, :, :p] += (cols @ (zero if terms.ratios is None else terms.ratios)
                      + pitch_cols @ (zero if terms.pitches is None else terms.pitches))
    return out


def calibration_jacobian(chain: Chain, theta: Array) -> tuple[Array, Array]:
    """Full Jacobian A (m, 6, Layout.size) and the model's tool poses g (m, 4, 4)."""
    coefficients = chain.coefficients(theta)
    return (jacobian_times(chain, theta, np.eye(Layout.of(chain).size), coefficients),
            chain.forward(theta, coefficients))


def point_jacobian(a: Array, g: Array, chain: Chain, markers: NDArray[np.int_],
                   basis: Array | None = None) -> tuple[Array, Array]:
    """Rows (m, 3, p) of a target position x = g tₖ for spatial rows ``a`` = A B
    (m, 6, p), and x (m, 3): δx = δv + δω × x = [I, −x̂] y, plus R_g δtₖ (B = I when
    ``basis`` is None)."""
    x = np.einsum("mij,mj->mi", g[:, :3, :3], chain.targets[markers]) + g[:, :3, 3]
    rows = a[:, :3] - se3.skew(x) @ a[:, 3:]
    lay = Layout.of(chain)
    for i in range(lay.k):
        seen = markers == i
        block = np.eye(lay.size)[lay.target(i)] if basis is None else basis[lay.target(i)]
        rows[seen] += g[seen, :3, :3] @ block
    return rows, x


def spatial_error(measured: Array, model_poses: Array,
                  measured_inverse: Array | None = None) -> Array:
    """y = vee(log(g_meas g⁻¹)) per sample (m, 6), eq. (5), taken as
    −vee(log(g g_meas⁻¹)): with ``measured_inverse`` = se3.inverse(measured), kept by a
    caller that compares the same measurements with many models, the relative pose is
    one product of contiguous 4 × 4 matrices (a transposed 3 × 3 operand costs numpy
    three times as much)."""
    inv = se3.inverse(measured) if measured_inverse is None else measured_inverse
    return -se3.log(model_poses @ inv)

