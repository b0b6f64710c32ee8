"""A prior on the errors: the regularised (MAP) fit that shrinks toward the nominal.

Few samples overfit a complete model. With stated tolerances σ_L (length) and σ_A
(angle) of how far the real robot may be from its nominal model, the fit minimises

    ‖W y‖² + ‖(ξ − ξ⁰)/σ‖² + ‖log(Γ Γ₀⁻¹)^∨/σ‖²

over the twists ξₖ and the tool Γ: a Gaussian prior on each twist's deviation from the
nominal ξₖ⁰ ([v; ω]: σ_L on v, σ_A on ω; σ_A on a prismatic joint's direction) and on
the tool's. The update ξₖ ← Ad_{exp(δηₖ)} ξₖ (eq. 8) moves a twist by −ad(ξₖ) δηₖ to
first order, which gives the prior rows of the Jacobian in any error basis; the tool's
rows are those of δη_Γ. When the data say little, the solution stays near the nominal;
when they say much, the prior is negligible beside them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.fit.jacobian import Layout
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
DEFAULT_TOLERANCE_M = 1e-3  # 1 mm
DEFAULT_TOLERANCE_RAD = 1e-3  # 1 mrad


@dataclass(frozen=True)
class Prior:
    """The nominal twists and tool, and the standard deviation of each prior row."""

    twists: Array  # (n, 6) nominal ξ⁰
    tool: Array  # (4, 4) nominal Γ₀
    sigma: Array  # (6n + 6,) per row: the twists' [v; ω], then the tool's

    @staticmethod
    def of(chain: Chain, length: float, angle: float) -> Prior:
        """At the nominal ``chain`` with tolerances ``length`` (model unit) and ``angle``
        (rad)."""
        rows = np.tile(np.r_[np.full(3, length), np.full(3, angle)], chain.n + 1)
        per_joint = rows[:6 * chain.n].reshape(chain.n, 6)
        per_joint[chain.prismatic, :3] = angle  # a direction
        per_joint[chain.prismatic, 3:] = np.inf  # ω stays zero
        return Prior(chain.twists.copy(), chain.tool.copy(), rows)

    def scaled(self, factor: float) -> Prior:
        return Prior(self.twists, self.tool, self.sigma * factor)

    def residual(self, chain: Chain) -> Array:
        """(6n + 6,) whitened deviations of ``chain`` from the nominal."""
        dev = np.concatenate([(chain.twists - self.twists).ravel(),
                              se3.log(chain.tool @ se3.inverse(self.tool))])
        return dev / self.sigma

    def jacobian(self, chain: Chain, basis: Array, extra: int = 0) -> Array:
        """(6n + 6, p + extra): the rows J with residual' ≈ residual − J x after a step
        x in ``basis`` (Layout.size, p); none on ``extra`` columns after them."""
        lay = Layout.of(chain)
        n = chain.n
        eta = basis[:6 * n].reshape(n, 6, -1)
        moved = se3.ad(chain.twists) @ eta  # −d(ξ)/dx = ad(ξ) B_η (eq. 8)
        rows = np.concatenate([moved.reshape(6 * n, -1),
                               -_log_derivative(chain.tool @ se3.inverse(self.tool))
                               @ basis[lay.tool]])
        out = np.zeros((rows.shape[0], basis.shape[1] + extra))
        out[:, :basis.shape[1]] = rows / self.sigma[:, None]
        return out


def _log_derivative(x: Array, h: float = 1e-6) -> Array:
    """d log(exp(δ̂) X)^∨ / dδ at δ = 0 (6, 6), by central differences of six small
    exponentials: the inverse left Jacobian of log X, which is not I once the tool has
    moved far from the nominal (tests check the rows against differences of the
    residual)."""
    steps = np.concatenate([np.eye(6) * h, -np.eye(6) * h])
    logs = se3.log(se3.exp(steps) @ x)
    return ((logs[:6] - logs[6:]) / (2 * h)).T
