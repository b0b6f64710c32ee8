"""SE(3) maths with twists ordered [v; ω], as in the paper (eq. 1, 2a).

Every function is batched: leading dimensions are sample dimensions. The exponential
and logarithm lean on ``scipy.spatial.transform`` for the rotation part (robust near
θ = 0 and θ = π) and add the translational coupling V(ω) and its inverse, with series
expansions where the closed forms lose precision.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]

_SMALL = 1e-3  # below this rotation angle, series expansions replace the closed forms


def cross(a: ArrayLike, b: ArrayLike) -> Array:
    """a × b over the last axis (…, 3); a lean np.cross for the hot paths."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def skew(w: ArrayLike) -> Array:
    """(…, 3) → (…, 3, 3) skew-symmetric matrices, so that skew(a) @ b = a × b."""
    w = np.asarray(w, dtype=float)
    out = np.zeros((*w.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def unskew(m: ArrayLike) -> Array:
    """(…, 3, 3) → (…, 3): the vector of the skew-symmetric part."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]], axis=-1)


def hat(xi: ArrayLike) -> Array:
    """Twist (…, 6) [v; ω] → (…, 4, 4) element of se(3)."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = skew(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee(m: ArrayLike) -> Array:
    """(…, 4, 4) element of se(3) → twist (…, 6) [v; ω] (the ∨ of eq. 5)."""
    m = np.asarray(m, dtype=float)
    return np.concatenate([m[..., :3, 3], unskew(m[..., :3, :3])], axis=-1)


def _v_coefficients(theta: Array) -> tuple[Array, Array]:
    """a = (1 − cos θ)/θ², b = (θ − sin θ)/θ³ of V = I + a ω̂ + b ω̂² (exact near 0)."""
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - np.cos(t)) / (t * t))
    b = np.where(small, 1 / 6 - t2 / 120 + t2 * t2 / 5040, (t - np.sin(t)) / (t * t * t))
    return a, b


def exp(xi: ArrayLike) -> Array:
    """Exponential map, twist (…, 6) [v; ω] (rotation angle |ω|) → (…, 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    v, w = xi[..., :3], xi[..., 3:]
    flat_w = w.reshape(-1, 3)
    rot = Rotation.from_rotvec(flat_w).as_matrix().reshape((*w.shape[:-1], 3, 3))
    a, b = _v_coefficients(np.linalg.norm(w, axis=-1))
    wv = cross(w, v)
    p = v + a[..., None] * wv + b[..., None] * cross(w, wv)
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def log(g: ArrayLike) -> Array:
    """Logarithm, (…, 4, 4) → twist (…, 6) [v; ω] with |ω| ≤ π.

    The rotation vector comes from scipy (robust at θ = π); the translation uses
    V⁻¹ = I − ½ ω̂ + c ω̂² with c = (1 − (θ/2) cot(θ/2)) / θ², which stays finite at π.
    """
    g = np.asarray(g, dtype=float)
    rot = g[..., :3, :3].reshape(-1, 3, 3)
    w = Rotation.from_matrix(rot, assume_valid=True).as_rotvec().reshape((*g.shape[:-2], 3))
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    half = 0.5 * t
    t2 = theta * theta
    c = np.where(small, 1 / 12 + t2 / 720 + t2 * t2 / 30240,
                 (1 - half * np.cos(half) / np.sin(half)) / (t * t))
    p = g[..., :3, 3]
    wp = cross(w, p)
    v = p - 0.5 * wp + c[..., None] * cross(w, wp)
    return np.concatenate([v, w], axis=-1)


def inverse(g: ArrayLike) -> Array:
    """Inverse of rigid transforms (…, 4, 4), exact (no general matrix inverse)."""
    g = np.asarray(g, dtype=float)
    rt = np.swapaxes(g[..., :3, :3], -1, -2)
    out = np.zeros_like(g)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, g[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint(g: ArrayLike) -> Array:
    """Adjoint map Ad_g (…, 6, 6) for twists [v; ω]: [[R, p̂R], [0, R]]."""
    g = np.asarray(g, dtype=float)
    rot, p = g[..., :3, :3], g[..., :3, 3]
    out = np.zeros((*g.shape[:-2], 6, 6))
    out[..., :3, :3] = rot
    out[..., 3:, 3:] = rot
    out[..., :3, 3:] = skew(p) @ rot
    return out


def ad(xi: ArrayLike) -> Array:
    """Small adjoint ad_ξ (…, 6, 6): d/dε Ad_{exp(εξ)} at ε = 0, [[ω̂, v̂], [0, ω̂]]."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros((*xi.shape[:-1], 6, 6))
    w_hat = skew(xi[..., 3:])
    out[..., :3, :3] = w_hat
    out[..., 3:, 3:] = w_hat
    out[..., :3, 3:] = skew(xi[..., :3])
    return out


def from_pose(position: ArrayLike, quaternion_xyzw: ArrayLike) -> Array:
    """Positions (…, 3) and unit quaternions (…, 4, scalar last) → (…, 4, 4)."""
    position = np.asarray(position, dtype=float)
    q = np.asarray(quaternion_xyzw, dtype=float)
    rot = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape((*q.shape[:-1], 3, 3))
    out = np.zeros((*position.shape[:-1], 4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = position
    out[..., 3, 3] = 1.0
    return out


def to_pose(g: ArrayLike) -> tuple[Array, Array]:
    """(…, 4, 4) → positions (…, 3) and quaternions (…, 4, scalar last, qw ≥ 0)."""
    g = np.asarray(g, dtype=float)
    q = Rotation.from_matrix(g[..., :3, :3].reshape(-1, 3, 3)).as_quat(canonical=True)
    return g[..., :3, 3].copy(), q.reshape((*g.shape[:-2], 4))
