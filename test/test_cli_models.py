"""`poe-calibrate calibrate --estimate-frames --uncertainty` and `poe-calibrate convert`,
run as a user runs them (main() in this process: ``conftest.run_cli``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import CONFIG, paper
from test_cli import assert_clean_error, cli

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.core.spatial import se3
from poe_calibration.io.dh import load_dh
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import write_samples_csv

NOMINAL = CONFIG / "paper_6dof" / "nominal.yaml"


def test_frames_then_calibration_from_a_far_instrument_frame(tmp_path: Path) -> None:
    """The tracker stands 2 m and 40° away from the robot base."""
    truth = paper("6dof", "strict")
    x = se3.exp(np.array([1500.0, -800.0, 600.0, 0.3, -0.5, 0.4]))
    rng = np.random.default_rng(3)
    theta = random_theta(truth, 120, rng)
    poses = x @ measure(truth, theta, 0.02, 0.0002, rng)
    write_samples_csv(tmp_path / "far.csv", Samples(truth.joint_names, theta, poses), "mm")
    out = tmp_path / "r.yaml"
    proc = cli("calibrate", str(NOMINAL), str(tmp_path / "far.csv"), "--estimate-frames",
               "--uncertainty", "--output", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "frames: instrument<-base moved" in proc.stdout
    # the strict robot keeps its relations: the model choice takes the constrained fit
    assert "model (auto): constrained (declared relations)" in proc.stdout
    result = load_model(out)
    unc = result.extra["calibration"]["uncertainty"]
    assert 0.7 < unc["s2"] < 1.3  # the stated noise is the simulated one
    assert unc["predicted_position_std"]["median"] < 0.02  # mm
    # calibrated, in the tracker frame: compare with the truth moved by x
    check = random_theta(truth, 300, np.random.default_rng(4))
    g_true = x @ Chain.from_model(truth).forward(check)
    g_cal = Chain.from_model(result).forward(check)
    assert np.abs(g_cal[:, :3, 3] - g_true[:, :3, 3]).max() < 0.1  # mm


def test_convert_model_to_dh_and_back(tmp_path: Path) -> None:
    for kind in ("dh", "mdh"):
        out = tmp_path / f"{kind}.yaml"
        proc = cli("convert", str(NOMINAL), str(out), "--to", kind)
        assert proc.returncode == 0, proc.stderr
        table = load_dh(out)
        back = table.to_model()
        theta = random_theta(back, 100, np.random.default_rng(1))
        assert model_error(back, load_model(NOMINAL), theta).max() < 1e-9
        again = tmp_path / f"{kind}_model.yaml"
        assert cli("convert", str(out), str(again)).returncode == 0
        assert model_error(load_model(again), load_model(NOMINAL), theta).max() < 1e-9


def test_convert_errors_exit_2(tmp_path: Path) -> None:
    # without a template a URDF is generated; a template needs its chain's links named
    assert_clean_error(cli("convert", str(NOMINAL), str(tmp_path / "x.urdf"), "--template",
                           str(tmp_path / "t.urdf")), "--base-link", "--tip-link")
    scara = NOMINAL.parent.parent / "paper_scara" / "nominal.yaml"
    assert_clean_error(cli("convert", str(scara), str(tmp_path / "s.urdf")), "helical")
    (tmp_path / "bad.urdf").write_text("<robot name='r'><link name='a'/></robot>")
    assert_clean_error(cli("convert", str(tmp_path / "bad.urdf"), str(tmp_path / "m.yaml"),
                           "--base-link", "a", "--tip-link", "tool0"), "tool0")
    assert cli("convert", "--help").returncode == 0
