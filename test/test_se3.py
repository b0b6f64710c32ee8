"""SE(3) maths against scipy's matrix exponential and group identities."""

from __future__ import annotations

import numpy as np
import pytest
import scipy
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from poe_calibration.core import compat
from poe_calibration.core.spatial import se3

RNG = np.random.default_rng(7)


def random_twists(m: int, angle: float | None = None) -> np.ndarray:
    xi = RNG.normal(size=(m, 6))
    if angle is not None:
        xi[:, 3:] *= angle / np.linalg.norm(xi[:, 3:], axis=1, keepdims=True)
    return xi


@pytest.mark.parametrize("angle", [None, 0.0, 1e-9, 1e-5, 1e-3, 0.5, np.pi - 1e-7, np.pi])
def test_exp_matches_matrix_exponential(angle: float | None) -> None:
    xi = random_twists(20, angle)
    expected = np.array([expm(se3.hat(x)) for x in xi])
    np.testing.assert_allclose(se3.exp(xi), expected, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1e-6, 1e-3, 0.3, 2.0, 2.68, 2.7, 3.0,
                                   np.pi - 1e-6])
def test_log_inverts_exp(angle: float) -> None:
    xi = random_twists(30, angle)
    np.testing.assert_allclose(se3.log(se3.exp(xi)), xi, atol=1e-9 if angle > 3 else 1e-12)


def test_log_at_pi_gives_a_valid_logarithm() -> None:
    # at θ = π the axis sign is ambiguous: check exp(log(g)) = g instead
    xi = random_twists(20, np.pi)
    g = se3.exp(xi)
    np.testing.assert_allclose(se3.exp(se3.log(g)), g, atol=1e-12)
    assert np.allclose(np.linalg.norm(se3.log(g)[:, 3:], axis=1), np.pi)


def test_hat_vee_and_adjoint_identities() -> None:
    xi, eta = random_twists(10), random_twists(10)
    np.testing.assert_array_equal(se3.vee(se3.hat(xi)), xi)
    g = se3.exp(eta)
    # Ad_g ξ = vee(g ξ̂ g⁻¹)
    lhs = np.einsum("mij,mj->mi", se3.adjoint(g), xi)
    rhs = se3.vee(g @ se3.hat(xi) @ se3.inverse(g))
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)
    np.testing.assert_allclose(se3.inverse(g) @ g, np.broadcast_to(np.eye(4), g.shape),
                               atol=1e-12)
    # ad_ξ η = vee([ξ̂, η̂])
    br = se3.hat(xi) @ se3.hat(eta) - se3.hat(eta) @ se3.hat(xi)
    np.testing.assert_allclose(np.einsum("mij,mj->mi", se3.ad(xi), eta), se3.vee(br),
                               atol=1e-12)


def test_pose_round_trip() -> None:
    g = se3.exp(random_twists(10))
    p, q = se3.to_pose(g)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(se3.from_pose(p, q), g, atol=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-3, 1.0, 2.69, 3.1, np.pi - 1e-9, np.pi])
def test_rotation_angle_and_vector_against_scipy(angle: float) -> None:
    from scipy.spatial.transform import Rotation

    rot = se3.exp(random_twists(25, angle))[:, :3, :3]
    reference = Rotation.from_matrix(rot)
    np.testing.assert_allclose(se3.rotation_angle(rot), reference.magnitude(), atol=1e-12,
                               rtol=1e-9)
    if angle < 3.0:  # at π the axis sign is ambiguous (checked through exp above)
        g = np.zeros((len(rot), 4, 4))
        g[:, :3, :3], g[:, 3, 3] = rot, 1.0
        np.testing.assert_allclose(se3.log(g)[:, 3:], reference.as_rotvec(),
                                   atol=1e-12, rtol=1e-9)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-2])
def test_small_rotations_with_long_lever_arms(angle: float) -> None:
    """Millimetre models: |v| ~ 1000 with a tiny rotation. The b ξ̂² term carries ω̂v,
    first order in θ, so b must keep its relative precision near 0 (a cancelling
    1 − cos θ would cost eps·|v|/θ here); exp and log stay at round-off of |v|."""
    xi = random_twists(20, angle)
    xi[:, :3] *= 1000.0
    expected = np.array([expm(se3.hat(x)) for x in xi])
    np.testing.assert_allclose(se3.exp(xi), expected, rtol=0, atol=1e-10)
    np.testing.assert_allclose(se3.log(se3.exp(xi)), xi, rtol=0, atol=1e-10)


@pytest.mark.parametrize("angle", [1e-9, 1.0, np.pi - 1e-3, np.pi])
def test_log_of_rotation_and_translation_matches_log_of_the_transform(angle: float) -> None:
    """log_rt reads 3 × 3 rotations, log the rotation blocks of 4 × 4 transforms in
    place: the same logarithm, also on the scipy branch near π."""
    g = se3.exp(random_twists(12, angle))
    np.testing.assert_allclose(se3.log_rt(g[:, :3, :3], g[:, :3, 3]), se3.log(g), rtol=0,
                               atol=1e-14)


def test_vecdot_fallback_of_numpy_1_26_matches_numpy() -> None:
    """core.compat's einsum fallback (what numpy 1.26 runs: ``make test-oldest``) against
    the reference; se3.dot is numpy's vecdot exactly when numpy has one."""
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(5, 7, 3)), rng.normal(size=(5, 7, 3))
    np.testing.assert_allclose(compat.einsum_vecdot(a, b), np.sum(a * b, axis=-1),
                               rtol=1e-14)
    np.testing.assert_allclose(se3.dot(a, b), np.sum(a * b, axis=-1), rtol=1e-14)
    numpy_major = int(np.__version__.split(".")[0])
    assert compat.HAS_NUMPY_VECDOT == (numpy_major >= 2)
    assert se3.dot is (np.vecdot if numpy_major >= 2 else compat.einsum_vecdot)


@pytest.mark.parametrize("angle", [1e-12, 1e-6, 0.3, np.pi - 1e-6, np.pi])
def test_quaternion_angle_is_the_rotation_angle_of_the_relative_rotation(angle: float) -> None:
    rng = np.random.default_rng(5)
    ref = Rotation.random(50, random_state=6)
    axes = rng.normal(size=(50, 3))
    step = Rotation.from_rotvec(angle * axes / np.linalg.norm(axes, axis=1, keepdims=True))
    rot = step * ref
    expected = se3.rotation_angle(np.swapaxes(ref.as_matrix(), 1, 2) @ rot.as_matrix())
    quats = rot.as_quat() * rng.choice([-1.0, 1.0], size=(50, 1))  # either sign
    got = se3.quaternion_angle(quats, ref.as_quat())
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got, angle, rtol=1e-9, atol=2e-15)


def test_rotation_from_matrix_is_scipys_on_every_version() -> None:
    """core.compat's from_matrix: SciPy's rotations, with or without assume_valid (SciPy
    1.11 has none: ``make test-oldest``)."""
    rot = Rotation.random(20, random_state=7)
    got = compat.rotation_from_matrix(rot.as_matrix())
    np.testing.assert_allclose(got.as_matrix(), rot.as_matrix(), rtol=0, atol=1e-14)
    scipy_minor = tuple(int(x) for x in scipy.__version__.split(".")[:2])
    if scipy_minor <= (1, 11):
        assert not compat.from_matrix_assumes_valid()


def test_trapezoid_of_every_numpy_is_the_trapezoidal_rule() -> None:
    """core.compat's trapezoid (np.trapezoid, numpy 1.26's np.trapz: make test-oldest)
    against scipy's and against the integral it approximates (the stillness tails)."""
    from scipy.integrate import trapezoid

    x = np.linspace(-9.0, 9.0, 3601)
    y = np.exp(-0.5 * x**2)
    assert compat.trapezoid(y, x) == pytest.approx(trapezoid(y, x), rel=1e-14)
    assert compat.trapezoid(y, x) == pytest.approx(np.sqrt(2 * np.pi), rel=1e-12)
    numpy_major = int(np.__version__.split(".")[0])
    assert compat.trapezoid is (np.trapezoid if numpy_major >= 2 else np.trapz)



@pytest.mark.parametrize("spread", [2e-4, 0.3])
def test_quaternion_mean_is_scipys_rotation_mean(spread: float) -> None:
    """The collector's mean orientation of a still window: scipy's chordal L2 mean, to
    rounding (bit for bit with SciPy 1.17; 1.11 rounds its quaternions otherwise, 1e-15),
    and the minimiser of the chordal loss Σ ‖R_i − M‖²."""
    rng = np.random.default_rng(8)
    for trial in range(40):
        base = Rotation.random(random_state=trial)
        rot = Rotation.from_rotvec(rng.normal(0.0, spread, (50, 3))) * base
        quats = rot.as_quat() * rng.choice([-1.0, 1.0], size=(50, 1))  # either sign
        quats *= 1.0 + rng.normal(0.0, 1e-9, size=(50, 1))  # off unit norm, as on the wire
        ref = Rotation.from_quat(quats).mean()
        got = se3.quaternion_mean(quats)
        sign = np.sign(got @ ref.as_quat())
        np.testing.assert_allclose(sign * got, ref.as_quat(), rtol=0, atol=2e-15)
        mean = se3.rotation_from_quaternion(got, normalise=False)
        np.testing.assert_allclose(mean, ref.as_matrix(), rtol=0, atol=2e-15)
        loss = ((rot.as_matrix() - mean) ** 2).sum()
        nudged = Rotation.from_rotvec(rng.normal(0.0, 1e-3, (20, 3))) * Rotation.from_matrix(mean)
        assert all(((rot.as_matrix() - m) ** 2).sum() > loss for m in nudged.as_matrix())


def random_axes(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m axes: a unit direction, any point on the axis (far from its foot) and a pitch."""
    w = RNG.normal(size=(m, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    return w, RNG.normal(scale=500.0, size=(m, 3)), RNG.normal(scale=20.0, size=m)


@pytest.mark.parametrize("kind", ["revolute", "helical"])
def test_twist_axis_is_the_foot_of_the_normal_from_the_origin(kind: str) -> None:
    w, q, h = random_axes(50)
    scale = RNG.uniform(0.5, 2.0, size=(50, 1))  # a twist of any length, as ξθ is
    v = -np.cross(w, q) + (h[:, None] * w if kind == "helical" else 0.0)  # eq. (44)
    direction, point = se3.twist_axis(scale * np.hstack([v, w]), np.zeros(50, bool))
    np.testing.assert_allclose(direction, w, atol=1e-15)
    # on the axis: the point differs from q by a multiple of ω
    np.testing.assert_allclose(np.cross(point - q, w), 0.0, atol=1e-10)
    # the nearest to the origin: perpendicular to the axis, and no farther than any other
    np.testing.assert_allclose(np.sum(point * w, axis=1), 0.0, atol=1e-10)
    t = np.linspace(-1000.0, 1000.0, 2001)
    others = point[:, None] + t[:, None] * w[:, None]
    assert (np.linalg.norm(others, axis=2) >= np.linalg.norm(point, axis=1)[:, None]).all()


def test_twist_axis_is_what_the_joint_motion_leaves_in_place() -> None:
    # independent of the formula: exp(ξ̂θ) fixes the axis of a revolute joint and moves
    # it along itself by hθ for a helical one
    w, q, h = random_axes(20)
    xi = np.hstack([-np.cross(w, q) + h[:, None] * w, w])
    direction, point = se3.twist_axis(xi, np.zeros(20, bool))
    g = se3.exp(0.7 * xi)
    moved = np.einsum("mij,mj->mi", g[:, :3, :3], point) + g[:, :3, 3]
    np.testing.assert_allclose(moved, point + 0.7 * h[:, None] * direction, atol=1e-9)


def test_twist_axis_of_a_prismatic_joint_is_a_direction_only() -> None:
    v = RNG.normal(size=(4, 3))
    xi = np.hstack([v, np.zeros((4, 3))])
    xi[1] = [3.0, -1.0, 2.0, 0.0, 0.0, 1.0]  # one revolute joint among them
    prismatic = np.array([True, False, True, True])
    with np.errstate(all="raise"):  # no 0/0 on the rows with ω = 0
        direction, point = se3.twist_axis(xi, prismatic)
    np.testing.assert_allclose(direction[prismatic],
                               v[prismatic] / np.linalg.norm(v[prismatic], axis=1)[:, None])
    assert np.isnan(point[prismatic]).all()
    np.testing.assert_allclose(direction[1], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(point[1], [1.0, 3.0, 0.0])  # ω × v for ω = z, v = (3, −1, 2)
    one_direction, one_point = se3.twist_axis(xi[0], True)  # one twist, no batch
    np.testing.assert_allclose(one_direction, direction[0])
    assert one_direction.shape == one_point.shape == (3,)


def test_foot_on_axis_is_the_nearest_axis_point() -> None:
    rng = np.random.default_rng(7)
    unit = rng.normal(size=(20, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    point, p = rng.normal(size=(20, 3)), rng.normal(size=(20, 3)) * 5
    foot = se3.foot_on_axis(point, unit, p)
    # on the axis, and the normal from p meets the axis there at a right angle
    np.testing.assert_allclose(np.cross(foot - point, unit), 0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", p - foot, unit), 0, atol=1e-12)
    # nearer to p than any other axis point
    for s in (-1e-3, 1e-3):
        assert np.all(np.linalg.norm(p - foot - s * unit, axis=1) > np.linalg.norm(p - foot,
                                                                                  axis=1))


def test_frame_on_axis_sits_on_the_axis_and_keeps_the_reference_x() -> None:
    rng = np.random.default_rng(8)
    for _ in range(20):
        unit = rng.normal(size=3)
        unit /= np.linalg.norm(unit)
        point = rng.normal(size=3)
        reference = se3.exp(rng.normal(size=6))
        g = se3.frame_on_axis(unit, point, reference)
        rot = g[:3, :3]
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        np.testing.assert_allclose(rot[:, 2], unit, atol=1e-12)
        np.testing.assert_allclose(g[:3, 3], se3.foot_on_axis(point, unit, reference[:3, 3]),
                                   atol=1e-12)
        # x: the reference x with its axis part removed, so it turns least
        x = reference[:3, 0] - (reference[:3, 0] @ unit) * unit
        np.testing.assert_allclose(rot[:, 0], x / np.linalg.norm(x), atol=1e-12)
    # a reference x along the axis: its y stands in
    g = se3.frame_on_axis(np.array([1.0, 0, 0]), np.zeros(3), np.eye(4))
    np.testing.assert_allclose(g[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)


def test_rpy_is_scipys_fixed_axis_triple_and_exact_at_gimbal_lock() -> None:
    """se3.from_rpy is scipy's Rz(y) Ry(p) Rx(r); se3.rpy inverts it to round-off,
    including at and within round-off of pitch ±pi/2, where yaw and roll merge, without
    a warning (scipy warns there)."""
    import warnings

    rots = Rotation.random(500, random_state=3)
    angles = rots.as_euler("xyz")
    np.testing.assert_allclose(se3.from_rpy(angles), rots.as_matrix(), atol=1e-15)
    np.testing.assert_allclose(se3.rpy(rots.as_matrix()), angles, atol=1e-12)
    pitches = np.pi / 2 + np.array([0.0, 1e-15, -1e-15, 1e-13, -1e-9, 1e-6])
    near = np.array([[r, s * p, y] for r in (0.3, -2.0) for y in (1.2, -0.4)
                     for s in (1, -1) for p in pitches])
    matrices = se3.from_rpy(near)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = se3.rpy(matrices)
    np.testing.assert_allclose(se3.from_rpy(back), matrices, atol=2e-14)
    assert np.all(np.abs(back[:, 1]) <= np.pi / 2 + 1e-12)
    g = se3.pose_rpy([1.0, 2, 3], near[0])
    np.testing.assert_allclose(g[:3, :3], matrices[0])
    np.testing.assert_allclose(g[:3, 3], [1, 2, 3])
