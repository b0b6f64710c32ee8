"""core.analysis.compare: joint corrections and the tool's change against known perturbations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from poe_calibration.core.analysis.compare import (
    axis_tilt,
    joint_corrections,
    line_distance,
    tool_change,
)
from poe_calibration.core.model.model import Joint, JointType, Model

RNG = np.random.default_rng(11)


def joint(name: str, kind: JointType, w: list[float], q: list[float] | None = None,
          pitch: float = 0.0, ratio: float = 1.0) -> Joint:
    """A joint about (or, prismatic, along) ``w`` through ``q`` (eq. 44)."""
    w_ = np.asarray(w, dtype=float) / np.linalg.norm(w)
    if kind == "prismatic":
        return Joint(name, kind, np.r_[w_, 0.0, 0.0, 0.0], ratio=ratio)
    v = -np.cross(w_, np.asarray(q, dtype=float)) + pitch * w_
    return Joint(name, kind, np.r_[v, w_], ratio=ratio)


def model(*joints: Joint, tool: np.ndarray | None = None) -> Model:
    return Model("m", tuple(joints), np.eye(4) if tool is None else tool)


def test_a_known_tilt_and_shift_of_each_joint_type() -> None:
    alpha, beta = math.radians(0.3), math.radians(1.0)
    nominal = model(joint("a", "revolute", [0, 0, 1], [10, 20, 0]),
                    joint("b", "helical", [1, 0, 0], [0, 5, 5], pitch=2.0),
                    joint("c", "prismatic", [0, 1, 0]))
    calibrated = model(
        # tilted by α about x and moved 0.7 along x, the common normal (and along itself)
        joint("a", "revolute", [0, -math.sin(alpha), math.cos(alpha)], [10.7, 20, 5]),
        # parallel, 0.4 away, a point far along it; pitch and ratio changed
        joint("b", "helical", [1, 0, 0], [300, 5.4, 5], pitch=2.01, ratio=1.002),
        joint("c", "prismatic", [-math.sin(beta), math.cos(beta), 0]))
    a, b, c = joint_corrections(nominal, calibrated)
    assert (a.joint, a.type, b.type, c.type) == ("a", "revolute", "helical", "prismatic")
    assert a.tilt_deg == pytest.approx(0.3, rel=1e-12)
    assert a.shift == pytest.approx(0.7, rel=1e-12)
    assert a.ratio_change == 0.0 and a.pitch_change is None
    assert b.tilt_deg == 0.0 and b.shift == pytest.approx(0.4, rel=1e-12)
    assert b.pitch_change == pytest.approx(0.01, rel=1e-9)
    assert b.ratio_nominal == 1.0 and b.ratio_change == pytest.approx(0.002, rel=1e-12)
    assert c.tilt_deg == pytest.approx(1.0, rel=1e-12) and c.shift is None
    assert c.pitch_change is None


def test_shift_of_random_skew_lines_is_their_least_distance() -> None:
    p1, p2 = RNG.normal(scale=100.0, size=(2, 30, 3))
    d1, d2 = RNG.normal(size=(2, 30, 3))
    d1 /= np.linalg.norm(d1, axis=1, keepdims=True)
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    # the truth without a cross product: min over (s, t) of |p1 + s d1 − p2 − t d2|
    truth = []
    for k in range(30):
        st = np.linalg.lstsq(np.c_[d1[k], -d2[k]], p2[k] - p1[k], rcond=None)[0]
        truth.append(np.linalg.norm(p1[k] + st[0] * d1[k] - p2[k] - st[1] * d2[k]))
    np.testing.assert_allclose(line_distance(p1, d1, p2, d2), truth, rtol=1e-9)
    # either direction of either line, and the tilt of two of them
    np.testing.assert_allclose(line_distance(p1, -d1, p2, d2), truth, rtol=1e-9)
    np.testing.assert_allclose(axis_tilt(d1, -d2), axis_tilt(d1, d2), atol=1e-15)
    assert (axis_tilt(d1, d2) <= np.pi / 2).all()


def test_a_flipped_axis_is_the_same_line() -> None:
    nominal = model(joint("a", "revolute", [0, 0, 1], [1, 2, 3]))
    flipped = model(joint("a", "revolute", [0, 0, -1], [1, 2.5, 0]))  # 0.5 away
    (row,) = joint_corrections(nominal, flipped)
    assert row.tilt_deg == 0.0 and row.shift == pytest.approx(0.5, rel=1e-12)


def test_tiny_tilts_keep_their_precision() -> None:
    eps = 1e-9  # rad: an arccos of the dot product would give 0 or ~2e-8 here
    nominal = model(joint("a", "revolute", [0, 0, 1], [0, 0, 0]))
    tilted = model(joint("a", "revolute", [math.sin(eps), 0, math.cos(eps)], [0, 0, 0]))
    (row,) = joint_corrections(nominal, tilted)
    assert row.tilt_deg == pytest.approx(math.degrees(eps), rel=1e-9)
    assert row.shift == pytest.approx(0.0, abs=1e-15)


def test_models_of_different_robots_are_refused() -> None:
    one = model(joint("a", "revolute", [0, 0, 1], [0, 0, 0]))
    with pytest.raises(ValueError, match="1 and 2 joints"):
        joint_corrections(one, model(*one.joints, joint("b", "prismatic", [1, 0, 0])))


def test_tool_change_of_a_known_motion() -> None:
    base = np.eye(4)
    base[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    base[:3, 3] = [100.0, -50.0, 20.0]
    moved = base.copy()
    moved[:3, :3] = base[:3, :3] @ Rotation.from_rotvec(
        math.radians(2.0) * np.array([0.6, 0.0, 0.8])).as_matrix()
    moved[:3, 3] += [3.0, 4.0, 0.0]
    joints = (joint("a", "revolute", [0, 0, 1], [0, 0, 0]),)
    shift, turn = tool_change(model(*joints, tool=base), model(*joints, tool=moved))
    assert shift == pytest.approx(5.0, rel=1e-12)
    assert turn == pytest.approx(2.0, rel=1e-9)
