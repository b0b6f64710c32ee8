"""SE(3) maths with twists ordered [v; ω], as in the paper (eq. 1, 2a).

Every function is batched: leading dimensions are sample dimensions, and each is a few
array operations, since the identification calls them on small batches where numpy's
per-call cost dominates. hat, ad and skew are one product with constant generators.
exp is I + ξ̂ + b ξ̂² + c ξ̂³ in forms that keep machine precision near θ = 0. log takes
θ = atan2(sin θ, cos θ) and the axis from the skew part, or from
``scipy.spatial.transform`` within 0.45 rad of π, where the skew part loses it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.compat import rotation_from_matrix, vecdot

Array = NDArray[np.float64]

_TINY = 1e-300  # guards sin(x)/x against 0/0; sin(x) = x exactly there


def cross(a: ArrayLike, b: ArrayLike) -> Array:
    """a × b over the last axis (…, 3); a lean np.cross for the hot paths."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


# a·b over the last axis (numpy's vecdot, or its numpy 1.26 fallback: core.compat)
dot: Callable[[ArrayLike, ArrayLike], Array] = vecdot


def _generators() -> tuple[Array, Array, Array]:
    """Constant maps of the linear operators: ω → ω̂ (3, 9), ξ → ξ̂ (6, 16) and
    ξ → ad_ξ (6, 36), so that each is one matrix product over a batch."""
    skew = np.zeros((3, 3, 3))
    for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):
        skew[i, k, j], skew[i, j, k] = 1.0, -1.0
    hat = np.zeros((6, 4, 4))
    hat[:3, :3, 3] = np.eye(3)
    hat[3:, :3, :3] = skew
    ad = np.zeros((6, 6, 6))
    ad[3:, :3, :3] = ad[3:, 3:, 3:] = ad[:3, :3, 3:] = skew
    return skew.reshape(3, 9), hat.reshape(6, 16), ad.reshape(6, 36)


_SKEW, _HAT, _AD = _generators()
_EYE4 = np.eye(4)
# flattened R (9) → [vee of its skew part (3); tr R / 2]: the axis-angle parts in one product
_ANGLE = np.zeros((9, 4))
for _i, (_a, _b) in enumerate(((7, 5), (2, 6), (3, 1))):
    _ANGLE[_a, _i], _ANGLE[_b, _i] = 0.5, -0.5
_ANGLE[[0, 4, 8], 3] = 0.5
# the same map read off a flattened 4×4 transform: entry (i, j) is 4i + j there
_ANGLE_G = np.zeros((16, 4))
_ANGLE_G[[4 * i + j for i in range(3) for j in range(3)]] = _ANGLE
_VEE = np.array([3, 7, 11, 9, 2, 4])  # [v; ω] entries of a flattened 4×4 ξ̂


def skew(w: ArrayLike) -> Array:
    """(…, 3) → (…, 3, 3) skew-symmetric matrices, so that skew(a) @ b = a × b."""
    w = np.asarray(w, dtype=float)
    return (w @ _SKEW).reshape(*w.shape[:-1], 3, 3)


def hat(xi: ArrayLike) -> Array:
    """Twist (…, 6) [v; ω] → (…, 4, 4) element of se(3)."""
    xi = np.asarray(xi, dtype=float)
    return (xi @ _HAT).reshape(*xi.shape[:-1], 4, 4)


def vee(m: ArrayLike) -> Array:
    """(…, 4, 4) element of se(3) → twist (…, 6) [v; ω] (the ∨ of eq. 5)."""
    m = np.asarray(m, dtype=float)
    return m.reshape(*m.shape[:-2], 16)[..., _VEE]


def twist_axis(xi: ArrayLike, prismatic: ArrayLike) -> tuple[Array, Array]:
    """The axes of joint twists ξ = [v; ω] (…, 6): unit directions (…, 3) and the axis
    points nearest the origin (…, 3), NaN where ``prismatic`` (…,), whose axis is a
    direction only.

    A revolute joint about ω through q has ξ = [−ω × q; ω] and a helical one of pitch h
    ξ = [−ω × q + hω; ω] (eq. 44), so ω × v / |ω|² = q − (q·ω̂) ω̂ for both: the pitch
    term drops out of the cross product and what is left is the foot of the normal from
    the origin, whichever point q of the axis the twist was built from. A prismatic
    joint ξ = [v; 0] (eq. 44's ξ_t) moves along v. ω and v need not be unit."""
    xi = np.asarray(xi, dtype=float)
    prismatic = np.asarray(prismatic, dtype=bool)[..., None]
    v, w = xi[..., :3], xi[..., 3:]
    axis = np.where(prismatic, v, w)
    norm = np.sqrt(dot(axis, axis))[..., None]
    unit = axis / norm
    # ω̂ × v / |ω| = ω × v / |ω|²; a prismatic row's |v| stands in for |ω| = 0 (no 0/0)
    point = np.where(prismatic, np.nan, cross(unit, v) / norm)
    return unit, point


def foot_on_axis(point: ArrayLike, unit: ArrayLike, p: ArrayLike) -> Array:
    """The foot of the normal from ``p`` (…, 3) onto the axis through ``point`` along the
    unit direction ``unit``: the axis point nearest ``p`` (where a joint frame is put
    so that the frame moves least)."""
    point, unit, p = (np.asarray(a, dtype=float) for a in (point, unit, p))
    return point + dot(p - point, unit)[..., None] * unit


def frame_on_axis(unit: ArrayLike, point: ArrayLike, reference: ArrayLike) -> Array:
    """A frame (4, 4) with z along the axis (``unit`` through ``point``) at the axis point
    nearest ``reference``'s origin, x ``reference``'s x made normal to the axis (its y
    where x is along the axis): the joint frame nearest a given one, as URDF-style
    kinematics files want one per joint."""
    unit, reference = np.asarray(unit, dtype=float), np.asarray(reference, dtype=float)
    x = reference[:3, 0] - dot(reference[:3, 0], unit) * unit
    if np.linalg.norm(x) < 1e-6:
        x = reference[:3, 1] - dot(reference[:3, 1], unit) * unit
    x = x / np.linalg.norm(x)
    g = np.eye(4)
    g[:3, 0], g[:3, 1], g[:3, 2] = x, cross(unit, x), unit
    g[:3, 3] = foot_on_axis(point, unit, reference[:3, 3])
    return g


def _exp_coefficients(theta: Array) -> tuple[Array, Array]:
    """b = (1 − cos θ)/θ² = ½ (sin(θ/2) / (θ/2))² and c = (θ − sin θ)/θ³.

    b multiplies ξ̂², whose translation ω̂v is only first order in θ, so it is taken in
    the half-angle form, which has no cancellation. c multiplies ξ̂³ (second order in
    θ), so the rounding of θ − sin θ stays at machine precision there; below 1e-8 rad,
    where the form turns 0/0, its term is below round-off anyway."""
    half = 0.5 * np.maximum(theta, _TINY)
    t = np.maximum(theta, 1e-8)
    return 0.5 * (np.sin(half) / half) ** 2, (t - np.sin(t)) / (t * t * t)


def exp(xi: ArrayLike) -> Array:
    """Exponential map, twist (…, 6) [v; ω] (rotation angle θ = |ω|) → (…, 4, 4):
    exp(ξ̂) = I + ξ̂ + b ξ̂² + c ξ̂³, since ξ̂⁴ = −θ² ξ̂² (exact for any angle)."""
    xi = np.asarray(xi, dtype=float)
    x = hat(xi)
    x2 = x @ x
    w = xi[..., 3:]
    b, c = _exp_coefficients(np.sqrt(dot(w, w)))
    out = x + x2 @ (b[..., None, None] * _EYE4 + c[..., None, None] * x)
    out += _EYE4
    return out


def _angle_parts(m: Array) -> tuple[Array, Array, Array]:
    """u = vee of the skew part (sin θ · axis), |u| = sin θ and cos θ of rotations
    (…, 3, 3), or of the rotation blocks of transforms (…, 4, 4) read in place."""
    k = m.shape[-1]
    parts = m.reshape(*m.shape[:-2], k * k) @ (_ANGLE if k == 3 else _ANGLE_G)
    u = parts[..., :3]
    return u, np.sqrt(dot(u, u)), parts[..., 3] - 0.5


def rotation_angle(rot: ArrayLike) -> Array:
    """Rotation angles θ ∈ [0, π] of matrices (…, 3, 3), atan2(sin θ, cos θ): exact
    near 0 and near π."""
    _, s, c = _angle_parts(np.asarray(rot, dtype=float))
    return np.arctan2(s, c)


def quaternion_angle(q: ArrayLike, q_ref: ArrayLike) -> Array:
    """Rotation angles θ ∈ [0, π] from unit quaternions ``q_ref`` to ``q`` (…, 4, scalar
    last): :func:`rotation_angle` of R(q_ref)ᵀ R(q) without building the matrices, as
    2 atan2(|r_xyz|, |r_w|) of the relative quaternion r = q_ref* ⊗ q (exact near 0 and
    near π; the sign of either quaternion does not matter)."""
    q = np.asarray(q, dtype=float)
    r = np.asarray(q_ref, dtype=float)
    rel_v = r[..., 3:] * q[..., :3] - q[..., 3:] * r[..., :3] - cross(r[..., :3], q[..., :3])
    return 2.0 * np.arctan2(np.sqrt(dot(rel_v, rel_v)), np.abs(dot(q, r)))


def _rotation_log(rot: Array) -> tuple[Array, Array]:
    """Rotation vectors (…, 3) and angles θ ∈ [0, π] (…,) of rotation matrices (…, 3, 3)
    or of the rotation blocks of transforms (…, 4, 4).

    θ = atan2(|u|, (tr R − 1)/2) with u = vee of the skew part (= sin θ · axis) is exact
    near 0; within about 0.45 rad of π the axis is taken from scipy (quaternion-based)
    instead, where u loses it."""
    u, s, c = _angle_parts(rot)
    theta = np.arctan2(s, c)
    w = u * (theta / np.maximum(s, _TINY))[..., None]  # u = 0 where s = 0
    near_pi = c < -0.9
    if near_pi.any():
        w[near_pi] = rotation_from_matrix(rot[near_pi, :3, :3]).as_rotvec()  # scipy.spatial
    return w, theta


def log_rt(rot: ArrayLike, p: ArrayLike) -> Array:
    """Logarithm of the transforms with rotations ``rot`` (…, 3, 3) and translations
    ``p`` (…, 3) → twists (…, 6) [v; ω] with |ω| ≤ π.

    The translation uses V⁻¹ = I − ½ ω̂ + c ω̂² with c = (1 − (θ/2) cot(θ/2)) / θ²,
    which stays finite at π. Near 0 its cancellation costs relative precision in c
    only, and c multiplies ω̂², so the translation keeps machine precision; below 1e-8
    rad, where the form turns 0/0, the term is below round-off anyway.
    """
    return _log(np.asarray(rot, dtype=float), np.asarray(p, dtype=float))


def log(g: ArrayLike) -> Array:
    """Logarithm, (…, 4, 4) → twist (…, 6) [v; ω] with |ω| ≤ π (see ``log_rt``)."""
    g = np.asarray(g, dtype=float)
    return _log(g, g[..., :3, 3])


def _log(m: Array, p: Array) -> Array:
    """``log_rt`` of the rotations (or transforms, rotation block read in place) ``m``."""
    w, theta = _rotation_log(m)
    half = 0.5 * np.maximum(theta, 1e-8)
    c = (1 - half / np.tan(half)) / (4 * half * half)
    w_hat = skew(w)
    wp = np.einsum("...ij,...j->...i", w_hat, p)  # ω × p
    v = p - 0.5 * wp + c[..., None] * np.einsum("...ij,...j->...i", w_hat, wp)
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
    return (xi @ _AD).reshape(*xi.shape[:-1], 6, 6)


def rotation_from_quaternion(q: ArrayLike, *, normalise: bool = True) -> Array:
    """Rotation matrices (…, 3, 3) of quaternions (…, 4, scalar last), normalised here
    unless ``normalise`` is False (quaternions of unit norm to rounding, e.g. of
    :func:`quaternion_mean`, used as they are).

    The formulas of ``scipy.spatial.transform.Rotation.from_quat(q).as_matrix()`` (with
    ``normalise=False``: of a Rotation's own quaternion, as ``Rotation.mean()`` keeps it),
    to the last bit, without importing scipy.spatial: that import alone takes longer than
    the rest of reading a model or a samples file (benchmarks/STARTUP.md)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    if normalise:
        norm = np.sqrt(((x * x + y * y) + z * z) + w * w)
        if np.any(norm == 0):
            raise ValueError("Found zero norm quaternions in `quat`.")
        x, y, z, w = x / norm, y / norm, z / norm, w / norm
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    out = np.stack([x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
                    2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
                    2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2], axis=-1)
    return out.reshape(*q.shape[:-1], 3, 3)


def quaternion_from_rotation(rot: ArrayLike, canonical: bool = True) -> Array:
    """Unit quaternions (…, 4, scalar last) of rotation matrices (…, 3, 3); with
    ``canonical`` the one with w ≥ 0 (then the first non-zero of x, y, z positive).

    Markley's method as in ``Rotation.from_matrix(rot).as_quat(canonical)``, to the last
    bit. Matrices with det ≤ 0 (a reflection, a null frame) are refused, as newer scipy
    does (1.11 returns a quaternion for them); others off SO(3) (scipy's test: R Rᵀ not
    within 1e-12 of I) go to scipy, which orthogonalises them."""
    m = np.asarray(rot, dtype=float)
    det = np.linalg.det(m)
    if not (det > 0).all():
        i = int(np.flatnonzero(~(np.ravel(det) > 0))[0])
        raise ValueError(f"non-positive determinant (left-handed or null frame) of rotation "
                         f"matrix {i}: {m.reshape(-1, 3, 3)[i].tolist()}")
    gram = m @ np.swapaxes(m, -1, -2)
    if not np.isclose(gram, np.eye(3), atol=1e-12).all():
        from scipy.spatial.transform import Rotation

        flat = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(canonical=canonical)
        return flat.reshape(*m.shape[:-2], 4)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    choice = np.argmax(np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], trace], axis=-1),
                       axis=-1)
    q = np.empty((*m.shape[:-2], 4))
    for i in range(3):  # the largest diagonal element: the largest of x, y, z
        j, k = (i + 1) % 3, (i + 2) % 3
        sel, mi = choice == i, m[choice == i]
        q[sel, i] = 1 - trace[sel] + 2 * mi[:, i, i]
        q[sel, j] = mi[:, j, i] + mi[:, i, j]
        q[sel, k] = mi[:, k, i] + mi[:, i, k]
        q[sel, 3] = mi[:, k, j] - mi[:, j, k]
    sel, mi = choice == 3, m[choice == 3]  # the trace: w the largest
    q[sel, 0] = mi[:, 2, 1] - mi[:, 1, 2]
    q[sel, 1] = mi[:, 0, 2] - mi[:, 2, 0]
    q[sel, 2] = mi[:, 1, 0] - mi[:, 0, 1]
    q[sel, 3] = 1 + trace[sel]
    q /= np.sqrt(((q[..., 0] * q[..., 0] + q[..., 1] * q[..., 1]) + q[..., 2] * q[..., 2])
                 + q[..., 3] * q[..., 3])[..., None]
    if canonical:
        x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        flip = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
        q[flip] *= -1
    return q


def quaternion_mean(q: ArrayLike) -> Array:
    """The chordal L2 mean of orientations given as quaternions (m, 4, scalar last, either
    sign, normalised here): the unit quaternion (4,) of the rotation M minimising
    Σ ‖R(q_i) − M‖²_F (Hartley et al., "Rotation Averaging", 2013), the eigenvector of the
    largest eigenvalue of Σ q_i q_iᵀ (Markley's method; its sign is arbitrary), of unit
    norm to rounding as ``eigh`` gives it.

    What ``Rotation.from_quat(q).mean().as_quat()`` computes, without importing
    scipy.spatial (benchmarks/STARTUP.md); its matrix is
    ``rotation_from_quaternion(mean, normalise=False)`` (the test compares both)."""
    q = np.asarray(q, dtype=float)
    q = q / np.sqrt(dot(q, q))[..., None]
    _, vectors = np.linalg.eigh(q.T @ q)
    return vectors[:, -1]


def from_pose(position: ArrayLike, quaternion_xyzw: ArrayLike) -> Array:
    """Positions (…, 3) and unit quaternions (…, 4, scalar last) → (…, 4, 4)."""
    position = np.asarray(position, dtype=float)
    out = np.zeros((*position.shape[:-1], 4, 4))
    out[..., :3, :3] = rotation_from_quaternion(quaternion_xyzw)
    out[..., :3, 3] = position
    out[..., 3, 3] = 1.0
    return out


def to_pose(g: ArrayLike) -> tuple[Array, Array]:
    """(…, 4, 4) → positions (…, 3) and quaternions (…, 4, scalar last, qw ≥ 0)."""
    g = np.asarray(g, dtype=float)
    return g[..., :3, 3].copy(), quaternion_from_rotation(g[..., :3, :3])


def rpy(rot: ArrayLike) -> Array:
    """URDF roll-pitch-yaw (…, 3) of rotations (…, 3, 3), R = Rz(yaw) Ry(pitch) Rx(roll),
    pitch in [−π/2, π/2], exact to round-off at and near gimbal lock.

    yaw is read from the first column (taken 0 where that column lies along z to within
    1e-14, pitch ±π/2, where yaw and roll are not separable: the rotation is then rebuilt
    to that size); roll and pitch are then
    read from Rz(yaw)ᵀ R = Ry(pitch) Rx(roll), whose second row is [0, cos r, −sin r]
    whatever the pitch, so the three angles rebuild R to round-off even where yaw is
    ill-conditioned (no warning, unlike scipy's ``as_euler`` there)."""
    r = np.asarray(rot, dtype=float)
    c0 = np.hypot(r[..., 0, 0], r[..., 1, 0])
    yaw = np.where(c0 > 1e-14, np.arctan2(r[..., 1, 0], r[..., 0, 0]), 0.0)
    cy, sy = np.cos(yaw), np.sin(yaw)
    # rows of M = Rz(yaw)ᵀ R: M[0] = cy r0 + sy r1, M[1] = −sy r0 + cy r1, M[2] = r2
    m0 = cy[..., None] * r[..., 0, :] + sy[..., None] * r[..., 1, :]
    m1 = -sy[..., None] * r[..., 0, :] + cy[..., None] * r[..., 1, :]
    roll = np.arctan2(-m1[..., 2], m1[..., 1])
    pitch = np.arctan2(-r[..., 2, 0], m0[..., 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def from_rpy(angles: ArrayLike) -> Array:
    """Rotations (…, 3, 3) of URDF roll-pitch-yaw (…, 3): Rz(yaw) Ry(pitch) Rx(roll)."""
    a = np.asarray(angles, dtype=float)
    cr, cp, cy = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sr, sp, sy = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    out = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
                    sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
                    -sp, cp * sr, cp * cr], axis=-1)
    return out.reshape(*a.shape[:-1], 3, 3)


def pose_rpy(xyz: ArrayLike, angles: ArrayLike) -> Array:
    """A URDF ``<origin xyz rpy>`` as a transform (…, 4, 4)."""
    xyz = np.asarray(xyz, dtype=float)
    out = np.zeros((*xyz.shape[:-1], 4, 4))
    out[..., :3, :3] = from_rpy(angles)
    out[..., :3, 3] = xyz
    out[..., 3, 3] = 1.0
    return out


def checked_rigid(value: object, what: str, source: str | None = None) -> NDArray[np.float64]:
    """``value`` as a rigid 4x4 transform (rotation orthonormal, det +1, last row
    0 0 0 1), read from a file or a caller; a ModelError naming ``what`` (and the file,
    ``source``) and what was expected otherwise."""
    from poe_calibration.core.errors import ModelError

    try:
        g = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ModelError(f"{what}: expected a 4x4 matrix of numbers", source=source) from err
    if g.shape != (4, 4) or not np.all(np.isfinite(g)):
        raise ModelError(f"{what}: expected a finite 4x4 matrix, got shape {g.shape}",
                         source=source)
    r = g[:3, :3]
    if (np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0
            or np.abs(g[3] - [0, 0, 0, 1]).max() > 1e-9):
        raise ModelError(f"{what}: expected a rigid transform (rotation orthonormal, det "
                         "+1, last row 0 0 0 1)", source=source)
    return g
