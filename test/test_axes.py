"""A chain's joint axes (core.model.constraints): axis points, the common point of axes and
how far a point misses each, against axes built from known points and directions."""

from __future__ import annotations

import numpy as np
import pytest

from poe_calibration.core.errors import ModelError
from poe_calibration.core.model.constraints import axis_misses, axis_points, common_point
from poe_calibration.core.model.kinematics import Chain

RNG = np.random.default_rng(5)


def chain_of(twists: np.ndarray, prismatic: np.ndarray) -> Chain:
    n = len(twists)
    return Chain(twists, np.eye(4), np.ones(n), np.zeros(n), np.full(n, -1), prismatic)


def axes_through(point: np.ndarray, n: int, pitch: float = 0.0) -> tuple[np.ndarray, ...]:
    """n unit directions through ``point``, their twists built from another point of
    each axis (eq. 44), and those points."""
    w = RNG.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    q = point + RNG.normal(scale=300.0, size=(n, 1)) * w
    return w, np.hstack([-np.cross(w, q) + pitch * w, w]), q


@pytest.mark.parametrize("pitch", [0.0, 12.5])
def test_axes_through_one_point_meet_there(pitch: float) -> None:
    centre = np.array([120.0, -40.0, 700.0])
    w, twists, _ = axes_through(centre, 3, pitch)
    chain = chain_of(twists, np.zeros(3, bool))
    np.testing.assert_allclose(common_point(chain, (0, 1, 2)), centre, atol=1e-9)
    np.testing.assert_allclose(axis_misses(chain, (0, 1, 2), centre), 0.0, atol=1e-9)
    # each axis point is on its axis and perpendicular to it
    pts = axis_points(chain)
    np.testing.assert_allclose(np.cross(pts - centre, w), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.sum(pts * w, axis=1), 0.0, atol=1e-9)


def test_a_point_off_an_axis_misses_it_by_its_distance() -> None:
    w, twists, q = axes_through(np.zeros(3), 4)
    off = np.cross(w, RNG.normal(size=(4, 3)))
    off *= (np.arange(4) + 1.0)[:, None] / np.linalg.norm(off, axis=1, keepdims=True)
    chain = chain_of(twists, np.zeros(4, bool))
    for k in range(4):  # 1, 2, 3, 4 away from axis k, normal to it, far along it
        point = q[k] + 50.0 * w[k] + off[k]
        assert axis_misses(chain, (k,), point)[0] == pytest.approx(k + 1.0, rel=1e-10)


def test_prismatic_axes_have_their_point_at_the_origin() -> None:
    _, twists, _ = axes_through(np.array([5.0, 6.0, 7.0]), 2)
    twists = np.vstack([twists, [0.0, 0.6, 0.8, 0.0, 0.0, 0.0]])
    with np.errstate(all="raise"):
        pts = axis_points(chain_of(twists, np.array([False, False, True])))
    np.testing.assert_array_equal(pts[2], 0.0)
    assert np.isfinite(pts).all()


def test_parallel_axes_have_no_common_point() -> None:
    twists = np.array([[0.0, 0, 0, 0, 0, 1], [0.0, -3, 0, 0, 0, 1]])
    with pytest.raises(ModelError, match="parallel axes"):
        common_point(chain_of(twists, np.zeros(2, bool)), (0, 1))
