"""Validation on real measured data (../shared/datasets, read in place).

Thresholds sit a little above what benchmarks/real_data.py measures (see
benchmarks/REAL_DATA.md), so a regression shows; the positioner's own project accepts a
mean position error under 2 mm and orientation under 0.2°.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("real_data", ROOT / "benchmarks/real_data.py")
assert _spec is not None and _spec.loader is not None
real_data = importlib.util.module_from_spec(_spec)
sys.modules["real_data"] = real_data  # dataclasses look their module up
_spec.loader.exec_module(real_data)

DATASETS: Path = real_data.DATASETS


def _need(name: str) -> None:
    if not (DATASETS / name).is_dir():
        pytest.skip(f"real data set {DATASETS / name} is absent (set POE_DATASETS to the "
                    f"folder holding two_axis_positioner/ and franka_fr3_wrist_camera/)")


def test_two_axis_positioner_beats_its_projects_acceptance() -> None:
    _need("two_axis_positioner")
    r = real_data.run(real_data.positioner(DATASETS))  # the defaults: noise estimated
    assert r["samples"] == 205 and r["test"] == 51
    assert r["converged"] and r["rank"] == r["parameters"] == 14
    cal, frames = r["calibrated_test"], r["frames_test"]
    # measured: 0.419 mm / 0.0492° mean, 0.929 mm / 0.126° max (held out)
    assert cal.mean_position < 0.45 and cal.mean_orientation < 0.055
    assert cal.max_position < 1.0 and cal.max_orientation < 0.14
    assert cal.mean_position < 2.0 and cal.mean_orientation < 0.2  # the project's bar
    assert cal.mean_position < frames.mean_position
    assert r["nominal_train"].mean_position > 100  # the raw guess is far off


def test_franka_wrist_camera_calibrates_to_millimetres() -> None:
    _need("franka_fr3_wrist_camera")
    problem = real_data.franka(DATASETS)
    # the published MDH table reproduces the controller's flange poses (float32-level)
    assert problem.check["tcp_vs_mdh_position_mm"] < 0.1
    assert problem.check["tcp_vs_mdh_tilt_deg"] < 0.01
    r = real_data.run(problem)  # the defaults: noise estimated, the frame by likelihood
    assert r["samples"] == 114 and r["test"] == 28
    assert r["converged"] and r["rank"] == r["parameters"] == 34
    cal, frames = r["calibrated_test"], r["frames_test"]
    # measured: 1.174 mm / 0.175° mean, 3.19 mm / 0.536° max; frames only 3.54 mm / 0.80°
    assert cal.mean_position < 1.3 and cal.mean_orientation < 0.23
    assert cal.max_position < 4.5 and cal.max_orientation < 0.65
    assert cal.mean_position < 0.5 * frames.mean_position
    assert cal.mean_orientation < 0.5 * frames.mean_orientation


def test_split_is_fixed() -> None:
    _need("two_axis_positioner")
    train, test = real_data.split(real_data.positioner(DATASETS).samples)
    assert len(train) == 154 and len(test) == 51


def test_the_noise_is_estimated_in_the_frame_each_instrument_has() -> None:
    """A fixed camera (positioner) is a measurement-frame instrument, a wrist camera
    seeing a board a tool-frame one: the default picks each by likelihood, and the
    estimates are those recorded in benchmarks/REAL_DATA.md."""
    _need("two_axis_positioner")
    _need("franka_fr3_wrist_camera")
    for problem, frame, sp, so in ((real_data.positioner(DATASETS), "measurement", 0.231, 0.530),
                                   (real_data.franka(DATASETS), "tool", 0.515, 2.21)):
        res = real_data.run(problem)["result"]
        est = res.noise
        assert est.mode == "auto" and est.converged and est.noise.frame == frame
        assert est.frame_choice.startswith("likelihood")
        assert res.sigma_position * 1e3 == pytest.approx(sp, rel=0.01)  # mm
        assert res.sigma_orientation * 1e3 == pytest.approx(so, rel=0.01)  # mrad
        assert est.chi2 == pytest.approx(est.dof, rel=1e-3)


def test_wrist_camera_default_beats_every_hand_tuned_measurement_frame_setting() -> None:
    """The Franka wrist-camera set on its fixed split: with no noise flags (noise
    auto, frame by likelihood: tool) no fixed measurement-frame setting over a 17-point
    grid of sigma ratios is better in both held-out RMS position and orientation; the
    orientation is within 1 % of the grid's best (which costs 10 % in position), 1.36x
    better than the old default (0.02 mm, 0.0002 rad) and 5 % better than the noise
    estimated in the measurement frame (the sigmas "iterated by hand")."""
    _need("franka_fr3_wrist_camera")
    problem = real_data.franka(DATASETS)
    default = real_data.run(problem)["calibrated_test"]
    explicit = real_data.run(problem, real_data.Options(noise_frame="tool"))["calibrated_test"]
    # the same fit (from another start: the measurement frame's solution), to 0.1 %
    assert explicit.rms_position == pytest.approx(default.rms_position, rel=1e-3)
    assert explicit.rms_orientation == pytest.approx(default.rms_orientation, rel=1e-3)
    grid = real_data.hand_tuned(problem, "measurement")
    assert not [r for r, e in grid if e.rms_position < default.rms_position
                and e.rms_orientation < default.rms_orientation]
    best_o = min(e.rms_orientation for _, e in grid)
    assert default.rms_orientation < 1.01 * best_o
    assert default.rms_position < min(e.rms_position for _, e in grid)
    old = real_data.run(problem, real_data.Options(noise="fixed"))["calibrated_test"]
    assert old.rms_orientation > 1.3 * default.rms_orientation
    by_hand = real_data.run(problem, real_data.Options(noise_frame="measurement"))
    assert by_hand["calibrated_test"].rms_orientation > 1.04 * default.rms_orientation
    # what the wrist camera itself measures, the board's origin seen from it: 23 % closer
    assert default.rms_seen_from_tool < 0.8 * by_hand["calibrated_test"].rms_seen_from_tool


def test_positioner_default_is_within_noise_of_the_best_fixed_setting() -> None:
    """A fixed camera, measurement-frame noise: the default is within 1.5 % of the best
    fixed setting on the grid in held-out RMS position and within 0.5 % in orientation."""
    _need("two_axis_positioner")
    problem = real_data.positioner(DATASETS)
    default = real_data.run(problem)["calibrated_test"]
    grid = real_data.hand_tuned(problem, "measurement")
    assert default.rms_position < 1.015 * min(e.rms_position for _, e in grid)
    assert default.rms_orientation < 1.005 * min(e.rms_orientation for _, e in grid)


def test_position_only_variants_frames_and_outliers() -> None:
    """Each set's tool origin as a tracker's target point: the point-set frames and the
    estimated noise reach the pose fits' held-out position; outlier rejection with the
    old default noise is refused with the cause, with the noise estimated it drops at
    most a few samples."""
    _need("two_axis_positioner")
    _need("franka_fr3_wrist_camera")
    for problem, held, dropped in ((real_data.positioner(DATASETS), 0.45, 0),
                                   (real_data.franka(DATASETS), 1.5, 3)):
        r = real_data.run_points(real_data.as_points(problem))
        assert r["frames_after"] < 0.01 * r["frames_before"]
        assert r["calibrated_test"] < held  # mm, RMS
        assert r["reject_fixed"].startswith("error (exit 2)")
        assert "more than 20%" in r["reject_fixed"]
        assert int(r["reject_auto"].split(" of ")[0]) <= dropped
