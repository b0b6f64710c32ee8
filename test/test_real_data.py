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
    r = real_data.run(real_data.positioner(DATASETS))
    assert r["samples"] == 205 and r["test"] == 51
    assert r["converged"] and r["rank"] == r["parameters"] == 14
    cal, frames = r["calibrated_test"], r["frames_test"]
    # measured: 0.415 mm / 0.0495° mean, 0.905 mm / 0.123° max (held out)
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
    r = real_data.run(problem)
    assert r["samples"] == 114 and r["test"] == 28
    assert r["converged"] and r["rank"] == r["parameters"] == 34
    cal, frames = r["calibrated_test"], r["frames_test"]
    # measured: 1.150 mm / 0.203° mean, 4.06 mm / 0.585° max; frames only 3.54 mm / 0.80°
    assert cal.mean_position < 1.3 and cal.mean_orientation < 0.23
    assert cal.max_position < 4.5 and cal.max_orientation < 0.65
    assert cal.mean_position < 0.5 * frames.mean_position
    assert cal.mean_orientation < 0.5 * frames.mean_orientation


def test_split_is_fixed() -> None:
    _need("two_axis_positioner")
    train, test = real_data.split(real_data.positioner(DATASETS).samples)
    assert len(train) == 154 and len(test) == 51
