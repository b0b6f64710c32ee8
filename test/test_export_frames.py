"""Exports reach the robot in its base frame: a tracker 2.5 m and 30 deg from the base.

ur_description's UR5e and an iiwa-like 7R arm (fixtures written here from published
numbers), their true robots a seeded perturbation, measured by a tracker that stands
2.5 m from the base and is turned 30 deg. ``calibrate`` without ``--estimate-frames``
gives a result in the tracker frame: every export of it is refused (exit 2, the fix
named, no file), or written as it is with ``--measurement-is-base``. With
``--estimate-frames`` every export is in base_link: its forward kinematics are the true
robot's in the base frame to the calibration's accuracy, and the transform written
beside it, composed with it, is the result exactly.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import iiwa
import numpy as np
import pytest
import ur_description as ud
import yaml

from poe_calibration.core.measurement.frames import express_in
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Measurement, Model, random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.core.spatial import se3
from poe_calibration.io.dh import load_dh
from poe_calibration.io.model_yaml import load_model, save_model
from poe_calibration.io.samples_csv import write_samples_csv
from poe_calibration.io.urdf import model_from_urdf, urdf_forward

TRACKER = se3.exp(np.array([0.0, 0, 0, 0, 0, np.radians(30.0)]))
TRACKER[:3, 3] = [1500.0, -2000.0, 0.0]  # mm: 2.5 m from the base
ACCURACY_MM = 0.05  # a calibrated export against the truth


def perturbed(model: Model, seed: int) -> Model:
    rng = np.random.default_rng(seed)
    joints = tuple(replace(j, twist=se3.adjoint(se3.exp(np.r_[rng.normal(0, 0.3, 3),
                                                              rng.normal(0, 5e-4, 3)]))
                           @ j.twist) for j in model.joints)
    tool = se3.exp(np.r_[rng.normal(0, 0.3, 3), rng.normal(0, 5e-4, 3)]) @ model.tool
    return replace(model, joints=joints, tool=tool)


def run(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "poe_calibration.cli.main",
                           *map(str, args)], capture_output=True, text=True, timeout=600)


ROBOTS = {"ur5e": (ud.urdf, "base_link", "tool0"),
          "iiwa": (iiwa.urdf, "iiwa_link_0", "iiwa_link_ee")}


@pytest.fixture(scope="module", params=list(ROBOTS))
def robot(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The robot's URDF, nominal (mm), truth, tracker samples, and the two results."""
    name = request.param
    make, base, tip = ROBOTS[name]
    folder = tmp_path_factory.mktemp(name)
    template = folder / f"{name}.urdf"
    template.write_text(make())
    nominal = replace(model_from_urdf(template, base, tip, length_unit="mm"),
                      measurement=Measurement(0.02, 2e-4))
    truth = perturbed(replace(nominal, compliance=None), 11)
    rng = np.random.default_rng(5)
    theta = random_theta(nominal, 60, rng)
    seen = express_in(truth, se3.inverse(TRACKER))  # the true robot, in the tracker frame
    samples = Samples(nominal.joint_names, theta, measure(seen, theta, 0.02, 2e-4, rng))
    model_path, csv = folder / "nominal.yaml", folder / "samples.csv"
    save_model(model_path, nominal)
    write_samples_csv(csv, samples, "mm")
    out = {"name": name, "folder": folder, "template": template, "base": base, "tip": tip,
           "nominal": nominal, "truth": truth}
    for label, extra in (("estimated", ["--estimate-frames"]), ("tracker", ["--no-scale-check"])):
        result = folder / f"{label}.yaml"
        proc = run("calibrate", model_path, csv, "--compliance", "off", "--output", result,
                   *extra)
        assert proc.returncode == 0, proc.stderr
        out[label] = result
    return out


KINDS = ("urdf", "template", "joint-origins", "ur", "dh", "mdh", "model")


def convert(robot: dict, source: Path, kind: str, *extra: str
            ) -> tuple[subprocess.CompletedProcess[str], Path]:
    folder = robot["folder"]
    suffix = ".urdf" if kind in ("urdf", "template") else ".yaml"
    out = folder / f"{source.stem}_{kind}{suffix}"
    args: list[object] = ["convert", source, out]
    if kind == "template":
        args += ["--template", robot["template"], "--base-link", robot["base"], "--tip-link",
                 robot["tip"]]
    elif kind != "urdf":
        args += ["--to", kind]
    return run(*args, *extra), out


def export_forward(robot: dict, kind: str, out: Path, theta: np.ndarray) -> np.ndarray:
    """base -> tool (m) of the written file, read with this kind's own rules."""
    if kind == "urdf":
        return urdf_forward(out.read_text(), "base_link", "tool0", theta)
    if kind == "template":
        return urdf_forward(out.read_text(), robot["base"], robot["tip"], theta)
    if kind == "joint-origins":
        from test_joint_origins import _forward

        data = yaml.safe_load(out.read_text())
        return np.array([_forward(data, q) for q in theta])
    if kind == "ur":
        data = yaml.safe_load(out.read_text())
        c = data["tool0_correction"]
        fix = se3.pose_rpy([c["x"], c["y"], c["z"]], [c["roll"], c["pitch"], c["yaw"]])
        return np.array([ud.link_frames(data, q)["tool0"] @ fix for q in theta])
    if kind in ("dh", "mdh"):
        g = load_dh(out).forward(theta)
    else:
        g = Chain.from_model(load_model(out)).forward(theta)
    g[:, :3, 3] *= 1e-3
    return g


def rigid_difference(ours: np.ndarray, want: np.ndarray) -> tuple[float, float, float]:
    """(shift mm, turn rad) of the rigid base change X (with a tool change Y) that best
    maps the export's poses (m) onto the truth's (mm), and the largest position error
    (mm) left after it."""
    from poe_calibration.core.measurement.frames import closed_form

    mm = ours.copy()
    mm[:, :3, 3] *= 1e3
    x, y = closed_form(mm, want)
    left = np.linalg.norm((x @ mm @ y)[:, :3, 3] - want[:, :3, 3], axis=1).max()
    return (float(np.linalg.norm(x[:3, 3])), float(se3.rotation_angle(x[:3, :3])),
            float(left))


@pytest.mark.parametrize("kind", KINDS)
def test_a_tracker_frame_result_is_refused(robot: dict, kind: str) -> None:
    if kind == "ur" and robot["name"] != "ur5e":
        pytest.skip("--to ur is for the UR arm")
    proc, out = convert(robot, robot["tracker"], kind)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and str(robot["tracker"]) in proc.stderr
    assert "--estimate-frames" in proc.stderr and "--measurement-is-base" in proc.stderr
    assert "2500 mm and 30 deg" in proc.stderr, proc.stderr
    assert not out.exists() and not out.with_name(f"{out.stem}.tf_static.yaml").exists()


@pytest.mark.parametrize("kind", KINDS)
def test_an_estimated_frame_result_is_written_in_the_base_frame(robot: dict,
                                                                kind: str) -> None:
    if kind == "ur" and robot["name"] != "ur5e":
        pytest.skip("--to ur is for the UR arm")
    proc, out = convert(robot, robot["estimated"], kind)
    assert proc.returncode == 0, proc.stderr
    assert "base frame" in proc.stdout and "Gimbal" not in proc.stderr
    truth = robot["truth"]
    theta = random_theta(truth, 100, np.random.default_rng(8))
    ours = export_forward(robot, kind, out, theta)
    want = Chain.from_model(truth).forward(theta)
    # in base_link: the tracker's 2.5 m are gone; what is left is the part of the
    # truth's base error that no tracker tells from a rigid move of the whole robot
    shift, turn, residual = rigid_difference(ours, want)
    assert shift < 2.0 and turn < np.radians(0.1), (shift, np.degrees(turn))
    assert residual < ACCURACY_MM, residual
    # the transform beside it: the estimated one, near the true tracker, and with the
    # export exactly the result
    entries = yaml.safe_load(out.with_name(f"{out.stem}.tf_static.yaml").read_text()
                             )["transforms"]
    child = robot["base"] if kind == "template" else "base_link"  # the chain's base link
    assert (entries[0]["parent"], entries[0]["child"]) == ("measurement", child)
    base = se3.from_pose(np.array(entries[0]["translation"]), np.array(entries[0]["rotation"]))
    assert np.linalg.norm(base[:3, 3] * 1e3 - TRACKER[:3, 3]) < 2.0  # mm
    assert se3.rotation_angle(base[:3, :3].T @ TRACKER[:3, :3]) < np.radians(0.1)
    result = Chain.from_model(load_model(robot["estimated"])).forward(theta)
    composed = base @ ours
    np.testing.assert_allclose(composed[:, :3, 3] * 1e3, result[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(composed[:, :3, :3], result[:, :3, :3], atol=1e-9)


def test_template_joints_stay_where_the_description_has_them(robot: dict) -> None:
    """The rewritten template's first joint is the nominal's (vertical, at the base),
    to the calibration's size, not the tracker's 2.5 m away."""
    proc, out = convert(robot, robot["estimated"], "template")
    assert proc.returncode == 0, proc.stderr
    child = "shoulder_link" if robot["name"] == "ur5e" else "iiwa_link_1"
    zero = np.zeros((1, robot["nominal"].n))
    ours = urdf_forward(out.read_text(), robot["base"], child, zero)[0]
    nominal = urdf_forward(robot["template"].read_text(), robot["base"], child, zero)[0]
    assert np.linalg.norm(ours[:3, 3] - nominal[:3, 3]) < 2e-3, ours[:3, 3]
    assert ours[:3, 2] @ nominal[:3, 2] > np.cos(np.radians(0.1))
    text = out.read_text()  # the template's links are kept
    assert text.count("<inertial>") == robot["template"].read_text().count("<inertial>") > 0


def test_measurement_is_base_writes_the_result_as_it_is(robot: dict) -> None:
    proc, out = convert(robot, robot["tracker"], "urdf", "--measurement-is-base")
    assert proc.returncode == 0, proc.stderr
    assert "--measurement-is-base" in proc.stderr  # said, never silent
    theta = random_theta(robot["nominal"], 20, np.random.default_rng(2))
    result = Chain.from_model(load_model(robot["tracker"])).forward(theta)
    np.testing.assert_allclose(export_forward(robot, "urdf", out, theta)[:, :3, 3] * 1e3,
                               result[:, :3, 3], atol=1e-6)
    assert not out.with_name(f"{out.stem}.tf_static.yaml").exists()


def test_the_result_says_where_the_base_is(robot: dict) -> None:
    cal = yaml.safe_load(robot["tracker"].read_text())["calibration"]
    aligned = cal["base_alignment"]
    assert set(aligned) >= {"base", "tool", "base_shift", "base_turn_deg",
                            "residual_rms_position", "poses", "unit"}
    assert abs(aligned["base_shift"] - 2500.0) < 2.0 and abs(aligned["base_turn_deg"] - 30) < 0.1
    assert aligned["residual_rms_position"] < 5.0  # mm: the calibration, not the frame
    assert "frames" not in cal
    est = yaml.safe_load(robot["estimated"].read_text())["calibration"]
    np.testing.assert_allclose(np.array(est["frames"]["base"])[:3, 3], TRACKER[:3, 3],
                               atol=2.0)


def test_a_nominal_model_is_its_own_base_frame(robot: dict) -> None:
    """A MODEL.yaml without a calibration section (a nominal) is written as it is, no
    transform beside it; its masses place no compliance file."""
    source = robot["folder"] / "nominal.yaml"
    proc, out = convert(robot, source, "urdf")
    assert proc.returncode == 0 and "base frame" not in proc.stdout, proc.stderr
    assert not out.with_name(f"{out.stem}.tf_static.yaml").exists()
    assert not out.with_name(f"{out.stem}.compliance.yaml").exists()
    assert "terms" not in yaml.safe_load(source.read_text())["compliance"]


@pytest.mark.parametrize(("section", "value", "field"), [
    ("frames", {"base": [[1, 0, 0], [0, 1, 0]]}, "calibration.frames.base"),
    ("frames", {"base": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
     "calibration.frames.base"),
    ("frames", "here", "calibration.frames"),
    ("base_alignment", {"base": "identity"}, "calibration.base_alignment.base")])
def test_a_malformed_frame_field_names_the_file_and_field(robot: dict, section: str,
                                                          value: object,
                                                          field: str) -> None:
    data = yaml.safe_load(robot["tracker"].read_text())
    data["calibration"][section] = value
    bad = robot["folder"] / "bad_result.yaml"
    bad.write_text(yaml.safe_dump(data))
    proc, out = convert(robot, bad, "urdf")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert str(bad) in proc.stderr and f"field {field}" in proc.stderr, proc.stderr
    assert not out.exists()


def test_the_measurement_frame_is_named_as_asked(robot: dict) -> None:
    proc, out = convert(robot, robot["estimated"], "dh", "--measurement-frame", "tracker")
    assert proc.returncode == 0, proc.stderr
    [entry] = yaml.safe_load(out.with_name(f"{out.stem}.tf_static.yaml").read_text()
                             )["transforms"]
    assert entry["parent"] == "tracker" and "--frame-id tracker" in entry["command"]
    assert "--child-frame-id base_link" in entry["command"]


def test_an_estimated_frame_that_leaves_the_base_far_is_said(robot: dict) -> None:
    """A frames.base that does not take the tracker out (here the identity) is applied
    as given, and convert says how far the nominal's base still is."""
    data = yaml.safe_load(robot["tracker"].read_text())
    data["calibration"]["frames"] = {"base": np.eye(4).tolist()}
    odd = robot["folder"] / "odd_result.yaml"
    odd.write_text(yaml.safe_dump(data))
    proc, _ = convert(robot, odd, "urdf")
    assert proc.returncode == 0, proc.stderr
    assert "still lies 2500 mm and 30 deg from the nominal's" in proc.stderr, proc.stderr
