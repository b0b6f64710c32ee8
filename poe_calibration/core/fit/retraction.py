"""Restoring the joint relations after a constrained step, without disturbing the fit.

A step in the constrained basis keeps the relations to first order only; the update
ξ ← Ad_{exp(δη)} ξ leaves a second-order violation. It is removed by the correction δ
(in the coordinates of a free basis B) that changes the predicted whitened residual
least:

    min δᵀ (Bᵀ AᵀA B) δ   subject to   c(ξ(δ), p) = 0,

solved by Newton iterations (the intersection points p are free). Moving the tool and
the other joints to compensate is exactly what this metric allows, so the retraction
leaves the cost where the step put it, and the Levenberg–Marquardt gain ratio stays
meaningful.

The relations are linearised once, at the point the step started from (a
``bases.Tangent``), and the Newton iterations reuse that linearisation: the violation
to remove is second order in the step, so each iteration still gains several digits.
Only a start far off the relations (the free solution of a robot that breaks them)
linearises again where the gain slows.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.fit.bases import Tangent
from poe_calibration.core.fit.jacobian import Layout
from poe_calibration.core.model.constraints import Relations, relation_residual
from poe_calibration.core.model.kinematics import Chain

Array = NDArray[np.float64]


def correction_map(tangent: Tangent, metric: Array) -> Array:
    """K (p, k): the M-smallest x with Vᵀx = β is K β, for the metric M = ``metric``
    (Bᵀ AᵀA B, scaled to unit mean eigenvalue; any positive scale gives the same K)."""
    m = metric / (np.trace(metric) / metric.shape[0]) + 1e-12 * np.eye(metric.shape[0])
    mv = np.linalg.solve(m, tangent.rows)  # M⁻¹V
    return mv @ np.linalg.inv(tangent.rows.T @ mv)


def retract(chain: Chain, rel: Relations, tangent: Tangent, metric: Array, points: Array,
            *, tol: float = 1e-14, max_iter: int = 30) -> tuple[Chain, Array]:
    """The chain nearest to ``chain`` in the metric ``metric`` = Bᵀ AᵀA B (B the
    tangent's free basis) that satisfies the relations exactly, and its intersection
    points; ``tangent`` linearises the relations at or near ``chain``, whose
    intersection points are about ``points``."""
    if rel.empty:
        return chain, points
    lay = Layout.of(chain)
    gain = correction_map(tangent, metric)
    before = np.inf
    for _ in range(max_iter):
        c = tangent.scaled(relation_residual(chain, rel, points))
        size = float(np.max(np.abs(c), initial=0.0))
        if size < tol:
            break
        if size > 1e-2 * before:  # converging slowly: linearise where the chain is now
            tangent = Tangent.at(chain, rel, tangent.free, points, tangent.rank)
            gain = correction_map(tangent, metric)
        before = size
        x = gain @ (-tangent.violation_map @ c)
        points = points - (tangent.point_inverse @ (c + tangent.gx @ x)).reshape(-1, 3)
        chain = chain.updated(*lay.split(tangent.free @ x))
    return chain, points
