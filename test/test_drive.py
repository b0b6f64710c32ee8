"""core.planning.drive: speed-limited move times, pose order by travel, the verification split
and the joint spline, each against a truth computed another way."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from poe_calibration.core.errors import PoeCalibrationError
from poe_calibration.core.planning.drive import (
    JointSpline,
    move_time,
    order_by_travel,
    outside_limits,
    path_travel,
    verification_split,
)
from poe_calibration.io.model_yaml import load_model

MODEL = load_model(Path(__file__).resolve().parent.parent / "config" / "paper_6dof" /
                   "nominal.yaml")


def test_move_time_peak_speed_is_the_limit() -> None:
    start, goal = np.zeros(3), np.array([0.3, -1.2, 0.5])
    t = move_time(start, goal, max_speed=0.8)
    spline = JointSpline.make(start, [t], [goal], [np.zeros(3)])
    # the fastest joint's speed, by finite differences of the positions on a fine grid
    grid = np.linspace(0.0, t, 20001)
    q = np.array([spline.at(x)[0] for x in grid])
    speed = np.abs(np.diff(q, axis=0)) / np.diff(grid)[:, None]
    assert speed.max() == pytest.approx(0.8, rel=1e-3)
    assert np.allclose(spline.at(t)[0], goal) and np.allclose(spline.at(2 * t)[0], goal)
    assert move_time(start, start, 1.0, least=0.5) == 0.5
    with pytest.raises(PoeCalibrationError):
        move_time(start, goal, 0.0)


def test_spline_velocities_match_the_positions() -> None:
    rng = np.random.default_rng(3)
    start = rng.normal(size=4)
    times = np.array([0.4, 1.0, 1.7])
    pos, vel = rng.normal(size=(3, 4)), rng.normal(size=(3, 4))
    spline = JointSpline.make(start, times, pos, vel)
    for k, t in enumerate(times):  # passes through every waypoint with its velocity
        q, v = spline.at(t - 1e-12)
        assert np.allclose(q, pos[k], atol=1e-9) and np.allclose(v, vel[k], atol=1e-6)
    for t in (0.1, 0.77, 1.3):
        h = 1e-6
        numeric = (spline.at(t + h)[0] - spline.at(t - h)[0]) / (2 * h)
        assert np.allclose(spline.at(t)[1], numeric, atol=1e-5)
    linear = JointSpline.make(start, times, pos)
    assert np.allclose(linear.at(0.2)[0], start + 0.5 * (pos[0] - start))
    with pytest.raises(PoeCalibrationError):
        JointSpline.make(start, [0.0], pos[:1])
    with pytest.raises(PoeCalibrationError):
        JointSpline.make(start, [1.0, 0.5], pos[:2])


def test_order_is_a_permutation_no_longer_than_brute_force_allows() -> None:
    rng = np.random.default_rng(11)
    for trial in range(8):
        theta = rng.uniform(-2, 2, size=(7, 3))
        start = rng.uniform(-2, 2, size=3)
        order = order_by_travel(theta, start)
        assert sorted(order) == list(range(7))
        best = min(path_travel(theta, p, start) for p in itertools.permutations(range(7)))
        ours = path_travel(theta, order, start)
        assert ours <= path_travel(theta, range(7), start) + 1e-12
        assert ours <= 1.25 * best, (trial, ours, best)


def test_order_of_poses_on_a_line_is_sorted() -> None:
    rng = np.random.default_rng(5)
    x = rng.permutation(np.linspace(0.0, 1.0, 15))
    theta = np.column_stack([x, 0.5 * x])
    order = order_by_travel(theta, start=np.array([-1.0, -0.5]))
    assert list(x[order]) == sorted(x)


def test_verification_split() -> None:
    cal, ver = verification_split(50, 10)
    assert len(ver) == 10 and len(cal) == 40
    assert sorted(cal + ver) == list(range(50))
    assert np.all(np.diff(ver) == 5)  # spread evenly over the file
    assert verification_split(4, 0) == ([0, 1, 2, 3], [])
    for bad in (-1, 4, 5):
        with pytest.raises(PoeCalibrationError):
            verification_split(4, bad)


def test_outside_limits() -> None:
    lo = np.array([j.limits[0] if j.limits else -np.inf for j in MODEL.joints])
    inside = np.where(np.isfinite(lo), lo, 0.0) * MODEL.joint_si_scale
    assert outside_limits(MODEL, inside) == []
    limited = [i for i, j in enumerate(MODEL.joints) if j.limits]
    assert limited, "the paper's model has joint limits"
    beyond = inside.copy()
    beyond[limited[0]] -= 0.01
    assert outside_limits(MODEL, beyond) == [MODEL.joint_names[limited[0]]]
    assert outside_limits(MODEL, np.full(MODEL.n, np.nan)) == list(MODEL.joint_names)
