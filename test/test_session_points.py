"""The session layer with laser-tracker target points (add_point, points log, resume)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from poe_calibration.errors import SampleError
from poe_calibration.io.sample_log import SampleLog
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.session import CalibrationSession, SampleCollector, SessionConfig

NAMES = ("j1", "j2")
TARGETS = ("A", "B", "C")
CONFIG = SessionConfig(window=0.1, length_scale=1e-3, pose_still_tol_position=1e-4)


def feed(session, t0: float, theta, point, marker, duration: float = 0.2,
         rate: float = 200.0, noise: float = 0.0, rng=None) -> float:
    rng = rng or np.random.default_rng(0)
    stamp = t0
    for i in range(round(duration * rate)):
        stamp = t0 + i / rate
        assert session.add_joint_state(stamp, NAMES, theta) is None
        assert session.add_point(stamp, np.asarray(point) + rng.normal(0, noise, 3),
                                 marker) is None
    return stamp


def test_a_dwell_per_target_gives_a_sample_carrying_its_marker(tmp_path: Path) -> None:
    log = SampleLog(tmp_path / "p.csv", NAMES, "mm", target_names=TARGETS)
    session = CalibrationSession(NAMES, CONFIG, log=log, targets=TARGETS)
    rng = np.random.default_rng(1)
    t = feed(session, 0.0, [0.1, 0.2], [0.5, 0.1, 0.2], "A", noise=1e-6, rng=rng)
    t = feed(session, t + 0.01, [0.1, 0.2], [0.4, 0.1, 0.2], "C", noise=1e-6, rng=rng)  # same pose
    t = feed(session, t + 0.01, [0.3, 0.2], [0.3, 0.2, 0.1], 1, noise=1e-6, rng=rng)  # index
    samples = session.samples()
    assert samples.position_only and len(samples) == 3
    np.testing.assert_array_equal(samples.markers, [0, 2, 1])
    np.testing.assert_allclose(samples.positions, [[500, 100, 200], [400, 100, 200],
                                                   [300, 200, 100]], atol=1e-3)  # mm
    log.close()
    on_disk = read_samples_csv(tmp_path / "p.csv", NAMES, length_unit="mm",
                               target_names=TARGETS)
    np.testing.assert_array_equal(on_disk.markers, samples.markers)
    np.testing.assert_array_equal(on_disk.positions, samples.positions)
    assert "marker" in (tmp_path / "p.csv").read_text().splitlines()[1]
    assert ",C," in (tmp_path / "p.csv").read_text()  # markers written by name
    # resume: a new session on the same log starts with those samples
    again = CalibrationSession(NAMES, CONFIG, targets=TARGETS,
                               log=SampleLog(tmp_path / "p.csv", NAMES, "mm",
                                             target_names=TARGETS))
    resumed = again.samples()
    np.testing.assert_array_equal(resumed.markers, samples.markers)
    np.testing.assert_array_equal(resumed.theta, samples.theta)


def test_unknown_targets_are_rejected_and_mixed_windows_are_not_still() -> None:
    collector = SampleCollector(NAMES, SessionConfig(window=0.1, auto_capture=False),
                                targets=TARGETS)
    assert collector.add_point(0.0, [0, 0, 0], "Z") == "unknown_target"
    assert collector.add_point(0.0, [0, 0, 0], 3) == "unknown_target"
    assert collector.rejected["unknown_target"] == 2
    for i in range(30):
        stamp = i / 200
        collector.add_joint_state(stamp, NAMES, [0.0, 0.0])
        collector.add_point(stamp, [0.1, 0.0, 0.0], "A" if i < 25 else "B")
    with pytest.raises(SampleError, match="more than one target"):
        collector.capture_now()
    with pytest.raises(SampleError, match="add_point"):
        collector.add_pose(1.0, [0, 0, 0], [0, 0, 0, 1])
    with pytest.raises(SampleError, match="add_pose"):
        SampleCollector(NAMES).add_point(1.0, [0, 0, 0], 0)


def test_an_empty_points_log_loads_and_a_pose_log_is_refused(tmp_path: Path) -> None:
    log = SampleLog(tmp_path / "p.csv", NAMES, "mm", target_names=TARGETS)
    empty = log.load()
    assert empty.position_only and len(empty) == 0
    log.close()
    with pytest.raises(SampleError, match="header"):
        SampleLog(tmp_path / "p.csv", NAMES, "mm")  # a pose log over a points log
