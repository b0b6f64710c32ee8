"""Joint relations (section III): residuals, their linearisation, and the projection
of a model onto them.

Each declared relation becomes residual rows c(ξ, p) = 0 over the factor twists and,
for an intersecting group, an auxiliary common point p:

- perpendicular (eq. 28):  dᵢ·dⱼ = 0                       (1 row a pair)
- parallel (eqs. 24, 26):  dᵢ × dⱼ = 0                     (rank 2 a pair)
- intersecting (eq. 30):   vⱼ − p × ωⱼ = 0 for each member  (the axes meet at p)

with d the axis direction (ω, or v of a prismatic joint). The same linearisation
gives the tangent space used by the constrained basis, and the Newton projection used
by the projection method, by the constrained method to remove second-order drift,
and to make the rounded strict tables satisfy their relations exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import ModelError
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Constraint, Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]

ANGLE_TOLERANCE = np.deg2rad(2.0)  # a nominal relation may be off by this much
DISTANCE_TOLERANCE_M = 0.01  # and intersecting axes may miss by this much (metres)


@dataclass(frozen=True)
class Relations:
    """The declared relations resolved to factor indices."""

    perpendicular: tuple[tuple[int, int], ...]
    parallel: tuple[tuple[int, int], ...]
    intersecting: tuple[tuple[int, ...], ...]

    NONE: ClassVar[Relations]

    @property
    def empty(self) -> bool:
        return not (self.perpendicular or self.parallel or self.intersecting)

    @staticmethod
    def from_model(model: Model) -> Relations:
        perp: list[tuple[int, int]] = []
        par: list[tuple[int, int]] = []
        inter: list[tuple[int, ...]] = []
        for c_index, c in enumerate(model.constraints):
            where = f"constraints[{c_index}]"
            idx = tuple(model.index(name, where=where) for name in c.joints)
            if len(set(idx)) != len(idx) or len(idx) < 2:
                raise ModelError(f"a {c.kind} constraint needs two or more distinct joints, "
                                 f"got {list(c.joints)}", source=where)
            if c.kind == "intersecting":
                for k in idx:
                    if model.joints[k].type == "prismatic":
                        raise ModelError(f"joint {model.joints[k].name!r} is prismatic: its "
                                         "axis has no position to intersect", source=where)
                inter.append(tuple(sorted(idx)))
            else:
                pairs = list(combinations(sorted(idx), 2))
                (perp if c.kind == "perpendicular" else par).extend(pairs)
        return Relations(tuple(perp), tuple(par), tuple(inter))


Relations.NONE = Relations((), (), ())


def axis_points(chain: Chain) -> Array:
    """Each factor's axis point nearest the origin (n, 3) (``se3.twist_axis``); the
    origin for prismatic factors, whose axis has no position, so that a rotation "about
    their axis point" is one about the origin."""
    _, points = se3.twist_axis(chain.twists, chain.prismatic)
    return np.where(chain.prismatic[:, None], 0.0, points)


def common_point(chain: Chain, members: tuple[int, ...]) -> Array:
    """Least-squares point closest to the axes of ``members`` (revolute or helical):
    Σ (I − ω̂ω̂ᵀ) x = Σ (I − ω̂ω̂ᵀ) qₖ for their unit directions ω̂ and axis points qₖ."""
    idx = list(members)
    w, q = se3.twist_axis(chain.twists[idx], chain.prismatic[idx])
    proj = np.eye(3) - w[:, :, None] * w[:, None, :]
    lhs = proj.sum(axis=0)
    rhs = np.einsum("kij,kj->i", proj, q)
    eig = np.linalg.eigvalsh(lhs)  # symmetric: cheaper than a condition number by SVD
    if eig[0] < 1e-8 * eig[-1]:
        raise ModelError("intersecting joints have parallel axes: their common point is "
                         "undefined")
    return np.linalg.solve(lhs, rhs)


def axis_misses(chain: Chain, members: tuple[int, ...], point: Array) -> Array:
    """How far ``point`` is from the axis of each of ``members`` (revolute or helical):
    |ω̂ × (point − q)| for the unit direction ω̂ and axis point q of each."""
    idx = list(members)
    w, q = se3.twist_axis(chain.twists[idx], chain.prismatic[idx])
    off = se3.cross(w, np.asarray(point, dtype=float) - q)
    return np.sqrt(se3.dot(off, off))


def _directions(chain: Chain) -> Array:
    return np.where(chain.prismatic[:, None], chain.twists[:, :3], chain.twists[:, 3:])


def _skew3(x: Array) -> Array:
    """ŷ of one 3-vector, without the batched machinery of ``se3.skew``."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def residual_and_jacobian(chain: Chain, rel: Relations,
                          points: Array) -> tuple[Array, Array, Array]:
    """Residual c, ∂c/∂ξ (rows, 6n) and ∂c/∂p (rows, 3g) at twists and points."""
    return (relation_residual(chain, rel, points), *relation_jacobian(chain, rel, points))


def _rows(rel: Relations) -> int:
    return (len(rel.perpendicular) + 3 * len(rel.parallel)
            + 3 * sum(len(m) for m in rel.intersecting))


def relation_residual(chain: Chain, rel: Relations, points: Array) -> Array:
    """The residual c: one row a perpendicular pair (dᵢ·dⱼ), three a parallel pair
    (d̂ᵢdⱼ = dᵢ × dⱼ), three an intersecting member (vₖ − p̂ωₖ), in that order."""
    d = _directions(chain)
    res = np.zeros(_rows(rel))
    r = 0
    for i, j in rel.perpendicular:
        res[r] = d[i] @ d[j]
        r += 1
    for i, j in rel.parallel:
        res[r:r + 3] = _skew3(d[i]) @ d[j]
        r += 3
    for gi, members in enumerate(rel.intersecting):
        p_hat = _skew3(points[gi])
        for k in members:
            res[r:r + 3] = chain.twists[k, :3] - p_hat @ chain.twists[k, 3:]
            r += 3
    return res


def relation_jacobian(chain: Chain, rel: Relations, points: Array) -> tuple[Array, Array]:
    """∂c/∂ξ (rows, 6n) and ∂c/∂p (rows, 3g) of ``relation_residual``."""
    n, g = chain.n, len(rel.intersecting)
    d = _directions(chain)
    # column of each factor's direction inside the twist vector
    col = 6 * np.arange(n) + np.where(chain.prismatic, 0, 3)
    jx, jp = np.zeros((_rows(rel), 6 * n)), np.zeros((_rows(rel), 3 * g))
    r = 0
    for i, j in rel.perpendicular:
        jx[r, col[i]:col[i] + 3] = d[j]
        jx[r, col[j]:col[j] + 3] = d[i]
        r += 1
    for i, j in rel.parallel:
        jx[r:r + 3, col[i]:col[i] + 3] = -_skew3(d[j])
        jx[r:r + 3, col[j]:col[j] + 3] = _skew3(d[i])
        r += 3
    for gi, members in enumerate(rel.intersecting):
        p_hat = _skew3(points[gi])
        for k in members:
            jx[r:r + 3, 6 * k:6 * k + 3] = np.eye(3)
            jx[r:r + 3, 6 * k + 3:6 * k + 6] = -p_hat
            jp[r:r + 3, 3 * gi:3 * gi + 3] = _skew3(chain.twists[k, 3:])
            r += 3
    return jx, jp


def intersection_points(chain: Chain, rel: Relations) -> Array:
    """The common point of every intersecting group (g, 3)."""
    return np.array([common_point(chain, m) for m in rel.intersecting]).reshape(-1, 3)


def check_nominal(model: Model, chain: Chain, rel: Relations) -> None:
    """Refuse relations that the nominal geometry contradicts (e.g. "parallel" on
    perpendicular axes): the constrained fit starts from the nominal model."""
    d = _directions(chain)
    names = model.joint_names
    for i, j in rel.perpendicular:
        off = abs(np.arcsin(np.clip(d[i] @ d[j], -1, 1)))
        if off > ANGLE_TOLERANCE:
            raise ModelError(f"{names[i]} and {names[j]} are declared perpendicular but their "
                             f"axes are {np.degrees(np.arccos(np.clip(d[i] @ d[j], -1, 1))):.2f}"
                             f"° apart (tolerance {np.degrees(ANGLE_TOLERANCE):.1f}°)",
                             source="constraints")
    for i, j in rel.parallel:
        off = np.arcsin(np.clip(np.linalg.norm(se3.cross(d[i], d[j])), 0, 1))
        if off > ANGLE_TOLERANCE:
            raise ModelError(f"{names[i]} and {names[j]} are declared parallel but their axes "
                             f"are {np.degrees(off):.2f}° from parallel (tolerance "
                             f"{np.degrees(ANGLE_TOLERANCE):.1f}°)", source="constraints")
    tol = DISTANCE_TOLERANCE_M / model.metres_per_unit
    for members in rel.intersecting:
        misses = axis_misses(chain, members, common_point(chain, members))
        for k, miss in zip(members, misses, strict=True):
            if miss > tol:
                raise ModelError(
                    f"{', '.join(names[m] for m in members)} are declared intersecting but "
                    f"the axis of {names[k]} misses their common point by {miss:.4g} "
                    f"{model.length_unit} (tolerance {tol:.4g} {model.length_unit})",
                    source="constraints")


def chain_scale(chain: Chain) -> float:
    """A characteristic length L: translations of L weigh like rotations of 1 rad."""
    reach = np.linalg.norm(axis_points(chain), axis=1).max(initial=0.0)
    return float(max(reach, np.linalg.norm(chain.tool[:3, 3]), 1e-9))


def project(chain: Chain, rel: Relations, *, tol: float = 1e-13,
            max_iter: int = 30) -> Chain:
    """The nearest chain that satisfies the relations exactly (Newton projection).

    Moves each factor by a rigid motion δηₖ = [L tₖ + qₖ × rₖ; rₖ] (rotation about a
    point of its axis) with minimum norm of (t, r), so pitches and unit axes are kept
    exactly. The tool, ratios and pitches are not touched.
    """
    if rel.empty:
        return chain
    n = chain.n
    big_l = chain_scale(chain)
    points = intersection_points(chain, rel)
    zeros_n = np.zeros(n)
    angle_rows = len(rel.perpendicular) + 3 * len(rel.parallel)
    for _ in range(max_iter):
        c = relation_residual(chain, rel, points)
        scaled = c.copy()
        scaled[angle_rows:] /= big_l  # intersection rows are lengths
        if np.max(np.abs(scaled), initial=0.0) < tol:
            break
        cx, cp = relation_jacobian(chain, rel, points)
        q = axis_points(chain)
        # dξₖ/d(tₖ, rₖ) = −ad(ξₖ) [[L I, q̂ₖ], [0, I]], block-diagonal over the factors
        move = np.zeros((n, 6, 6))
        move[:, :3, :3] = big_l * np.eye(3)
        move[:, :3, 3:] = se3.skew(q)
        move[:, 3:, 3:] = np.eye(3)
        blocks = -se3.ad(chain.twists) @ move
        cols = np.zeros((6 * n, 6 * n))
        for k in range(n):
            cols[6 * k:6 * k + 6, 6 * k:6 * k + 6] = blocks[k]
        lhs = np.hstack([cx @ cols, cp])
        step = np.linalg.lstsq(lhs, -c, rcond=1e-12)[0]
        tr = step[:6 * n].reshape(n, 6)
        eta = np.hstack([big_l * tr[:, :3] + se3.cross(q, tr[:, 3:]), tr[:, 3:]])
        chain = chain.updated(eta, np.zeros(6), zeros_n, zeros_n, zeros_n)
        points = points + step[6 * n:].reshape(-1, 3)
    return chain


def violation(chain: Chain, rel: Relations) -> float:
    """Largest residual of the relations (dimensionless for angles; lengths for
    intersections), at the best common points."""
    if rel.empty:
        return 0.0
    c = relation_residual(chain, rel, intersection_points(chain, rel))
    return float(np.max(np.abs(c), initial=0.0))


__all__ = ["Constraint", "Relations", "check_nominal", "project", "relation_residual",
           "residual_and_jacobian", "violation"]
