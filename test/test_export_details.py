"""What an export says and leaves beside it: DH advice, no stray warnings, no empty
compliance files; ``calibrate --report``; models for position-only data."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import ur_description as ud
import yaml
from conftest import CONFIG

from poe_calibration.core.model.model import Joint, Model
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ModelError
from poe_calibration.io.model_yaml import load_model, model_from_dict, save_model
from poe_calibration.io.urdf import model_from_urdf


def run(*args: object) -> subprocess.CompletedProcess[str]:
    """The CLI as a user runs it, with Python's default warning filters."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    return subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", *map(str, args)],
                          capture_output=True, text=True, timeout=300, env=env)


def lift(tilt_deg: float = 0.0526) -> Model:
    """Revolute about x, a lift (prismatic) tilted ``tilt_deg`` from z, a revolute about
    z 100 mm away in the lift's tilt plane: the lift and the last axis nearly parallel."""
    a = np.radians(tilt_deg)
    w3, q3 = np.array([0, 0, 1.0]), np.array([0.0, 100, 300])
    joints = (Joint("joint_1", "revolute", np.array([0, 0, 0, 1.0, 0, 0]), limits=(-3.0, 3.0)),
              Joint("joint_2", "prismatic", np.r_[0, np.sin(a), np.cos(a), 0, 0, 0],
                    limits=(0.0, 300.0)),
              Joint("joint_3", "revolute", np.r_[-np.cross(w3, q3), w3], limits=(-3.0, 3.0)))
    tool = np.eye(4)
    tool[:3, 3] = [150, 0, 400]
    return Model("lift", joints, tool, "mm")


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_a_useless_table_names_the_prismatic_angle_and_what_helps(tmp_path: Path,
                                                                  convention: str) -> None:
    source = tmp_path / "lift.yaml"
    save_model(source, lift())
    proc = run("convert", source, tmp_path / "lift_dh.yaml", "--to", convention)
    assert proc.returncode == 0, proc.stderr
    assert "joint_2 and joint_3 are nearly parallel (0.0526 deg apart)" in proc.stderr
    assert "--method constrained" in proc.stderr and "URDF" in proc.stderr
    assert "--to mdh" not in proc.stderr and "0 deg apart" not in proc.stderr


def test_a_gimbal_lock_origin_is_written_exactly_and_silently(tmp_path: Path) -> None:
    """A tool turned 90 deg about y (pitch pi/2, where Euler angles lose yaw): no
    warning on stderr, and the written rpy rebuild the rotation."""
    model = replace(lift(0.0), tool=se3.pose_rpy([150.0, 0, 400], [0.3, np.pi / 2, 0.0]))
    source = tmp_path / "lift.yaml"
    save_model(source, model)
    for kind in ("joint-origins", "urdf"):
        out = tmp_path / f"lift_{kind}.{'urdf' if kind == 'urdf' else 'yaml'}"
        proc = run("convert", source, out, "--to", kind)
        assert proc.returncode == 0, proc.stderr
        assert "Warning" not in proc.stderr and "Gimbal" not in proc.stderr, proc.stderr
    data = yaml.safe_load((tmp_path / "lift_joint-origins.yaml").read_text())
    tip = data["joints"]["tool0_joint"]
    fixed = se3.pose_rpy(tip["xyz"], tip["rpy"])
    from test_joint_origins import _forward

    g = _forward(data, np.zeros(3))
    np.testing.assert_allclose(g[:3, :3], model.tool[:3, :3], atol=1e-15)
    assert abs(se3.rpy(fixed[:3, :3])[1] - np.pi / 2) < 1e-12


def test_urdf_masses_write_no_zero_term_and_no_compliance_file(tmp_path: Path) -> None:
    urdf = tmp_path / "ur5e.urdf"
    urdf.write_text(ud.urdf())
    model_path = tmp_path / "ur5e.yaml"
    proc = run("convert", urdf, model_path, "--base-link", "base_link", "--tip-link", "tool0")
    assert proc.returncode == 0, proc.stderr
    section = yaml.safe_load(model_path.read_text())["compliance"]
    assert "terms" not in section and len(section["masses"]) == 6
    read = model_from_urdf(urdf, "base_link", "tool0")
    back = load_model(model_path)  # the masses place the same term again
    assert back.compliance is not None and read.compliance is not None
    assert back.compliance.terms == read.compliance.terms
    for kind, out in (("urdf", tmp_path / "out.urdf"), ("dh", tmp_path / "out_dh.yaml"),
                      ("ur", tmp_path / "out_ur.yaml")):
        proc = run("convert", model_path, out, "--to", kind)
        assert proc.returncode == 0, proc.stderr
        assert "compliance" not in proc.stdout
        assert not out.with_name(f"{out.stem}.compliance.yaml").exists()


def test_calibrate_writes_replays_report(tmp_path: Path) -> None:
    report = tmp_path / "rep"
    proc = run("calibrate", CONFIG / "paper_6dof" / "nominal.yaml",
               CONFIG / "paper_6dof" / "samples_example.csv", "--output",
               tmp_path / "r.yaml", "--report", report, "--json")
    assert proc.returncode == 0, proc.stderr
    import json

    json.loads(proc.stdout)  # the JSON stays clean: the report's line is on stderr
    page = (report / "index.html").read_text()
    for heading in ("Summary", "Residuals per sample", "Held-out check",
                    "Joint corrections", "Identifiability"):
        assert f"<h2>{heading}</h2>" in page, heading
    assert "samples_example.csv" in page and "100 tool poses" in page
    assert "Samples and rejections" not in page  # a replay's session only
    assert "No held-out check" not in page


def test_position_only_models_need_no_orientation_noise() -> None:
    model = load_model(CONFIG / "paper_6dof" / "reflectors.yaml")
    assert model.targets and model.measurement is not None
    assert model.measurement.sigma_position == 0.02
    raw = yaml.safe_load((CONFIG / "paper_6dof" / "reflectors.yaml").read_text())
    assert "sigma_orientation" not in raw["measurement"]
    del raw["targets"]
    with pytest.raises(ModelError, match=r"measurement\.sigma_orientation: missing"):
        model_from_dict(raw, "poses.yaml")
