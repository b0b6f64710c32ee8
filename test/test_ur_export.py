"""``convert --to ur`` against ur_description's own composition of the kinematics file.

The truth is ``test/ur_description.py``: ur_description 2.4.5's default UR5e numbers and
the link frames its xacro composes from a kinematics file. The produced file, rendered
that way, must put every link of the nominal UR5e where ur_description's default file
puts it (2 mm / 0.05 deg asked; the placement is exact), every link of a calibrated arm
within its calibration's size, and base_link -> tool0 times the tool correction must be
the calibrated model to 1e-6 mm. The TCP snippet is rendered by xacro itself.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import ur_description as ud
import yaml

from poe_calibration.cli.main import main
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import save_model
from poe_calibration.io.urdf import model_from_urdf

ASKED_M, ASKED_RAD = 2e-3, np.radians(0.05)  # every nominal link within this of the default


@pytest.fixture(scope="module")
def nominal() -> Model:
    """ur_description's UR5e (base_link -> tool0) in mm, without its masses' term."""
    return replace(model_from_urdf(ud.urdf(), "base_link", "tool0", length_unit="mm"),
                   compliance=None)


def calibrated(nominal: Model, tool: np.ndarray | None = None) -> Model:
    """A seeded 'calibrated' UR5e: each twist and the tool moved by a small rigid motion
    (0.5 mm, 1 mrad per component), then an optional TCP beyond tool0."""
    rng = np.random.default_rng(3)
    joints = tuple(replace(j, twist=se3.adjoint(se3.exp(np.r_[rng.normal(0, 0.5, 3),
                                                              rng.normal(0, 1e-3, 3)]))
                           @ j.twist) for j in nominal.joints)
    moved = se3.exp(np.r_[rng.normal(0, 0.5, 3), rng.normal(0, 1e-3, 3)]) @ nominal.tool
    return replace(nominal, joints=joints, tool=moved if tool is None else moved @ tool)


def export(tmp_path: Path, model: Model, *extra: str, name: str = "ur") -> dict:
    source, out = tmp_path / f"{name}_model.yaml", tmp_path / f"{name}_kinematics.yaml"
    save_model(source, model)
    assert main(["convert", str(source), str(out), "--to", "ur", *extra]) == 0
    return yaml.safe_load(out.read_text())


def default_file(tmp_path: Path) -> Path:
    path = tmp_path / "default_kinematics.yaml"
    path.write_text(yaml.safe_dump(ud.DEFAULT_UR5E))
    return path


def correction(data: dict) -> np.ndarray:
    c = data["tool0_correction"]
    return se3.pose_rpy([c["x"], c["y"], c["z"]], [c["roll"], c["pitch"], c["yaw"]])


@pytest.mark.parametrize("template", [False, True])
def test_nominal_links_are_ur_descriptions_defaults(nominal: Model, tmp_path: Path,
                                                    template: bool) -> None:
    extra = ["--template", str(default_file(tmp_path))] if template else []
    data = export(tmp_path, nominal, *extra)
    offsets = ud.frame_offsets(ud.link_frames(data), ud.link_frames(ud.DEFAULT_UR5E))
    assert set(offsets) >= {*ud.LINKS, "base_link_inertia", "flange", "tool0"}
    for link, (shift, turn) in offsets.items():
        assert shift < ASKED_M and turn < ASKED_RAD, (link, shift, turn)
        assert shift < 1e-12 and turn < 1e-12, (link, shift, turn)  # exact, in fact
    np.testing.assert_allclose(correction(data), np.eye(4), atol=1e-12)
    assert data["kinematics"]["hash"] != ud.DEFAULT_UR5E["kinematics"]["hash"]


def _size(a: Model, b: Model) -> tuple[float, float]:
    """How far a calibration moved the tool over the workspace: largest position (m)
    and orientation (rad) change between the two models."""
    theta = random_theta(a, 500, np.random.default_rng(1))
    ga, gb = Chain.from_model(a).forward(theta), Chain.from_model(b).forward(theta)
    shift = np.linalg.norm(ga[:, :3, 3] - gb[:, :3, 3], axis=1).max() * a.metres_per_unit
    turn = se3.rotation_angle(np.swapaxes(ga[:, :3, :3], 1, 2) @ gb[:, :3, :3]).max()
    return float(shift), float(turn)


@pytest.mark.parametrize("template", [False, True])
def test_calibrated_links_move_by_the_calibrations_size(nominal: Model, tmp_path: Path,
                                                        template: bool) -> None:
    model = calibrated(nominal)
    extra = ["--template", str(default_file(tmp_path))] if template else []
    data = export(tmp_path, model, *extra)
    size, turn_size = _size(nominal, model)
    offsets = ud.frame_offsets(ud.link_frames(data), ud.link_frames(ud.DEFAULT_UR5E))
    for link, (shift, turn) in offsets.items():
        assert shift <= size and turn <= turn_size, (link, shift, size, turn, turn_size)
    assert max(s for s, _ in offsets.values()) < 2e-3  # mm-sized, never a segment's length


@pytest.mark.parametrize("template", [False, True])
def test_tool0_times_the_correction_is_the_calibrated_model(nominal: Model, tmp_path: Path,
                                                            template: bool) -> None:
    """With a TCP 150 mm beyond tool0, tilted: the correction carries it and no link
    frame slides towards it."""
    tcp = se3.exp(np.array([10.0, -5.0, 150.0, 0.1, -0.2, 0.3]))
    model = calibrated(nominal, tcp)
    extra = ["--template", str(default_file(tmp_path))] if template else []
    data = export(tmp_path, model, *extra)
    theta = random_theta(model, 50, np.random.default_rng(2))
    truth = Chain.from_model(model).forward(theta)
    fix = correction(data)
    for q, g in zip(theta, truth, strict=True):
        ours = ud.link_frames(data, q)["tool0"] @ fix
        np.testing.assert_allclose(ours[:3, 3] * 1e3, g[:3, 3], atol=1e-6)  # mm
        np.testing.assert_allclose(ours[:3, :3], g[:3, :3], atol=1e-9)
    pose = np.array(data["tcp"]["pose"])
    np.testing.assert_allclose(se3.exp(np.r_[se3.log(fix)[:3] * 0, pose[3:]])[:3, :3],
                               fix[:3, :3], atol=1e-12)
    np.testing.assert_allclose(pose[:3], fix[:3, 3], atol=1e-15)
    if template:  # at ur_description's defaults, the correction is the TCP to ~mm
        np.testing.assert_allclose(fix[:3, 3] * 1e3, tcp[:3, 3], atol=5.0)
    [entry] = yaml.safe_load((tmp_path / "ur_kinematics.tf_static.yaml").read_text()
                             )["transforms"]
    assert (entry["parent"], entry["child"]) == ("tool0", "tool0_calibrated")
    np.testing.assert_allclose(se3.from_pose(np.array(entry["translation"]),
                                             np.array(entry["rotation"])), fix, atol=1e-12)


def test_the_tcp_snippet_renders_with_xacro(nominal: Model, tmp_path: Path) -> None:
    """xacro includes OUT.tcp.xacro in a description and calls its macro, plain and
    with a tf_prefix: the fixed joint is the correction."""
    import xml.etree.ElementTree as ET

    try:
        import xacro  # a test dependency (requirements.txt, package.xml)
    except ImportError:
        pytest.skip("xacro is not installed (pip install xacro)")

    data = export(tmp_path, calibrated(nominal, se3.exp(np.array([0, 0, 80.0, 0, 0.5, 0]))))
    top = tmp_path / "robot.urdf.xacro"
    top.write_text('<?xml version="1.0"?>\n<robot name="r" xmlns:xacro="http://wiki.ros.org/'
                   'xacro">\n<xacro:include filename="ur_kinematics.tcp.xacro"/>\n'
                   '<link name="tool0"/><link name="left_tool0"/>\n'
                   '<xacro:calibrated_tcp/>\n<xacro:calibrated_tcp tf_prefix="left_"/>\n'
                   '</robot>\n')
    root = ET.fromstring(xacro.process_file(str(top)).toxml())
    joints = {j.get("name"): j for j in root.iter("joint")}
    for prefix in ("", "left_"):
        joint = joints[f"{prefix}tool0-tool0_calibrated"]
        assert joint.find("parent").get("link") == f"{prefix}tool0"
        assert joint.find("child").get("link") == f"{prefix}tool0_calibrated"
        origin = joint.find("origin")
        g = se3.pose_rpy([float(x) for x in origin.get("xyz").split()],
                         [float(x) for x in origin.get("rpy").split()])
        np.testing.assert_allclose(g, correction(data), atol=1e-12)


@pytest.mark.parametrize(("option", "value", "expect"), [
    ("--tip-link", "flange", "tool0"), ("--tip-link", "tcp", "tool0_correction"),
    ("--base-link", "base", "base_link")])
def test_another_chain_is_refused_with_the_reason(nominal: Model, tmp_path: Path, capsys,
                                                  option: str, value: str,
                                                  expect: str) -> None:
    source, out = tmp_path / "ur.yaml", tmp_path / "k.yaml"
    save_model(source, nominal)
    assert main(["convert", str(source), str(out), "--to", "ur", option, value]) == 2
    err = capsys.readouterr().err
    assert f"{option} {value}" in err and expect in err and "Traceback" not in err
    assert not out.exists()


def test_a_template_of_another_ur_type_is_refused(nominal: Model, tmp_path: Path,
                                                  capsys) -> None:
    """A UR10e-sized file (longer shoulder and arm) for a UR5e: refused naming the joint;
    and a UR5e from UR's DH table, whose frame is base_link_inertia, likewise."""
    other = yaml.safe_load(yaml.safe_dump(ud.DEFAULT_UR5E))
    other["kinematics"]["shoulder"]["z"] = 0.1807
    other["kinematics"]["forearm"]["x"] = -0.6127
    path = tmp_path / "ur10e.yaml"
    path.write_text(yaml.safe_dump(other))
    source, out = tmp_path / "ur.yaml", tmp_path / "k.yaml"
    save_model(source, nominal)
    assert main(["convert", str(source), str(out), "--to", "ur", "--template", str(path)]) == 2
    err = capsys.readouterr().err
    assert "shoulder_lift_joint" in err and "another UR type" in err and not out.exists()
    import ur5e

    save_model(source, replace(ur5e.nominal(), joints=tuple(
        replace(j, name=n) for j, n in zip(ur5e.nominal().joints, ud.JOINTS, strict=True))))
    assert main(["convert", str(source), str(out), "--to", "ur", "--template",
                 str(default_file(tmp_path))]) == 2
    assert "base_link_inertia" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize(("edit", "field"), [
    (lambda k: k["kinematics"]["wrist_2"].pop("roll"), "kinematics.wrist_2.roll"),
    (lambda k: k["kinematics"]["forearm"].update(x="far"), "kinematics.forearm.x"),
    (lambda k: k.pop("kinematics"), "field kinematics")])
def test_a_bad_template_names_the_file_and_field(nominal: Model, tmp_path: Path, capsys,
                                                 edit, field: str) -> None:
    bad = yaml.safe_load(yaml.safe_dump(ud.DEFAULT_UR5E))
    edit(bad)
    path = tmp_path / "bad_kinematics.yaml"
    path.write_text(yaml.safe_dump(bad))
    source, out = tmp_path / "ur.yaml", tmp_path / "k.yaml"
    save_model(source, nominal)
    assert main(["convert", str(source), str(out), "--to", "ur", "--template", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and field in err and "Traceback" not in err and not out.exists()
