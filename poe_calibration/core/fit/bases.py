"""Error bases: which combinations of the full error parameters are identified.

- Free basis: per joint an orthonormal complement of ker(I − Ad_{exp(ξθ)}) (eqs. 10–15:
  the cylindrical subalgebra c(ξ) of a revolute joint, 2-dimensional, or the
  Schönflies subalgebra r(ξ) of a prismatic one, 4-dimensional), I₆ for the tool, and
  one column per calibrated reduction ratio and pitch. 4r + 2t + 6 geometric columns.
- Constrained basis (III.A–E): composed from the declared relations, never written
  per robot. Joints linked by parallel/perpendicular relations form a joint group
  that shares one rotation (B_r of eqs. 25, 27, 32, 47); the axes of an intersecting
  group share one translation and rotate about their common point (eq. 31); a
  perpendicular pair brings back the proximal joint's offset (eq. 29); every other
  joint keeps its own translation (B_tᵢ). Redundant columns (no first-order change of
  any twist) are pruned, and the composition is checked against the tangent space of
  the relations, which it must span exactly.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.fit.jacobian import Layout, jacobian_times
from poe_calibration.core.model.constraints import (
    Relations,
    axis_points,
    chain_scale,
    intersection_points,
    relation_jacobian,
    residual_and_jacobian,
)
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
_RANK_TOL = 1e-9


@dataclass(frozen=True)
class ErrorBasis:
    """B (Layout.size, p): the identified parameters x map to p_full = B x."""

    matrix: Array
    method: str
    composed: bool = True  # constrained: the composition spanned the tangent space
    blocks: Array | None = None  # free: the per-joint complements (n, 6, 4)

    @property
    def size(self) -> int:
        return int(self.matrix.shape[1])


def perpendicular(u: Array) -> Array:
    """A unit vector perpendicular to each unit vector u (m, 3), chosen by a fixed rule
    (from e_x, or e_y where u is close to e_x) so that results are deterministic."""
    a = np.zeros_like(u)
    near_x = np.abs(u[:, 0]) > 0.9
    a[~near_x, 0] = a[near_x, 1] = 1.0
    e = a - np.sum(a * u, axis=1, keepdims=True) * u
    return e / np.linalg.norm(e, axis=1, keepdims=True)


def free_blocks(twists: Array, prismatic: NDArray[np.bool_]) -> Array:
    """Per joint an orthonormal complement of ker(I − Ad) = c(ξ) or r(ξ) (eqs. 10–13),
    (n, 6, 4): four columns for a revolute or helical joint, two for a prismatic one
    (its last two columns are zero).

    The kernel is span{[ω; 0], ξ} for a revolute or helical joint (rotation about and
    translation along its axis) and span{[e; 0] for all e, [0; v]} for a prismatic one.
    In closed form, with e₁ ⊥ ω along v₀ = v − (ω·v)ω (the common normal from the
    origin; a fixed perpendicular where the axis passes through it) and e₂ = ω × e₁,
    the complement of a revolute joint is [eᵢ; −(eᵢ·v₀)ω]/√(1 + (eᵢ·v₀)²), [0; eᵢ];
    of a prismatic one [0; eᵢ] with eᵢ ⊥ v."""
    n = twists.shape[0]
    axis = np.where(prismatic[:, None], twists[:, :3], twists[:, 3:])
    v0 = np.where(prismatic[:, None], 0.0,
                  twists[:, :3] - np.sum(axis * twists[:, :3], axis=1, keepdims=True) * axis)
    d = np.linalg.norm(v0, axis=1, keepdims=True)
    along = d > 1e-9
    e1 = v0 / np.where(along, d, 1.0)
    if not along.all():
        e1 = np.where(along, e1, perpendicular(axis))
    e = np.stack([e1, se3.cross(axis, e1)], axis=2)  # (n, 3, 2)
    lever = np.einsum("kia,ki->ka", e, v0)  # eᵢ·v₀ (n, 2)
    out = np.zeros((n, 6, 4))
    out[:, :3, :2] = e
    out[:, 3:, :2] = -lever[:, None, :] * axis[:, :, None]
    out[:, :, :2] /= np.sqrt(1.0 + lever**2)[:, None, :]
    out[:, 3:, 2:] = e
    out[prismatic, :, :2] = out[prismatic, :, 2:]  # only [0; eᵢ] for a prismatic joint
    out[prismatic, :, 2:] = 0.0
    return out


def free_widths(prismatic: NDArray[np.bool_]) -> NDArray[np.int_]:
    """Columns of each joint's free block: 4 (revolute, helical) or 2 (prismatic)."""
    return np.where(prismatic, 2, 4)


def change_map(chain: Chain, *, scaled: bool = True) -> Array:
    """First-order change of the model (twists, tool, ratios, pitches) per full
    parameter: δξₖ = −ad(ξₖ)(δηₖ + Σ_{i<k} ξᵢ δqᵢ), δΓ = δη_Γ + Σᵢ ξᵢ δqᵢ (eq. 7).
    Twist and tool rows of length dimension are divided by L; targets move by δt."""
    n = chain.n
    lay = Layout.of(chain)
    big_l = chain_scale(chain)
    out = np.zeros((6 * n + 6 + 2 * n + 3 * lay.k, lay.size))
    m = -se3.ad(chain.twists)  # (n, 6, 6)
    # −ad(ξₖ) ξᵢ for every pair; only i < k enter (offsets move the later factors)
    moved = np.einsum("kab,ib->kai", m, chain.twists) * np.tril(np.ones((n, n)), -1)[
        :, None, :]
    for k in range(n):
        out[6 * k:6 * k + 6, lay.eta(k)] = m[k]
    out[:6 * n, lay.offset(0):lay.offset(0) + n] = moved.reshape(6 * n, n)
    tool_rows = slice(6 * n, 6 * n + 6)
    out[tool_rows, lay.tool] = np.eye(6)
    out[tool_rows, lay.offset(0):lay.offset(0) + n] = chain.twists.T
    for j in range(n):
        out[6 * n + 6 + j, lay.ratio(j)] = 1.0
        out[7 * n + 6 + j, lay.pitch(j)] = 1.0
    for i in range(lay.k):
        out[8 * n + 6 + 3 * i:8 * n + 9 + 3 * i, lay.target(i)] = np.eye(3) / (
            big_l if scaled else 1.0)
    if scaled:
        out[:6 * n + 6].reshape(n + 1, 6, -1)[:, :3] /= big_l
    return out


def _extras(lay: Layout, ratios: NDArray[np.bool_], pitches: NDArray[np.bool_]) -> Array:
    cols = [lay.ratio(j) for j in np.flatnonzero(ratios).tolist()]
    cols += [lay.pitch(j) for j in np.flatnonzero(pitches).tolist()]
    out = np.zeros((lay.size, len(cols)))
    out[cols, np.arange(len(cols))] = 1.0
    return out


def _end_columns(lay: Layout, points: bool) -> Array:
    """The tool's I₆ for full poses; for target positions, each target's I₃ instead
    (a change of the tool frame is then a change of every target, so it is absorbed)."""
    if points:
        out = np.zeros((lay.size, 3 * lay.k))
        out[9 * lay.n + 6:, :] = np.eye(3 * lay.k)
        return out
    out = np.zeros((lay.size, 6))
    out[lay.tool] = np.eye(6)
    return out


def free_basis(chain: Chain, ratios: NDArray[np.bool_], pitches: NDArray[np.bool_], *,
               points: bool = False) -> ErrorBasis:
    """Free method: block-diagonal complements, the tool's I₆ (or the targets' for
    position-only data), ratios and pitches."""
    lay, n = Layout.of(chain), chain.n
    geo = np.zeros((n, 6, n, 4))
    blocks = free_blocks(chain.twists, chain.prismatic)
    geo[np.arange(n), :, np.arange(n), :] = blocks
    kept = np.arange(4) < free_widths(chain.prismatic)[:, None]  # (n, 4)
    geo = geo.reshape(6 * n, 4 * n)[:, kept.ravel()]
    rest = _fixed_columns(lay, ratios.tobytes(), pitches.tobytes(), points)
    out = np.zeros((lay.size, geo.shape[1] + rest.shape[1]))
    out[:6 * n, :geo.shape[1]] = geo
    out[:, geo.shape[1]:] = rest
    return ErrorBasis(out, "free", blocks=blocks)


def still_complementary(basis: ErrorBasis, chain: Chain, tol: float = 0.5) -> bool:
    """Whether a free basis computed at another chain still complements ker(I − Ad)
    at ``chain``: every joint's kernel directions ([ω; 0] and the unit [v₀; ω], or
    [0; v] for a prismatic joint; orthogonal to each other) keep less than ``tol`` of
    their length inside the joint's block, so the block and the new kernel still span
    R⁶ (the principal angles stay above acos(√2 tol)).

    Any complement parametrises the same model changes, since the Jacobian vanishes on
    the kernel (eq. 7); a kept basis saves recomputing it at every iteration."""
    if basis.blocks is None or basis.blocks.shape[0] != chain.n:
        return False
    twists, prismatic = chain.twists, chain.prismatic
    w, v = twists[:, 3:], twists[:, :3]
    kernel = np.zeros((chain.n, 2, 6))  # the two directions as rows
    kernel[:, 0, :3] = w
    kernel[:, 1, :3] = v - se3.dot(w, v)[:, None] * w
    kernel[:, 1, 3:] = w
    if prismatic.any():
        kernel[prismatic] = 0.0
        kernel[prismatic, :, 3:] = v[prismatic, None]  # [0; v], twice
    inside = kernel @ basis.blocks  # (n, 2, 4)
    # |Bᵀk|² < tol² |k|² for each kernel direction
    return bool((se3.dot(inside, inside) < tol * tol * se3.dot(kernel, kernel)).all())


@functools.lru_cache(maxsize=64)
def _fixed_columns(lay: Layout, ratios: bytes, pitches: bytes, points: bool) -> Array:
    """The columns that do not depend on the geometry: tool (or targets), calibrated
    ratios and pitches. Cached per layout and masks (read-only)."""
    out = np.hstack([_end_columns(lay, points),
                     _extras(lay, np.frombuffer(ratios, dtype=bool),
                             np.frombuffer(pitches, dtype=bool))])
    out.flags.writeable = False
    return out


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            i = self.parent[i]
        return i

    def union(self, i: int, j: int) -> None:
        self.parent[self.find(j)] = self.find(i)


def compose_constrained(chain: Chain, rel: Relations, ratios: NDArray[np.bool_],
                        pitches: NDArray[np.bool_], *, points: bool = False) -> Array:
    """The paper-style composed columns (before pruning), eqs. (25)–(32), (47)."""
    n, lay = chain.n, Layout.of(chain)
    big_l = chain_scale(chain)
    rot_groups = _UnionFind(n)
    for i, j in rel.perpendicular + rel.parallel:
        rot_groups.union(i, j)
    centre = axis_points(chain)
    trans_group = list(range(n))
    for gi, (members, p) in enumerate(zip(rel.intersecting, intersection_points(chain, rel),
                                          strict=True)):
        for k in members:
            centre[k] = p
            trans_group[k] = n + gi  # shared translation of the group
    # a rotation e of a group about each member's centre c: δη = [c × e; e]
    rotation = np.zeros((n, 6, 3))
    rotation[:, :3] = se3.skew(centre)  # c × e = ĉ e
    rotation[:, 3:] = np.eye(3)
    translation = np.zeros((n, 6, 3))
    translation[:, :3] = big_l * np.eye(3)

    def group_columns(groups: list[int], motion: Array) -> Array:
        """Three columns per group: every member moves by the same rigid motion."""
        keys = sorted(set(groups))
        out = np.zeros((lay.size, 3 * len(keys)))
        for k, key in enumerate(groups):
            g = keys.index(key)
            out[lay.eta(k), 3 * g:3 * g + 3] = motion[k]
        return out

    offsets = np.zeros((lay.size, len(rel.perpendicular)))
    for c, (i, _) in enumerate(rel.perpendicular):  # eq. (29): the proximal joint's offset
        offsets[lay.offset(i), c] = 1.0
    return np.hstack([group_columns([rot_groups.find(k) for k in range(n)], rotation),
                      group_columns(trans_group, translation), offsets,
                      _end_columns(lay, points), _extras(lay, ratios, pitches)])


def _range(m: Array) -> Array:
    """Right singular vectors spanning the row space of m (deterministic order)."""
    _, s, vt = np.linalg.svd(m, full_matrices=False)
    keep = s > _RANK_TOL * max(s.max(initial=0.0), 1e-300)
    return vt[keep].T


def _null(m: Array, size: int, scale: float) -> Array:
    """Orthonormal basis of the null space of m (size columns); singular values below
    _RANK_TOL · scale count as zero (an absolute scale: m may be all round-off)."""
    if m.shape[0] == 0:
        return np.eye(size)
    _, s, vt = np.linalg.svd(m, full_matrices=True)
    rank = int(np.sum(s > _RANK_TOL * scale))
    return vt[rank:].T


def tangent_restriction(chain: Chain, rel: Relations, basis: Array) -> Array:
    """The combinations of ``basis`` that keep every relation to first order."""
    n = chain.n
    big_l = chain_scale(chain)
    _, cx, cp = residual_and_jacobian(chain, rel, intersection_points(chain, rel))
    angle_rows = len(rel.perpendicular) + 3 * len(rel.parallel)
    cx, cp = cx.copy(), cp.copy()
    cx[angle_rows:] /= big_l
    dmap = change_map(chain, scaled=False)[:6 * n]
    moved = dmap @ basis
    lhs = np.hstack([cx @ moved, cp])
    scale = max(np.linalg.norm(cx, 2) * max(np.linalg.norm(moved, 2), 1.0), 1.0)
    null = _null(lhs, lhs.shape[1], scale)[:basis.shape[1]]
    return basis @ _range(null.T)


@dataclass(frozen=True)
class Tangent:
    """The relations linearised at a chain in the coordinates x of a free basis B
    (p_full = B x), with the change δp of the intersection points eliminated.

    To first order the relations' residual becomes c + G x + P δp (rows of length
    dimension divided by L). With Q an orthonormal basis of the residuals no shift of
    the points can absorb (the complement of range P) and QᵀG = U S Vᵀ, the first-order
    conditions on x are Vᵀx = 0: the null space N of Vᵀ spans the tangent space of the
    relations, and B N is the constrained error basis in closed form, what
    ``tangent_restriction`` finds for the free basis. The composed basis spans the same
    space whenever the composition succeeds; this one costs one small SVD."""

    free: Array  # B (Layout.size, p)
    gx: Array  # G (r, p)
    point_inverse: Array  # P⁺ (3g, r): the points' change δp = −P⁺(c + G x)
    violation_map: Array  # S⁻¹UᵀQQᵀ (k, r): Vᵀx = −S⁻¹UᵀQQᵀc cancels a violation c
    rows: Array  # V (p, k)
    null: Array  # N (p, t)
    angle_rows: int  # the first rows (perpendicular, parallel) are angles
    length: float  # L

    @staticmethod
    def at(chain: Chain, rel: Relations, free: Array, points: Array,
           rank: int | None = None) -> Tangent:
        """At ``chain`` with intersection points ``points``, in the coordinates of the
        free basis ``free`` (no offset columns: its twist changes are −ad(ξₖ) δηₖ, eq. 7).

        ``rank``: the number of independent relations, counted on them
        (``relation_count``). Off them, rows that are redundant on them (ωₖ·(vₖ − p × ωₖ)
        is the pitch, kept by every step) gain singular values of the size of the
        violation: counted as relations, they would make the retraction divide by it."""
        n = chain.n
        big_l = chain_scale(chain)
        angle_rows = len(rel.perpendicular) + 3 * len(rel.parallel)
        cx, cp = relation_jacobian(chain, rel, points)
        moved = -se3.ad(chain.twists) @ free[:6 * n].reshape(n, 6, -1)
        gx = cx @ moved.reshape(6 * n, -1)
        gx[angle_rows:] /= big_l
        cp = cp / big_l
        # QQᵀ = I − P P⁺, the projector onto the residuals the points cannot absorb
        point_inverse = np.linalg.solve(cp.T @ cp, cp.T) if cp.shape[1] else cp.T
        rest = np.eye(gx.shape[0]) - cp @ point_inverse
        u, s, vt = np.linalg.svd(rest @ gx, full_matrices=True)
        if rank is None:
            rank = int(np.sum(s > _RANK_TOL * max(s.max(initial=0.0), 1.0)))
        violation_map = (u[:, :rank] / s[:rank]).T @ rest
        return Tangent(free, gx, point_inverse, violation_map, vt[:rank].T, vt[rank:].T,
                       angle_rows, big_l)

    @property
    def size(self) -> int:
        """Dimension of the tangent space: the constrained method's parameters."""
        return int(self.null.shape[1])

    @property
    def rank(self) -> int:
        """The number of independent relations."""
        return int(self.rows.shape[1])

    def scaled(self, residual: Array) -> Array:
        """A residual of the relations with its length rows divided by L."""
        out = residual.copy()
        out[self.angle_rows:] /= self.length
        return out

    def basis(self) -> ErrorBasis:
        """B N, the constrained error basis in the full layout."""
        return ErrorBasis(self.free @ self.null, "constrained", composed=False)


def relation_count(chain: Chain, rel: Relations) -> int:
    """The number of independent relations at ``chain``, which satisfies them: the rank
    of their linearisation with the intersection points eliminated (``Tangent``). A
    property of the geometry, cached by it (a Monte Carlo study or a robust fit counts
    once per nominal model)."""
    return _relation_count(rel, chain.twists.tobytes(), chain.prismatic.tobytes())


@functools.lru_cache(maxsize=64)
def _relation_count(rel: Relations, twists_bytes: bytes, prismatic_bytes: bytes) -> int:
    twists = np.frombuffer(twists_bytes).reshape(-1, 6)
    n = twists.shape[0]
    chain = Chain(twists, np.eye(4), np.ones(n), np.zeros(n), np.full(n, -1),
                  np.frombuffer(prismatic_bytes, dtype=bool))
    # any coordinates of the twists' changes will do: the kernel directions move none
    return Tangent.at(chain, rel, np.eye(6 * n), intersection_points(chain, rel)).rank


def constrained_basis(chain: Chain, rel: Relations, ratios: NDArray[np.bool_],
                      pitches: NDArray[np.bool_], *, points: bool = False,
                      expected: int | None = None) -> ErrorBasis:
    """Constrained method: the composed basis, pruned, checked against the tangent
    space of the relations (the free basis restricted to first-order feasibility).

    ``expected``: the tangent dimension found by an earlier check of the same model;
    a composition of that size is then taken without computing the tangent again."""
    composed = compose_constrained(chain, rel, ratios, pitches, points=points)
    composed = composed @ _range(change_map(chain) @ composed)
    composed = tangent_restriction(chain, rel, composed)
    if expected is not None and composed.shape[1] == expected:
        return ErrorBasis(composed, "constrained", composed=True)
    tangent = tangent_restriction(chain, rel,
                                  free_basis(chain, ratios, pitches, points=points).matrix)
    if composed.shape[1] == tangent.shape[1]:
        return ErrorBasis(composed, "constrained", composed=True)
    return ErrorBasis(tangent, "constrained", composed=False)


def reduced_basis(chain: Chain, method: str, *, points: bool = False) -> ErrorBasis:
    """The smaller models (``core.fit.spec``): ``frames`` is a change of the measurement
    frame, one δη common to every factor and the tool (Σₖ Qₖ + Q_Γ = I by eq. (7): the
    spatial error itself), and of the tool frame, δη_Γ (for target positions each
    target's δt instead, which absorbs it); ``offsets`` adds the coordinate offset δqₖ
    (eq. 2c) of every joint whose offset those frames do not already span (the first
    joint's is a change of the measurement frame, the last one's of the tool, and a
    special geometry can absorb more: :func:`independent_offsets`)."""
    lay = Layout.of(chain)
    common = np.zeros((lay.size, 6))
    common[:6 * lay.n + 6] = np.tile(np.eye(6), (lay.n + 1, 1))
    cols = [common, _end_columns(lay, points)]
    if method == "offsets":
        joints = independent_offsets(chain)
        offsets = np.zeros((lay.size, len(joints)))
        offsets[[lay.offset(k) for k in joints], np.arange(len(joints))] = 1.0
        cols.append(offsets)
    return ErrorBasis(np.hstack(cols), method)


def independent_offsets(chain: Chain, poses: int = 0) -> list[int]:
    """The joints whose offset column is independent of the frames' and of the offsets
    before it, judged on the calibration Jacobian at fixed, seeded joint values that
    sweep every joint (a property of the geometry, not of any sample set)."""
    lay = Layout.of(chain)
    rng = np.random.default_rng(0)
    m = poses or 4 * chain.n + 8
    theta = rng.uniform(-np.pi, np.pi, (m, chain.n))
    theta[:, chain.prismatic] *= chain_scale(chain) / np.pi
    full = np.zeros((lay.size, 12 + chain.n))
    full[:6 * lay.n + 6, :6] = np.tile(np.eye(6), (lay.n + 1, 1))
    full[lay.tool, 6:12] = np.eye(6)
    full[[lay.offset(k) for k in range(chain.n)], 12 + np.arange(chain.n)] = 1.0
    plain = chain if chain.compliance is None else replace(chain, compliance=None)
    a = jacobian_times(plain, theta, full).reshape(-1, full.shape[1])
    a = a / np.maximum(np.linalg.norm(a, axis=0), 1e-300)
    kept: list[int] = []
    for k in range(chain.n):
        cols = a[:, [*range(12), *(12 + j for j in kept), 12 + k]]
        sv = np.linalg.svd(cols, compute_uv=False)
        if sv[-1] > 1e-6 * sv[0]:
            kept.append(k)
    return kept
