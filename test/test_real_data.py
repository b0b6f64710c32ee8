"""Validation on real measured data (../shared/datasets, read in place: test/datasets.py).

Thresholds sit a little above what benchmarks/real_data.py measures (see
benchmarks/REAL_DATA.md), so a regression shows; the positioner's own project accepts a
mean position error under 2 mm and orientation under 0.2°. The default calibration is
checked as a user gets it, and the few-posture, outlier and duplicate cases on the same
real samples.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from datasets import Errors, Problem, as_points, franka, need, positioner, split, start_model

from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import Result
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples

RATIOS = tuple(float(r) for r in np.logspace(-2, 2, 17))  # σ_o/σ_p, rad per m


def calibrated(problem: Problem, options: Options | None = None,
               train_rows: slice | None = None) -> tuple[Result, Errors, Errors]:
    """The default calibration of the training samples (or a slice of them) from the
    nominal moved onto their frames: the result, and the held-out errors of the frames
    alone and of the calibration."""
    train, test = split(problem.samples)
    if train_rows is not None:
        train = train.subset(train_rows)
    start = start_model(problem, train)
    result = identify(start, train, options)
    return result, Errors.of(start, test), Errors.of(result.model, test)


def noise_fit(problem: Problem, spec: FitSpec) -> Errors:
    """The free fit with one noise setting: the held-out errors (the noise study)."""
    train, test = split(problem.samples)
    return Errors.of(fit(start_model(problem, train), train, spec).model, test)


def test_two_axis_positioner_beats_its_projects_acceptance() -> None:
    need("two_axis_positioner")
    problem = positioner()
    assert len(problem.samples) == 205
    result, frames, cal = calibrated(problem)
    assert result.converged and result.samples_used == 154 and result.outliers == ()
    # measured: 0.419 mm / 0.0492° mean, 0.929 mm / 0.126° max (held out)
    assert cal.mean_position < 0.45 and cal.mean_orientation < 0.055
    assert cal.max_position < 1.0 and cal.max_orientation < 0.14
    assert cal.mean_position < 2.0 and cal.mean_orientation < 0.2  # the project's bar
    assert cal.mean_position < frames.mean_position
    assert Errors.of(problem.model, problem.samples).mean_position > 100  # the raw guess


def test_franka_wrist_camera_calibrates_to_millimetres() -> None:
    need("franka_fr3_wrist_camera")
    problem = franka()
    # the published MDH table reproduces the controller's flange poses (float32-level)
    assert problem.check["tcp_vs_mdh_position_mm"] < 0.1
    assert problem.check["tcp_vs_mdh_tilt_deg"] < 0.01
    result, frames, cal = calibrated(problem)
    assert result.converged and len(result.outliers) <= 1  # clean data lose nothing
    # measured: 1.174 mm / 0.175° mean, 3.19 mm / 0.536° max; frames only 3.54 mm / 0.80°
    assert cal.mean_position < 1.3 and cal.mean_orientation < 0.23
    assert cal.max_position < 4.5 and cal.max_orientation < 0.65
    assert cal.mean_position < 0.5 * frames.mean_position
    assert cal.mean_orientation < 0.5 * frames.mean_orientation


def test_split_is_fixed() -> None:
    need("two_axis_positioner")
    train, test = split(positioner().samples)
    assert len(train) == 154 and len(test) == 51


def test_the_noise_is_estimated_in_the_frame_each_instrument_has() -> None:
    """A fixed camera (positioner) is a measurement-frame instrument, a wrist camera
    seeing a board a tool-frame one: the fit picks each by likelihood, and the estimates
    are those recorded in benchmarks/REAL_DATA.md."""
    need("two_axis_positioner")
    need("franka_fr3_wrist_camera")
    for problem, frame, sp, so in ((positioner(), "measurement", 0.231, 0.530),
                                   (franka(), "tool", 0.515, 2.21)):
        train, _ = split(problem.samples)
        res = fit(start_model(problem, train), train)
        est = res.noise
        assert est is not None
        assert est.mode == "auto" and est.converged and est.noise.frame == frame
        assert est.frame_choice.startswith("likelihood")
        assert res.sigma_position * 1e3 == pytest.approx(sp, rel=0.01)  # mm
        assert res.sigma_orientation * 1e3 == pytest.approx(so, rel=0.01)  # mrad
        assert est.chi2 == pytest.approx(est.dof, rel=1e-3)


def _hand_tuned(problem: Problem, frame: str) -> list[Errors]:
    return [noise_fit(problem, FitSpec(noise="fixed", noise_frame=frame, sigma_position=1e-3,
                                       sigma_orientation=ratio * 1e-3)) for ratio in RATIOS]


def test_wrist_camera_noise_beats_every_hand_tuned_measurement_frame_setting() -> None:
    """The Franka wrist-camera set on its fixed split: with the noise estimated (frame by
    likelihood: tool) no fixed measurement-frame setting over a 17-point grid of sigma
    ratios is better in both held-out RMS position and orientation; the orientation is
    within 1 % of the grid's best, 1.36x better than the paper's tracker noise fixed and
    5 % better than the noise estimated in the measurement frame."""
    need("franka_fr3_wrist_camera")
    problem = franka()
    default = noise_fit(problem, FitSpec())
    explicit = noise_fit(problem, FitSpec(noise_frame="tool"))
    # the same fit (from another start: the measurement frame's solution), to 0.1 %
    assert explicit.rms_position == pytest.approx(default.rms_position, rel=1e-3)
    assert explicit.rms_orientation == pytest.approx(default.rms_orientation, rel=1e-3)
    grid = _hand_tuned(problem, "measurement")
    assert not [e for e in grid if e.rms_position < default.rms_position
                and e.rms_orientation < default.rms_orientation]
    assert default.rms_orientation < 1.01 * min(e.rms_orientation for e in grid)
    assert default.rms_position < min(e.rms_position for e in grid)
    old = noise_fit(problem, FitSpec(noise="fixed"))
    assert old.rms_orientation > 1.3 * default.rms_orientation
    by_hand = noise_fit(problem, FitSpec(noise_frame="measurement"))
    assert by_hand.rms_orientation > 1.04 * default.rms_orientation
    # what the wrist camera itself measures, the board's origin seen from it: 23 % closer
    assert default.rms_seen_from_tool < 0.8 * by_hand.rms_seen_from_tool


def test_positioner_noise_is_within_noise_of_the_best_fixed_setting() -> None:
    """A fixed camera, measurement-frame noise: the estimate is within 1.5 % of the best
    fixed setting on the grid in held-out RMS position and within 0.5 % in orientation."""
    need("two_axis_positioner")
    problem = positioner()
    default = noise_fit(problem, FitSpec())
    grid = _hand_tuned(problem, "measurement")
    assert default.rms_position < 1.015 * min(e.rms_position for e in grid)
    assert default.rms_orientation < 1.005 * min(e.rms_orientation for e in grid)


def test_position_only_variants_keep_every_clean_point() -> None:
    """Each set's tool origin as a tracker's target point: the point-set frames and the
    default calibration reach the pose fits' held-out position, and set aside at most one
    point of the clean data (none at all where a stated noise is far too small)."""
    need("two_axis_positioner")
    need("franka_fr3_wrist_camera")
    for problem, held in ((positioner(), 0.45), (franka(), 1.5)):
        points = as_points(problem)
        train, test = split(points.samples)
        frames = Options(estimate_frames=True, check_orientation=False)
        result = identify(points.model, train, frames)
        assert result.frames is not None
        assert result.frames.after.rms_position < 0.01 * result.frames.before.rms_position
        from poe_calibration.core.analysis.metrics import evaluate

        mm = problem.model.metres_per_unit * 1e3
        assert evaluate(result.model, test).rms_position * mm < held  # mm, RMS
        assert len(result.outliers) <= 1
        fixed = identify(points.model, train, replace(frames, noise="fixed"))
        assert fixed.outliers == ()


# --------------------------------------- few postures, an outlier and duplicates, real

def test_a_few_real_postures_are_calibrated_not_refused() -> None:
    """13 of the Franka's postures (78 equations for the free fit's 34 parameters and the
    frames): the default does not refuse them, and on the held-out samples it is far
    better than the frames alone and no worse than the free fit forced through."""
    need("franka_fr3_wrist_camera")
    problem = franka()
    rows = slice(0, 52, 4)  # 13 postures spread over the session
    result, frames, cal = calibrated(problem, train_rows=rows)
    assert result.samples_used == 13 and result.choice is not None
    forced, _, free = calibrated(problem, Options(method="free", compliance="off",
                                                  allow_few_samples=True), train_rows=rows)
    assert cal.mean_position < 0.7 * frames.mean_position
    assert cal.mean_position < 1.05 * free.mean_position
    assert forced.samples_used == 13


def test_one_gross_real_outlier_changes_the_default_by_under_five_percent() -> None:
    """One of the positioner's camera poses 50 mm off: set aside by default, named, and
    the held-out error within 5 % of the clean set's."""
    need("two_axis_positioner")
    problem = positioner()
    _, _, clean = calibrated(problem)
    poses = problem.samples.poses.copy()
    poses[10, 2, 3] += 0.05  # m: sample 10 is in the training part (10 % 4 != 3)
    dirty = replace(problem, samples=replace(problem.samples, poses=poses))
    result, _, cal = calibrated(dirty)
    assert [o.index for o in result.outliers] == [10 - 10 // 4]  # its index in training
    assert abs(cal.mean_position / clean.mean_position - 1) < 0.05


def test_real_rows_written_twice_are_named_and_change_nothing() -> None:
    need("two_axis_positioner")
    problem = positioner()
    train, _ = split(problem.samples)
    start = start_model(problem, train)
    twice = Samples.concatenate([train, train.subset(np.arange(30))])
    once, again = identify(start, train), identify(start, twice)
    assert [d.first for d in again.duplicates] == list(range(30))
    assert again.fitted == once.fitted
    theta = train.theta
    from poe_calibration.core.model.kinematics import Chain

    np.testing.assert_array_equal(Chain.from_model(again.model).forward(theta),
                                  Chain.from_model(once.model).forward(theta))


def test_no_kept_compliance_term_is_insignificant_on_real_data() -> None:
    need("franka_fr3_wrist_camera")
    for problem in (franka(),):
        result, _, _ = calibrated(problem, Options(compliance="auto"))
        comp = result.model.compliance
        if comp is not None:
            assert comp.sigma is not None
            assert np.all(comp.coefficients > 2 * comp.sigma), comp.labels(
                problem.model.joint_names)
