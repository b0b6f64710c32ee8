"""CalibrationSession.reconfigure: new stillness settings in a running session (the node's
parameters changed), without a second sample of the same dwell or one from the past."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ConfigError
from poe_calibration.io.model_yaml import load_model
from poe_calibration.session import CalibrationSession, SessionConfig

MODEL = load_model(Path(__file__).resolve().parent.parent / "config" / "paper_6dof" /
                   "nominal.yaml")
RATE = 200.0


def dwell(session: CalibrationSession, theta: np.ndarray, start: float,
          seconds: float) -> float:
    """Exact still data at ``theta`` from ``start``; returns the next free stamp."""
    g = Chain.from_model(MODEL).forward(theta[None])[0]
    g[:3, 3] *= MODEL.metres_per_unit
    position, quat = se3.to_pose(g)
    for i in range(round(seconds * RATE)):
        t = start + i / RATE
        session.add_joint_state(t, MODEL.joint_names, theta)
        session.add_pose(t, position, quat)
    return start + seconds + 0.05


@pytest.fixture
def session() -> CalibrationSession:
    return CalibrationSession(MODEL.joint_names, SessionConfig.for_model(MODEL, window=0.1))


THETA = np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [0.6, 0.5, 0.4, 0.3, 0.2, 0.1],
                  [-0.3, 0.1, 0.2, -0.4, 0.3, 0.0]])


def test_auto_capture_on_again_takes_no_dwell_from_while_it_was_off(session) -> None:
    config = session.collector.config
    session.reconfigure(dataclasses.replace(config, auto_capture=False))
    t = dwell(session, THETA[0], 100.0, 0.3)
    assert len(session.buffer) == 0
    session.reconfigure(config)
    dwell(session, THETA[1], t, 0.3)
    np.testing.assert_allclose(session.samples().theta, THETA[1:2], rtol=0, atol=1e-12)


def test_a_longer_window_needs_a_longer_dwell_and_averages_it(session) -> None:
    session.reconfigure(dataclasses.replace(session.collector.config, window=0.4))
    t = dwell(session, THETA[0], 100.0, 0.3)  # shorter than the window: no sample
    assert len(session.buffer) == 0
    captured = []
    session.on_sample = captured.append
    dwell(session, THETA[1], t, 0.6)
    # about 0.4 s of readings (the window, less the matching slack at its edges)
    assert len(session.buffer) == 1
    assert 0.9 * 0.4 * RATE <= captured[0].n_joint_states <= 0.4 * RATE + 1


def test_the_dwell_it_stands_at_is_not_taken_twice(session) -> None:
    t = dwell(session, THETA[0], 100.0, 0.2)
    assert len(session.buffer) == 1
    session.reconfigure(dataclasses.replace(session.collector.config, joint_still_tol=2e-4))
    dwell(session, THETA[0], t - 0.05 + 1 / RATE, 0.3)  # the same pose, on and on
    assert len(session.buffer) == 1


def test_the_model_scale_cannot_change(session) -> None:
    with pytest.raises(ConfigError, match="model"):
        session.reconfigure(dataclasses.replace(session.collector.config, length_scale=1.0))
