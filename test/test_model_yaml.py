"""Model files: exact round trips, and bad input named by file and field."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIG, paper

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import Relations, violation
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.errors import ModelError
from poe_calibration.io.model_yaml import load_model, model_to_dict, save_model


def test_round_trip_is_exact(tmp_path: Path, scara) -> None:
    model = scara["strict"]
    save_model(tmp_path / "m.yaml", model)
    back = load_model(tmp_path / "m.yaml")
    theta = random_theta(model, 50, np.random.default_rng(0))
    np.testing.assert_allclose(Chain.from_model(back).forward(theta),
                               Chain.from_model(model).forward(theta), atol=1e-12)
    assert model_to_dict(back) == model_to_dict(model)


def test_strict_paper_models_keep_their_relations_exactly_and_stay_near_the_table(
        six_dof, scara) -> None:
    for models in (six_dof, scara):
        strict = models["strict"]
        assert violation(Chain.from_model(strict), Relations.from_model(strict)) < 1e-11
    # Table I, joint 2 of the strict row: within the 4-decimal rounding's reach
    table = np.array([-456.2702, 7.1714, 153.1302, 0.0120, 0.9998, -0.0109])
    assert np.abs(six_dof["strict"].joints[1].twist - table).max() < 0.1


def test_result_file_is_a_model_file(tmp_path: Path, six_dof) -> None:
    from poe_calibration.io.result import save_result
    nominal, truth = six_dof["nominal"], six_dof["strict"]
    theta = random_theta(nominal, 40, np.random.default_rng(1))
    res = fit(nominal, Samples(nominal.joint_names, theta,
                                    Chain.from_model(truth).forward(theta)))
    save_result(tmp_path / "r.yaml", res)
    back = load_model(tmp_path / "r.yaml")
    assert back.extra["calibration"]["rank"] == 30
    np.testing.assert_allclose(Chain.from_model(back).forward(theta), truth_poses(truth, theta),
                               atol=1e-8)


def truth_poses(truth, theta):
    return Chain.from_model(truth).forward(theta)


def edited(tmp_path: Path, change) -> Path:
    raw = yaml.safe_load((CONFIG / "paper_6dof" / "nominal.yaml").read_text())
    change(raw)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _set(raw, keys, value):
    node = raw
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value


BAD = {
    "non-unit axis": (lambda r: _set(r, ["joints", 1, "twist"], [-450, 0, 150, 0, 1.2, 0]),
                      r"joints\[1\].twist \(joint_2\).*unit vector, \|ω\| = 1.2"),
    "revolute pitch": (lambda r: _set(r, ["joints", 0, "twist"], [0, 0, 5, 0, 0, 1]),
                       r"joints\[0\].twist.*zero pitch.*helical"),
    "unknown joint in constraint": (
        lambda r: _set(r, ["constraints", 0, "joints"], ["joint_1", "elbow"]),
        r"constraints\[0\].joints: unknown joint 'elbow'"),
    "bad type": (lambda r: _set(r, ["joints", 2, "type"], "spherical"),
                 r"joints\[2\].type: expected one of revolute, prismatic, helical"),
    "missing tool": (lambda r: r.pop("tool"), "field tool: missing"),
    "bad unit": (lambda r: _set(r, ["units", "length"], "inch"), "units.length"),
    "short twist": (lambda r: _set(r, ["joints", 3, "twist"], [1, 2, 3]),
                    r"joints\[3\].twist: expected a list of 6 numbers"),
    "NaN": (lambda r: _set(r, ["joints", 3, "twist"], [0, float("nan"), 0, 1, 0, 0]),
            r"joints\[3\].twist: expected finite numbers"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_model_files_name_file_and_field(tmp_path: Path, case: str) -> None:
    change, pattern = BAD[case]
    path = edited(tmp_path, change)
    with pytest.raises(ModelError, match=pattern) as err:
        load_model(path)
    assert str(path) in str(err.value)


def test_contradictory_constraint_is_refused(tmp_path: Path) -> None:
    path = edited(tmp_path, lambda r: _set(r, ["constraints", 0, "type"], "parallel"))
    model = load_model(path)
    theta = random_theta(model, 20, np.random.default_rng(0))
    samples = Samples(model.joint_names, theta, Chain.from_model(model).forward(theta))
    with pytest.raises(ModelError, match=r"joint_1 and joint_2 are declared parallel but their "
                                         r"axes are 90\.00° from parallel"):
        fit(model, samples, FitSpec(method="constrained"))
    fit(model, samples, FitSpec(method="free"))  # the free method ignores relations


def test_unreadable_and_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="cannot read the model file"):
        load_model(tmp_path / "missing.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("joints: [\n  - name: a\n")
    with pytest.raises(ModelError, match=r"broken.yaml:\d+: not valid YAML"):
        load_model(bad)


def test_paper_models_load() -> None:
    for robot in ("6dof", "scara"):
        for variant in ("nominal", "strict", "relax"):
            assert paper(robot, variant).n in (6, 4)


def test_a_change_of_length_unit_keeps_the_noise_frame_and_axes() -> None:
    """Measurement.scaled (model_in_metres, msg_to_model): the position sigmas, per axis
    too, change with the length unit; the frame and the orientation sigmas do not."""
    from poe_calibration.core.model.model import Measurement
    from poe_calibration.ros.conversions import model_in_metres

    mm = Measurement(0.05, 2e-4, noise_frame="tool", position_axes=(0.02, 0.05, 0.07),
                     orientation_axes=(1e-4, 2e-4, 3e-4))
    metres = mm.scaled(1e-3)
    assert metres.noise_frame == "tool" and metres.orientation_axes == mm.orientation_axes
    np.testing.assert_allclose(metres.position_sigmas(), [2e-5, 5e-5, 7e-5], rtol=1e-15)
    assert metres.sigma_position == pytest.approx(5e-5, rel=1e-15)
    model = replace(paper("6dof", "nominal"), measurement=mm)
    assert model_in_metres(model).measurement == metres


def test_joint_si_scale_converts_only_prismatic_coordinates() -> None:
    # the SCARA file is in mm: its prismatic joint moves in mm, the others in rad
    scara = paper("scara", "nominal")
    types = [j.type for j in scara.joints]
    assert scara.length_unit == "mm" and "prismatic" in types
    want = [1e-3 if t == "prismatic" else 1.0 for t in types]
    np.testing.assert_array_equal(scara.joint_si_scale, want)
    metres = replace(scara, length_unit="m")
    assert metres.joint_si_scale.tolist() == [1.0] * scara.n
