"""Restoring the joint relations after a constrained step, without disturbing the fit.

A step in the constrained basis keeps the relations to first order only; the update
ξ ← Ad_{exp(δη)} ξ leaves a second-order violation. It is removed by the correction δ
(in the coordinates of a free basis B) that changes the predicted whitened residual
least:

    min δᵀ (Bᵀ AᵀA B) δ   subject to   c(ξ(δ), p) = 0,

solved by Newton iterations on the KKT system (the intersection points p are free).
Moving the tool and the other joints to compensate is exactly what this metric
allows, so the retraction leaves the cost where the step put it, and the
Levenberg–Marquardt gain ratio stays meaningful.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.bases import change_map
from poe_calibration.core.constraints import (
    Relations,
    chain_scale,
    intersection_points,
    residual_and_jacobian,
)
from poe_calibration.core.jacobian import Layout
from poe_calibration.core.kinematics import Chain

Array = NDArray[np.float64]


def retract(chain: Chain, rel: Relations, normal: tuple[Array, Array], *,
            tol: float = 1e-14, max_iter: int = 8) -> Chain:
    """The chain nearest to ``chain`` in the metric ``normal`` = (B, (AB)ᵀ(AB)), a free
    basis and the whitened normal matrix in it, that satisfies the relations exactly."""
    if rel.empty:
        return chain
    n = chain.n
    lay = Layout.of(chain)
    big_l = chain_scale(chain)
    angle_rows = len(rel.perpendicular) + 3 * len(rel.parallel)
    centres = intersection_points(chain, rel)
    b, metric = normal
    metric = metric / (np.trace(metric) / metric.shape[0])  # the objective's scale is free
    metric = metric + 1e-12 * np.eye(metric.shape[0])
    for _ in range(max_iter):
        c, cx, cp = residual_and_jacobian(chain, rel, centres)
        scaled = c.copy()
        scaled[angle_rows:] /= big_l
        if np.max(np.abs(scaled), initial=0.0) < tol:
            break
        g = cx @ change_map(chain, scaled=False)[:6 * n] @ b
        g[angle_rows:] /= big_l
        cp = cp / big_l
        c = scaled
        nb, npnt = g.shape[1], cp.shape[1]
        kkt = np.zeros((nb + npnt + c.size,) * 2)
        kkt[:nb, :nb] = metric
        kkt[nb:nb + npnt, nb:nb + npnt] = 1e-12 * np.eye(npnt)
        kkt[nb + npnt:, :nb] = g
        kkt[nb + npnt:, nb:nb + npnt] = cp
        kkt[:nb, nb + npnt:] = g.T
        kkt[nb:nb + npnt, nb + npnt:] = cp.T
        rhs = np.concatenate([np.zeros(nb + npnt), -c])
        sol = np.linalg.lstsq(kkt, rhs, rcond=1e-14)[0]
        chain = chain.updated(*lay.split(b @ sol[:nb]))
        centres = centres + sol[nb:nb + npnt].reshape(-1, 3)
    return chain
