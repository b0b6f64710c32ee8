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

from poe_calibration.core import se3
from poe_calibration.core.model import Chain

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


def adjoint_from(g: Array) -> Array:
    """Ad of homogeneous transforms (…, 4, 4) as (…, 6, 6): [[R, p̂R], [0, R]]."""
    rot = g[..., :3, :3]
    out = np.zeros((*g.shape[:-2], 6, 6))
    out[..., :3, :3] = rot
    out[..., 3:, 3:] = rot
    out[..., :3, 3:] = se3.skew(g[..., :3, 3]) @ rot
    return out


def calibration_jacobian(chain: Chain, theta: Array) -> tuple[Array, Array]:
    """Full Jacobian A (m, 6, Layout.size) and the model's tool poses g (m, 4, 4)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    n, m = chain.n, theta.shape[0]
    lay = Layout.of(chain)
    c = chain.cumulative(theta)
    ads = adjoint_from(c)  # (n+1, m, 6, 6)
    a = np.zeros((m, 6, lay.size))
    # Qₖ = Ad_{Cₖ₋₁} − Ad_{Cₖ} side by side, then Q_Γ = Ad_{Cₙ}
    a[:, :, :6 * n] = (ads[:n] - ads[1:]).transpose(1, 2, 0, 3).reshape(m, 6, 6 * n)
    a[:, :, lay.tool] = ads[n]
    lines = (ads[:n] @ chain.twists[:, None, :, None])[..., 0].transpose(1, 2, 0)  # (m, 6, n)
    a[:, :, lay.offset(0):lay.offset(0) + n] = lines
    a[:, :, lay.ratio(0):lay.ratio(0) + n] = theta[:, None, :] * lines
    for j in np.flatnonzero(chain.screw_of >= 0):
        s = chain.screw_of[j]
        a[:, :, lay.ratio(j)] += (chain.pitch[j] * theta[:, j, None]) * lines[:, :, s]
        a[:, :, lay.pitch(j)] = (chain.ratios[j] * theta[:, j, None]) * lines[:, :, s]
    return a, c[-1] @ chain.tool


def point_jacobian(a: Array, g: Array, chain: Chain, markers: NDArray[np.int_]) -> tuple[
        Array, Array]:
    """Rows (m, 3, Layout.size) of a target position x = g tₖ, and x (m, 3).

    δx = δv + δω × x = [I, −x̂] y for the spatial error y, plus R_g δtₖ."""
    x = np.einsum("mij,mj->mi", g[:, :3, :3], chain.targets[markers]) + g[:, :3, 3]
    rows = a[:, :3] - se3.skew(x) @ a[:, 3:]
    lay = Layout.of(chain)
    for i in range(lay.k):
        seen = markers == i
        rows[seen, :, lay.target(i)] = g[seen, :3, :3]
    return rows, x


def spatial_error(measured: Array, model_poses: Array) -> Array:
    """y = vee(log(g_meas g⁻¹)) per sample (m, 6), eq. (5)."""
    return se3.log(measured @ se3.inverse(model_poses))


def whitening(positions: Array, sigma_position: float, sigma_orientation: float) -> Array:
    """Per-sample (m, 6, 6) maps that whiten the spatial error.

    The spatial error's v rows hold δp − p × δω: orientation noise times the lever arm
    p would swamp the position accuracy. [[I, −p̂], [0, I]] recovers [δp; δω], which
    is then divided by the measurement noise.
    """
    m = positions.shape[0]
    w = np.zeros((m, 6, 6))
    w[:, :3, :3] = np.eye(3) / sigma_position
    w[:, :3, 3:] = -se3.skew(positions) / sigma_position
    w[:, 3:, 3:] = np.eye(3) / sigma_orientation
    return w
