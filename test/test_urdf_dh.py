"""URDF and DH conversion: round trips reproduce forward kinematics to 1e-9 (eq. 1),
calibrated models write back exactly, and bad inputs raise ModelError naming the link,
joint or row."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from poe_calibration.core.model.dh import model_from_dh, model_to_dh
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ModelError
from poe_calibration.io.dh import dh_from_dict, load_dh, save_dh
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.urdf import model_from_urdf, model_to_urdf, urdf_forward

ROOT = Path(__file__).resolve().parents[1]
PI = np.pi

# The paper's 6-DoF nominal robot (Table I) as a URDF in metres, with a fixed joint in
# the middle, a rotated joint frame (pitch π/2: the rpy gimbal case) and a tool0 link.
PAPER_URDF = """<?xml version="1.0"?>
<robot name="paper_6dof">
  <!-- the paper's 6-DoF robot, nominal -->
  <link name="world"/><link name="base_link"/><link name="link1"/><link name="link2"/>
  <link name="link3"/><link name="link3_cover"/><link name="link4"/><link name="link5"/>
  <link name="link6"/><link name="tool0"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/><child link="base_link"/><origin xyz="1 2 3" rpy="0.1 0.2 0.3"/>
  </joint>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/><child link="link1"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="1" velocity="1"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.15 0 0.45"/><axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="1" velocity="1"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0 0 0.57"/><axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="1" velocity="1"/>
    <calibration rising="0.0"/>
  </joint>
  <joint name="cover" type="fixed">
    <parent link="link3"/><child link="link3_cover"/><origin xyz="0 0 0.1" rpy="0 0 0.5"/>
  </joint>
  <joint name="joint_4" type="continuous">
    <parent link="link3_cover"/><child link="link4"/><origin xyz="0 0 0.05" rpy="0 0 -0.5"/>
    <axis xyz="1 0 0"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link4"/><child link="link5"/><origin xyz="0.65 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link5"/><child link="link6"/><origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="1" velocity="1"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="link6"/><child link="tool0"/>
    <origin xyz="0 0 0.05" rpy="0 -1.5707963267948966 0"/>
  </joint>
</robot>
"""

FRANKA_MDH = [(0.333, 0, 0, 0), (0, 0, 0, -PI / 2), (0.316, 0, 0, PI / 2),
              (0, 0, 0.0825, PI / 2), (0.384, 0, -0.0825, -PI / 2), (0, 0, 0, PI / 2),
              (0, 0, 0.088, PI / 2)]
FLANGE = np.eye(4)
FLANGE[2, 3] = 0.107


def fk(model: Model, theta: np.ndarray) -> np.ndarray:
    return Chain.from_model(model).forward(theta)


def metres(model: Model, g: np.ndarray) -> np.ndarray:
    out = g.copy()
    out[..., :3, 3] *= model.metres_per_unit
    return out


def perturbed(model: Model, rng: np.random.Generator, scale_p: float,
              scale_o: float) -> Model:
    """A 'calibrated' model: every twist moved by a small random rigid motion (the
    Adjoint errors of eq. 8), and the tool too."""
    joints = []
    for j in model.joints:
        eta = np.r_[rng.normal(0, scale_p, 3), rng.normal(0, scale_o, 3)]
        joints.append(replace(j, twist=se3.adjoint(se3.exp(eta)) @ j.twist))
    eta = np.r_[rng.normal(0, scale_p, 3), rng.normal(0, scale_o, 3)]
    return replace(model, joints=tuple(joints), tool=se3.exp(eta) @ model.tool)


# ------------------------------------------------------------------------- URDF


def test_paper_urdf_reads_as_the_paper_model() -> None:
    """In base_link and mm, the URDF is the nominal model of config/paper_6dof."""
    model = model_from_urdf(PAPER_URDF, "base_link", "tool0", length_unit="mm")
    nominal = load_model(ROOT / "config/paper_6dof/nominal.yaml")
    assert model.joint_names == nominal.joint_names
    for a, b in zip(model.joints, nominal.joints, strict=True):
        np.testing.assert_allclose(a.twist, b.twist, atol=1e-9)
    np.testing.assert_allclose(model.tool, nominal.tool, atol=1e-9)
    assert model.joints[1].limits == (-1.2, 1.2)
    assert model.joints[3].limits is None  # continuous


def test_urdf_poe_urdf_round_trip() -> None:
    rng = np.random.default_rng(3)
    model = model_from_urdf(PAPER_URDF, "world", "tool0")
    theta = random_theta(model, 200, rng)
    g = fk(model, theta)
    np.testing.assert_allclose(urdf_forward(PAPER_URDF, "world", "tool0", theta), g,
                               atol=1e-9)
    text = model_to_urdf(model, PAPER_URDF, "world", "tool0")
    np.testing.assert_allclose(urdf_forward(text, "world", "tool0", theta), g, atol=1e-9)
    again = model_from_urdf(text, "world", "tool0")
    np.testing.assert_allclose(fk(again, theta), g, atol=1e-9)
    assert "<!-- the paper's 6-DoF robot, nominal -->" in text  # comments kept
    assert '<calibration rising="0.0"' in text  # calibration tags untouched


@pytest.mark.parametrize("unit", ["m", "mm"])
def test_calibrated_model_written_to_urdf_reproduces_its_fk(unit: str) -> None:
    rng = np.random.default_rng(4)
    nominal = model_from_urdf(PAPER_URDF, "base_link", "tool0", length_unit=unit)
    scale = 1.0 / nominal.metres_per_unit
    calibrated = perturbed(nominal, rng, 0.003 * scale, 0.01)
    text = model_to_urdf(calibrated, PAPER_URDF, "base_link", "tool0")
    theta = random_theta(nominal, 200, rng)
    want = metres(calibrated, fk(calibrated, theta))
    np.testing.assert_allclose(urdf_forward(text, "base_link", "tool0", theta), want,
                               atol=1e-9)
    # fixed joints other than the tool's are kept verbatim
    cover = ET.fromstring(text).find("joint[@name='cover']/origin")
    assert cover is not None and cover.attrib == {"xyz": "0 0 0.1", "rpy": "0 0 0.5"}


def test_calibrated_origins_lie_on_the_calibrated_axes_near_nominal() -> None:
    rng = np.random.default_rng(5)
    nominal = model_from_urdf(PAPER_URDF, "base_link", "tool0")
    calibrated = perturbed(nominal, rng, 0.001, 0.002)
    text = model_to_urdf(calibrated, PAPER_URDF, "base_link", "tool0")
    back = model_from_urdf(text, "base_link", "tool0")
    for a, b in zip(back.joints, calibrated.joints, strict=True):
        np.testing.assert_allclose(a.twist, b.twist, atol=1e-9)


def test_tip_on_last_joint_needs_the_tool_on_its_axis() -> None:
    nominal = model_from_urdf(PAPER_URDF, "base_link", "link6")
    rng = np.random.default_rng(6)
    calibrated = perturbed(nominal, rng, 0.001, 0.002)
    with pytest.raises(ModelError, match=r"link6.*joint_6.*off that joint's axis"):
        model_to_urdf(calibrated, PAPER_URDF, "base_link", "link6")
    same = model_to_urdf(nominal, PAPER_URDF, "base_link", "link6")
    theta = random_theta(nominal, 20, rng)
    np.testing.assert_allclose(urdf_forward(same, "base_link", "link6", theta),
                               fk(nominal, theta), atol=1e-9)


def test_prismatic_urdf_round_trip() -> None:
    text = """<robot name="gantry"><link name="a"/><link name="b"/><link name="c"/>
      <link name="d"/>
      <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 0.2 0.3" rpy="0.3 0.2 0.1"/><axis xyz="1 1 0"/>
        <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
      <joint name="turn" type="revolute"><parent link="b"/><child link="c"/>
        <origin xyz="0 0.4 0"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="lift" type="prismatic"><parent link="c"/><child link="d"/>
        <origin xyz="0.2 0 0"/><axis xyz="0 0 -1"/>
        <limit lower="0" upper="0.3" effort="1" velocity="1"/></joint>
    </robot>"""
    model = model_from_urdf(text, "a", "d", length_unit="mm")
    assert model.joints[0].limits == pytest.approx((-500.0, 500.0))
    rng = np.random.default_rng(7)
    calibrated = perturbed(model, rng, 2.0, 0.01)
    calibrated = replace(calibrated, joints=tuple(
        replace(j, twist=np.r_[j.twist[:3] / np.linalg.norm(j.twist[:3]), 0, 0, 0])
        if j.type == "prismatic" else j for j in calibrated.joints))
    out = model_to_urdf(calibrated, text, "a", "d")
    theta = random_theta(model, 50, rng)
    theta_m = theta.copy()
    theta_m[:, [0, 2]] *= 1e-3  # the URDF's prismatic coordinates are metres
    np.testing.assert_allclose(urdf_forward(out, "a", "d", theta_m),
                               metres(calibrated, fk(calibrated, theta)), atol=1e-9)


def _urdf_without(joint: str, replacement: str) -> str:
    start = PAPER_URDF.index(f'<joint name="{joint}"')
    end = PAPER_URDF.index("</joint>", start) + len("</joint>")
    return PAPER_URDF[:start] + replacement + PAPER_URDF[end:]


@pytest.mark.parametrize(("text", "base", "tip", "match"), [
    (PAPER_URDF, "base_link", "flange", "tip_link 'flange' is not a <link>"),
    (PAPER_URDF, "base", "tool0", "base_link 'base' is not a <link>"),
    (PAPER_URDF, "link3", "link1", "broken chain.*link3.*link1"),
    (_urdf_without("joint_3", ""), "base_link", "tool0", "broken chain.*'link3' has no parent"),
    (PAPER_URDF.replace('name="joint_5" type="revolute"', 'name="joint_5" type="floating"'),
     "base_link", "tool0", "joint 'joint_5': type 'floating' is not supported"),
    (PAPER_URDF.replace('name="joint_2" type="revolute"', 'name="joint_2" type="planar"'),
     "base_link", "tool0", "joint 'joint_2': type 'planar' is not supported"),
    (PAPER_URDF.replace('<axis xyz="0 1 0"/>\n    <limit lower="-2"',
                        '<axis xyz="0 1 0"/><mimic joint="joint_3"/>\n    <limit lower="-2"'),
     "base_link", "tool0", "joint 'joint_5' is a <mimic> joint"),
    (PAPER_URDF.replace('origin xyz="0.65 0 0"', 'origin xyz="0.65 zero 0"'),
     "base_link", "tool0", "joint 'joint_5' <origin xyz>: expected 3 numbers"),
    (PAPER_URDF.replace('<robot name', '<robt name').replace('</robot>', '</robt>'),
     "base_link", "tool0", "expected a <robot> root"),
    (PAPER_URDF[:-20], "base_link", "tool0", "not valid XML"),
])
def test_bad_urdf_raises_model_error(text: str, base: str, tip: str, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        model_from_urdf(text, base, tip, source="robot.urdf")


def test_model_to_urdf_refuses_what_a_urdf_cannot_hold() -> None:
    model = model_from_urdf(PAPER_URDF, "base_link", "tool0")
    with pytest.raises(ModelError, match="joint 'joint_2': a URDF cannot hold a reduction"):
        model_to_urdf(replace(model, joints=(model.joints[0],
                                             replace(model.joints[1], ratio=1.01),
                                             *model.joints[2:])),
                      PAPER_URDF, "base_link", "tool0")
    with pytest.raises(ModelError, match="are not the URDF chain's moving joints"):
        model_to_urdf(replace(model, joints=model.joints[:5]), PAPER_URDF, "base_link",
                      "tool0")


def test_urdf_file_path_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "robot.urdf"
    path.write_text(PAPER_URDF)
    assert model_from_urdf(path, "base_link", "tool0").n == 6
    assert model_from_urdf(str(path), "base_link", "tool0").n == 6
    with pytest.raises(ModelError, match=r"nothere\.urdf: cannot read"):
        model_from_urdf(tmp_path / "nothere.urdf", "base_link", "tool0")


# ------------------------------------------------------------------------- DH


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_franka_mdh_round_trip(convention: str) -> None:
    rng = np.random.default_rng(8)
    model = model_from_dh(FRANKA_MDH, "mdh", tool=FLANGE)
    theta = rng.uniform(-2.5, 2.5, (200, 7))
    g = fk(model, theta)
    table = model_to_dh(model, convention)
    np.testing.assert_allclose(table.forward(theta), g, atol=1e-9)
    np.testing.assert_allclose(fk(table.to_model(), theta), g, atol=1e-9)
    if convention == "mdh":  # the published table comes back
        np.testing.assert_allclose(table.rows[:, [0, 2, 3]],
                                   np.array(FRANKA_MDH)[:, [0, 2, 3]]
                                   + np.array([[0, 0, 0]] * 6 + [[0.107, 0, 0]]), atol=1e-12)
        np.testing.assert_allclose(table.base, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("convention", ["dh", "mdh"])
@pytest.mark.parametrize("which", ["nominal", "strict", "relax"])
def test_paper_models_to_dh_and_back(convention: str, which: str) -> None:
    rng = np.random.default_rng(9)
    model = load_model(ROOT / f"config/paper_6dof/{which}.yaml")  # mm
    theta = random_theta(model, 200, rng)
    g = fk(model, theta)
    table = model_to_dh(model, convention)
    np.testing.assert_allclose(table.forward(theta), g, atol=1e-9)
    again = model_to_dh(table.to_model(), convention)
    np.testing.assert_allclose(again.forward(theta), g, atol=1e-9)


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_calibrated_franka_to_dh(convention: str) -> None:
    """Perturbed (calibrated) twists become a DH table with the same FK."""
    rng = np.random.default_rng(10)
    model = perturbed(model_from_dh(FRANKA_MDH, "mdh", tool=FLANGE), rng, 0.002, 0.005)
    theta = rng.uniform(-2.5, 2.5, (200, 7))
    table = model_to_dh(model, convention)
    np.testing.assert_allclose(table.forward(theta), fk(model, theta), atol=1e-9)


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_dh_with_prismatic_joints_and_parallel_axes(convention: str) -> None:
    rng = np.random.default_rng(11)
    rows = [(0.4, 0.1, 0.3, 0.0), (0.0, -0.2, 0.25, 0.0), (0.1, 0.0, 0.0, PI),
            (0.05, 0.3, 0.0, 0.0)]
    base = se3.exp(np.array([0.5, -0.2, 0.1, 0.1, -0.2, 0.3]))
    tool = se3.exp(np.array([0.01, 0.02, 0.1, 0.3, 0.0, -0.2]))
    model = model_from_dh(rows, convention, joint_types=("revolute", "revolute", "prismatic",
                                                         "revolute"), base=base, tool=tool)
    theta = random_theta(model, 100, rng)
    table = model_to_dh(model, convention)
    np.testing.assert_allclose(table.forward(theta), fk(model, theta), atol=1e-9)
    np.testing.assert_allclose(fk(table.to_model(), theta), fk(model, theta), atol=1e-9)


@pytest.mark.parametrize("convention", ["dh", "mdh"])
@pytest.mark.parametrize("angle", [1e-3, 1e-4, 1e-6, 1e-12, 0.0])
def test_nearly_parallel_axes_keep_fk(convention: str, angle: float) -> None:
    """Joints 2 and 3 of the paper robot (parallel) tilted apart by ``angle``: the exact
    common normal lies ~offset/angle away (the DH singularity), FK still holds in metres
    to 1e-9 m."""
    model = model_from_urdf(PAPER_URDF, "base_link", "tool0")
    j = model.joints[2]
    twist = se3.adjoint(se3.exp(np.r_[0.0, 0, 0, angle, 0, 0])) @ j.twist
    model = replace(model, joints=(*model.joints[:2], replace(j, twist=twist),
                                   *model.joints[3:]))
    theta = random_theta(model, 100, np.random.default_rng(13))
    table = model_to_dh(model, convention)
    np.testing.assert_allclose(table.forward(theta), fk(model, theta), atol=1e-9)


def test_dh_yaml_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(12)
    model = perturbed(model_from_dh(FRANKA_MDH, "mdh", tool=FLANGE), rng, 0.001, 0.003)
    table = model_to_dh(model, "mdh")
    save_dh(tmp_path / "dh.yaml", table)
    back = load_dh(tmp_path / "dh.yaml")
    theta = rng.uniform(-2, 2, (50, 7))
    np.testing.assert_allclose(back.forward(theta), fk(model, theta), atol=1e-9)
    assert back.joint_names == model.joint_names


@pytest.mark.parametrize(("rows", "kwargs", "match"), [
    ([(0, 0, 0)], {}, "row 1: expected 4 columns"),
    ([(0, 0, 0, 0), (0, 0, 0, 0, 1)], {}, "row 2: expected 4 columns"),
    ([(0, 0, 0, 0), (0, float("nan"), 0, 0)], {}, "row 2 column theta: expected a finite"),
    ([(0, 0, float("inf"), 0)], {}, "row 1 column a: expected a finite"),
    ([(0, 0, "x", 0)], {}, "row 1: expected 4 numbers"),
    ([], {}, "rows: expected at least one row"),
    ([(0, 0, 0, 0)] * 3, {"joint_types": ("revolute",) * 2}, "3 rows but 2 joint types"),
    ([(0, 0, 0, 0)] * 2, {"joint_names": ("a",)}, "2 rows but 1 joint names"),
    ([(0, 0, 0, 0)], {"joint_types": ("helical",)}, "row 1: joint type 'helical'"),
    ([(0, 0, 0, 0)], {"convention": "craig"}, "convention: expected one of dh, mdh"),
    ([(0, 0, 0, 0)], {"base": np.eye(3)}, "base: expected a finite 4x4"),
    ([(0, 0, 0, 0)], {"tool": 2 * np.eye(4)}, "tool: expected a rigid transform"),
])
def test_bad_dh_table_raises_model_error(rows: list, kwargs: dict, match: str) -> None:
    convention = kwargs.pop("convention", "dh")
    with pytest.raises(ModelError, match=match):
        model_from_dh(rows, convention, source="table.csv", **kwargs)


@pytest.mark.parametrize(("raw", "match"), [
    ({"convention": "dh", "joints": [{"d": 0, "theta": 0, "a": 0}]},
     r"field joints\[0\].alpha: expected a finite number"),
    ({"convention": "dh", "joints": [{"d": 0, "theta": ".nan", "a": 0, "alpha": 0}]},
     r"field joints\[0\].theta"),
    ({"convention": "xx", "joints": []}, "field convention"),
    ({"convention": "mdh", "joints": []}, "field joints: expected a non-empty list"),
    ({"convention": "mdh", "units": {"length": "in"}, "joints": [{}]}, "field units.length"),
    ({"convention": "mdh", "joints": [{"d": 0, "theta": 0, "a": 0, "alpha": 0,
                                        "limits": [1, 0]}]}, r"joints\[0\].limits"),
    ({"convention": "mdh", "joints": [{"d": 0, "theta": 0, "a": 0, "alpha": 0}],
      "tool": {"position": [0, 0]}}, "field tool.position"),
])
def test_bad_dh_file_raises_model_error(raw: dict, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        dh_from_dict(raw, "robot_dh.yaml")


def test_model_to_dh_refuses_helical_and_ratios() -> None:
    model = load_model(ROOT / "config/paper_scara/nominal.yaml")
    with pytest.raises(ModelError, match="joint 'joint_1': a DH table cannot hold a reduction"):
        model_to_dh(model)
    unit = replace(model, joints=tuple(replace(j, ratio=1.0) for j in model.joints))
    with pytest.raises(ModelError, match="joint 'joint_4': a helical joint has no DH form"):
        model_to_dh(unit)


def test_urdf_generated_without_template() -> None:
    """urdf_from_model: a joint per twist, the tool as the tip link, the model's FK
    (urdf_forward, the URDF's own product of origins and motions); helical joints
    refused by name."""
    from poe_calibration.io.urdf import urdf_from_model

    model = load_model(ROOT / "config" / "paper_6dof" / "strict.yaml")
    text = urdf_from_model(model)
    theta = random_theta(model, 100, np.random.default_rng(3))
    g = urdf_forward(text, "base_link", "tool0", theta)
    expect = Chain.from_model(model).forward(theta)
    assert np.abs(g[:, :3, 3] * 1e3 - expect[:, :3, 3]).max() < 1e-9
    assert np.abs(g[:, :3, :3] - expect[:, :3, :3]).max() < 1e-12
    back = model_from_urdf(text, "base_link", "tool0", length_unit="mm")
    assert back.joint_names == model.joint_names
    assert np.allclose([j.limits for j in back.joints], [j.limits for j in model.joints],
                       rtol=0, atol=1e-15)
    scara = load_model(ROOT / "config" / "paper_scara" / "strict.yaml")
    with pytest.raises(ModelError, match="joint_4 are helical"):
        urdf_from_model(scara)
