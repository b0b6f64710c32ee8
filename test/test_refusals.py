"""No silent wrong model: the everyday file mistakes, made on a UR5e written from its
published DH table (test/ur5e.py, a robot nothing else here was tuned to), are refused
with exit 2 and one line naming the mistake and the fix, or explained on stderr and in
RESULT.yaml; the overrides let a user who means it through; the shipped examples and
the real data pass every check without one."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import ur5e
import yaml
from conftest import CONFIG, ROOT, paper, run_cli

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement import sanity
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.errors import InsufficientDataError, SampleError
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

EXE = shutil.which("poe-calibrate", path=str(Path(sys.executable).parent)) or "poe-calibrate"


def console(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """The installed ``poe-calibrate`` as a user runs it."""
    return subprocess.run([EXE, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env=os.environ | {"PYTHONWARNINGS": "ignore"}, timeout=300)


def refused(proc: subprocess.CompletedProcess[str], *fragments: str) -> str:
    """Exit 2, no traceback, one line on stderr holding ``fragments``; that line."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def tool_error(model, true, n: int = 300) -> float:
    """Largest tool-position distance (mm) between ``model`` and the true robot."""
    theta = random_theta(true, n, np.random.default_rng(99))
    a, b = Chain.from_model(model).forward(theta), Chain.from_model(true).forward(theta)
    return float(np.max(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)))


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The UR5e, its true robot, 60 good samples and 60 held out, as files."""
    folder = tmp_path_factory.mktemp("ur5e")
    nominal = ur5e.nominal()
    true = ur5e.truth(nominal)
    calib = ur5e.poses(nominal, true, 60, 1)
    held = ur5e.poses(nominal, true, 40, 2)
    model_path, csv = ur5e.write_files(folder, nominal, calib, "ur5e")
    write_samples_csv(folder / "held.csv", held, "mm")
    return {"folder": folder, "nominal": nominal, "truth": true, "calib": calib,
            "model": model_path, "csv": csv, "held": folder / "held.csv"}


# ----------------------------------------------------------------------------- the core


def test_good_samples_pass_and_the_fit_recovers_the_robot(robot) -> None:
    """The checks let the right data through (no false alarm) and the fit is right."""
    sanity.check_samples(robot["nominal"], robot["calib"])
    res = fit(robot["nominal"], robot["calib"])
    assert tool_error(robot["nominal"], robot["truth"]) > 1.0  # mm: worth calibrating
    assert tool_error(res.model, robot["truth"]) < 0.05


def test_degrees_are_refused_with_the_joint_and_the_fix(robot) -> None:
    degrees = replace(robot["calib"], theta=np.degrees(robot["calib"].theta))
    with pytest.raises(SampleError, match=r"degrees\? .* convert the joint columns to rad"):
        sanity.check_samples(robot["nominal"], degrees)
    # a value beyond the limits degrees do not explain is refused, not called degrees
    wild = robot["calib"].theta.copy()
    wild[3, 2] = 1e4
    with pytest.raises(SampleError, match="joint_3 reaches 1e\\+04 at sample 4") as info:
        sanity.check_joints(robot["nominal"], replace(robot["calib"], theta=wild))
    assert "degrees?" not in str(info.value)


def test_swapped_quaternions_are_told_apart_from_a_wrong_frame(robot) -> None:
    """The check does not depend on the frames: a model whose base and tool are far
    from the samples' passes, the same samples with w,x,y,z quaternions do not."""
    nominal, samples = robot["nominal"], robot["calib"]
    rng = np.random.default_rng(5)
    from poe_calibration.core.spatial import se3

    base = se3.exp(np.r_[rng.normal(0, 500, 3), 0.6, -0.4, 1.1])
    tool = se3.exp(np.r_[rng.normal(0, 50, 3), -0.3, 0.9, 0.2])
    elsewhere = replace(samples, poses=base @ samples.poses @ tool)
    sanity.check_orientation(nominal, elsewhere, ur5e.SIGMA_O)
    quat = se3.quaternion_from_rotation(samples.poses[:, :3, :3])
    poses = samples.poses.copy()
    poses[:, :3, :3] = se3.rotation_from_quaternion(np.roll(quat, 1, axis=1))
    with pytest.raises(SampleError, match=r"w,x,y,z\?"):
        sanity.check_orientation(nominal, replace(samples, poses=poses), ur5e.SIGMA_O)


def test_too_few_samples_name_the_minimum_and_why(robot) -> None:
    few = robot["calib"].subset(slice(0, 5))
    with pytest.raises(InsufficientDataError, match="need at least 12 samples") as info:
        sanity.check_sample_count(robot["nominal"], few)
    assert info.value.needed == 12 and info.value.have == 5
    assert "0 degrees of freedom" in str(info.value)
    # target positions: 4r + 2t + 3K = 24 + 9 unknowns, 3 equations a sample
    assert sanity.minimum_samples(33, 3, 6) == 22
    # a target no sample sees is a check target, not fitted: 24 + 6 unknowns, 20 samples
    model = ur5e.nominal(targets=3)
    seen_two = ur5e.points(model, ur5e.truth(model), 40, 1)
    seen_two = seen_two.subset(seen_two.target_index < 2)
    sanity.check_sample_count(model, seen_two.subset(slice(0, 20)))
    with pytest.raises(InsufficientDataError, match="need at least 20 samples"):
        sanity.check_sample_count(model, seen_two.subset(slice(0, 19)))


# ------------------------------------------------------------------------------ the CLI


def test_calibrate_refuses_degrees_and_writes_nothing(robot, tmp_path: Path) -> None:
    csv = tmp_path / "degrees.csv"
    write_samples_csv(csv, replace(robot["calib"], theta=np.degrees(robot["calib"].theta)),
                      "mm")
    before = csv.read_bytes()
    out = tmp_path / "result.yaml"
    line = refused(console("calibrate", robot["model"], csv, "--output", out),
                   "degrees?", "joint_", "--no-scale-check")
    assert line.startswith("poe-calibrate calibrate: error:")
    assert not out.exists() and csv.read_bytes() == before  # the user's file untouched
    # the override lets it through (the fit then fails or is wrong: the user's call)
    proc = console("calibrate", robot["model"], csv, "--output", out, "--no-scale-check")
    assert "degrees?" not in proc.stderr and "Traceback" not in proc.stderr


def test_calibrate_refuses_swapped_quaternions(robot, tmp_path: Path) -> None:
    csv = tmp_path / "wxyz.csv"
    shutil.copy(robot["csv"], csv)
    ur5e.swap_quaternion_columns(csv)
    refused(console("calibrate", robot["model"], csv, "--output", tmp_path / "r.yaml"),
            "w,x,y,z?", "--no-orientation-check")
    # what the fit would have made of them: orientations it cannot explain, absorbed
    # into an orientation noise thousands of times the stated one
    bad = fit(robot["nominal"], read_samples_csv(csv, robot["nominal"].joint_names))
    assert bad.sigma_orientation > 1000 * ur5e.SIGMA_O


def test_few_samples_get_a_smaller_model_and_a_named_method_is_refused(robot,
                                                                       tmp_path: Path) -> None:
    """Five poses: the free fit cannot check itself; the default fits what they support
    and says which, a method asked for by name is refused unless allowed."""
    csv = tmp_path / "five.csv"
    write_samples_csv(csv, robot["calib"].subset(slice(0, 5)), "mm")
    proc = run_cli("calibrate", robot["model"], csv, "--output", tmp_path / "r.yaml")
    assert proc.returncode == 0, proc.stderr
    assert "model (auto): frames" in proc.stdout or "model (auto): offsets" in proc.stdout
    refused(console("calibrate", robot["model"], csv, "--method", "free", "--output",
                    tmp_path / "r.yaml"), "need at least 12 samples", "--allow-few-samples")
    proc = run_cli("calibrate", robot["model"], csv, "--output", tmp_path / "r.yaml",
                   "--method", "free", "--allow-few-samples", "--noise", "fixed",
                   "--uncertainty")
    assert proc.returncode == 0, proc.stderr
    # no degrees of freedom are left for a covariance: said, and the result written
    assert "warning: no uncertainty:" in proc.stderr and "no degrees of freedom" in proc.stderr
    saved = yaml.safe_load((tmp_path / "r.yaml").read_text())["calibration"]
    assert "no degrees of freedom" in saved["uncertainty"]["error"]


def test_evaluate_makes_the_unit_checks_calibrate_makes(robot, tmp_path: Path) -> None:
    in_m = replace(robot["calib"], poses=robot["calib"].poses.copy())
    in_m.poses[:, :3, 3] /= 1000
    csv = tmp_path / "metres.csv"
    write_samples_csv(csv, in_m, "mm")  # the tracker exported m, the file says mm
    for command in ("calibrate", "evaluate"):
        refused(console(command, robot["model"], csv), "in m while the model is in mm")
    degrees = tmp_path / "degrees.csv"
    write_samples_csv(degrees, replace(robot["calib"], theta=np.degrees(robot["calib"].theta)),
                      "mm")
    refused(console("evaluate", robot["model"], degrees), "degrees?")
    wxyz = tmp_path / "wxyz.csv"
    shutil.copy(robot["csv"], wxyz)
    ur5e.swap_quaternion_columns(wxyz)
    refused(console("evaluate", robot["model"], wxyz), "w,x,y,z?")
    # five held-out samples are fine to evaluate on
    five = tmp_path / "five.csv"
    write_samples_csv(five, robot["calib"].subset(slice(0, 5)), "mm")
    assert run_cli("evaluate", robot["model"], five).returncode == 0


def test_gross_outliers_are_set_aside_by_default_and_named(robot, tmp_path: Path) -> None:
    """4 % of the samples 5 mm off (250 times the noise): set aside by default, each
    named in the summary and RESULT.yaml, no warning left; kept with --outliers off, the
    noise estimate absorbs them and the warning says so."""
    samples = robot["calib"]
    poses = samples.poses.copy()
    bad = np.arange(0, len(samples), 25)
    way = np.random.default_rng(8).normal(0, 1, (len(bad), 3))
    poses[bad, :3, 3] += 5.0 * way / np.linalg.norm(way, axis=1, keepdims=True)
    csv = tmp_path / "outliers.csv"
    write_samples_csv(csv, replace(samples, poses=poses), "mm")
    out = tmp_path / "result.yaml"
    proc = run_cli("calibrate", robot["model"], csv, "--output", out)
    assert proc.returncode == 0 and "warning:" not in proc.stderr, proc.stderr
    for i in bad:
        assert f"set aside sample {i + 1}:" in proc.stdout
    saved = yaml.safe_load(out.read_text())["calibration"]
    assert [o["sample"] for o in saved["outliers"]] == [int(i) + 1 for i in bad]
    assert saved["warnings"] == []
    assert tool_error(load_model(out), robot["truth"]) < 0.05
    proc = run_cli("calibrate", robot["model"], csv, "--output", out, "--outliers", "off")
    assert proc.returncode == 0, proc.stderr
    warning = [line for line in proc.stderr.splitlines() if "warning:" in line]
    assert len(warning) == 1 and "times the stated" in warning[0], proc.stderr
    assert "outliers (set aside unless outliers is off)" in warning[0]


def test_constrained_without_relations_says_it_is_the_free_fit(robot, tmp_path: Path) -> None:
    out = tmp_path / "constrained.yaml"
    proc = run_cli("calibrate", robot["model"], robot["csv"], "--method", "constrained",
                   "--output", out)
    assert proc.returncode == 0, proc.stderr
    assert "declares no relations" in proc.stderr and "the free fit" in proc.stderr
    free = fit(robot["nominal"], robot["calib"])
    theta = random_theta(robot["nominal"], 50, np.random.default_rng(0))
    np.testing.assert_allclose(Chain.from_model(load_model(out)).forward(theta),
                               Chain.from_model(free.model).forward(theta), atol=1e-6)
    assert "the free fit" in yaml.safe_load(out.read_text())["calibration"]["warnings"][0]


def test_a_useless_dh_export_is_explained(robot, tmp_path: Path) -> None:
    """A free fit moves the UR5e's three parallel axes a little off parallel: its exact
    DH table then has a common normal far beyond the arm. The nominal one is fine."""
    result = tmp_path / "free.yaml"
    assert run_cli("calibrate", robot["model"], robot["csv"], "--output", result).returncode == 0
    proc = run_cli("convert", result, tmp_path / "dh.yaml", "--to", "dh")
    assert proc.returncode == 0, proc.stderr
    assert "numerically useless" in proc.stderr and "nearly parallel" in proc.stderr
    # both conventions have the far common normal: what helps is named, not MDH
    assert "--to mdh" not in proc.stderr and "--method constrained" in proc.stderr
    assert "URDF" in proc.stderr
    table = yaml.safe_load((tmp_path / "dh.yaml").read_text())
    assert table["convention"] == "dh"
    nominal = run_cli("convert", robot["model"], tmp_path / "nominal_dh.yaml", "--to", "dh")
    assert nominal.returncode == 0 and "warning" not in nominal.stderr, nominal.stderr


def test_a_dh_table_is_a_model_and_a_urdf_says_convert_first(robot, tmp_path: Path) -> None:
    dh = tmp_path / "ur5e_dh.yaml"
    assert run_cli("convert", robot["model"], dh, "--to", "dh").returncode == 0
    out = tmp_path / "from_dh.yaml"
    proc = run_cli("calibrate", dh, robot["csv"], "--output", out)
    assert proc.returncode == 0, proc.stderr
    assert tool_error(load_model(out), robot["truth"]) < 0.05
    assert run_cli("evaluate", dh, robot["held"]).returncode == 0
    urdf = tmp_path / "ur5e.urdf"
    assert run_cli("convert", robot["model"], urdf).returncode == 0
    refused(console("calibrate", urdf, robot["csv"]), "run `poe-calibrate convert", "first")
    refused(console("evaluate", urdf, robot["held"]), "run `poe-calibrate convert")


def test_calibrate_writes_into_the_working_directory(robot, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    proc = run_cli("calibrate", robot["model"], robot["csv"], cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert (work / "ur5e.result.yaml").exists()
    assert not robot["csv"].with_suffix(".result.yaml").exists()


def test_evaluate_labels_nominal_and_calibrated(robot, tmp_path: Path) -> None:
    out = tmp_path / "result.yaml"
    assert run_cli("calibrate", robot["model"], robot["csv"], "--output", out).returncode == 0
    nominal = run_cli("evaluate", robot["model"], robot["held"])
    calibrated = run_cli("evaluate", out, robot["held"])
    assert "(nominal)" in nominal.stdout and "(calibrated)" not in nominal.stdout
    assert "(calibrated)" in calibrated.stdout, calibrated.stdout
    assert json.loads(run_cli("evaluate", out, robot["held"], "--json").stdout)["model"] == \
        "calibrated"


def test_urdf_carries_velocity_and_effort_limits(robot, tmp_path: Path) -> None:
    """A robot's URDF with velocity and effort limits, read into a model, calibrated and
    generated again, keeps them instead of velocity="0"."""
    import xml.etree.ElementTree as ET

    urdf = tmp_path / "ur5e.urdf"
    assert run_cli("convert", robot["model"], urdf).returncode == 0
    tree = ET.parse(urdf)
    want = {}
    for k, joint in enumerate(j for j in tree.getroot().iter("joint") if j.find("limit")
                              is not None):
        want[joint.get("name")] = (3.14 + k, 150.0 - 10 * k)  # rad/s, N m
        joint.find("limit").set("velocity", str(want[joint.get("name")][0]))
        joint.find("limit").set("effort", str(want[joint.get("name")][1]))
    tree.write(urdf)
    model_yaml = tmp_path / "from_urdf.yaml"
    assert run_cli("convert", urdf, model_yaml, "--base-link", "base_link", "--tip-link",
                   "tool0", "--length-unit", "mm").returncode == 0
    result = tmp_path / "result.yaml"
    assert run_cli("calibrate", model_yaml, robot["csv"], "--output", result).returncode == 0
    out = tmp_path / "calibrated.urdf"
    proc = run_cli("convert", result, out)
    assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr
    got = {j.get("name"): j.find("limit") for j in ET.parse(out).getroot().iter("joint")
           if j.find("limit") is not None}
    assert len(want) == 6 and set(got) == set(want)
    for name, (velocity, effort) in want.items():
        assert float(got[name].get("velocity")) == velocity
        assert float(got[name].get("effort")) == effort
    # a model that knows none says so
    proc = run_cli("convert", robot["model"], tmp_path / "plain.urdf")
    assert proc.returncode == 0 and "no velocity/effort limits" in proc.stderr


# ------------------------------------------------------------------ the three defects


@pytest.fixture(scope="module")
def targets(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The UR5e with three laser-tracker targets: 90 target positions as files."""
    folder = tmp_path_factory.mktemp("targets")
    nominal = ur5e.nominal(targets=3)
    true = ur5e.truth(nominal, seed=4)
    samples = ur5e.points(nominal, true, 90, 3)
    model_path, csv = ur5e.write_files(folder, nominal, samples, "ur5e_targets")
    return {"nominal": nominal, "truth": true, "samples": samples, "model": model_path,
            "csv": csv}


def test_uncertainty_on_target_positions_predicts_the_real_error(targets,
                                                                 tmp_path: Path) -> None:
    out = tmp_path / "result.yaml"
    proc = console("calibrate", targets["model"], targets["csv"], "--uncertainty",
                   "--output", out)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "predicted target-position accuracy" in proc.stdout
    section = yaml.safe_load(out.read_text())["calibration"]["uncertainty"]
    predicted = section["predicted_position_std"]["median"]
    # the truth: where the calibrated model puts the targets against the true robot
    fitted = load_model(out)
    theta = random_theta(fitted, 500, np.random.default_rng(0))
    k = np.tile(np.arange(3), len(theta))
    rows = np.repeat(theta, 3, axis=0)
    err = np.linalg.norm(Chain.from_model(fitted).points(rows, k)[0]
                         - Chain.from_model(targets["truth"]).points(rows, k)[0], axis=1)
    actual = float(np.median(err))
    assert 0.2 * actual < predicted < 5 * actual, (predicted, actual)


def test_json_writes_null_where_nothing_was_measured(targets, tmp_path: Path) -> None:
    proc = run_cli("calibrate", targets["model"], targets["csv"], "--json", "--output",
                   tmp_path / "r.yaml")
    assert proc.returncode == 0, proc.stderr

    def no_nan(word: str) -> float:
        raise AssertionError(f"bare {word} in --json")

    data = json.loads(proc.stdout, parse_constant=no_nan)
    assert data["residuals"]["calibrated"]["rms_orientation"] is None
    assert data["residuals"]["calibrated"]["rms_position"] < 0.05
    data = json.loads(run_cli("evaluate", targets["model"], targets["csv"], "--json").stdout,
                      parse_constant=no_nan)
    assert data["residuals"]["model"]["rms_orientation"] is None


def test_projection_on_target_data_does_not_claim_a_stall_converged(tmp_path: Path) -> None:
    """The projection method on target positions (paper 6-DoF with relations, three
    targets): where it stops short of the optimum on the relations, the constrained
    fit's, it says it did not converge; where it says converged, it is there."""
    from dataclasses import replace as rep

    from poe_calibration.core.model.model import Target

    layout = tuple(Target(f"T{i}", np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]))
                   for i in range(3))
    nominal = rep(paper("6dof", "nominal"), targets=layout)
    truth = rep(paper("6dof", "strict"), targets=tuple(
        rep(t, position=t.position + 0.4) for t in layout))
    verdicts = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        theta = random_theta(truth, 60, rng)
        markers = np.arange(60) % 3
        x = Chain.from_model(truth).points(theta, markers)[0]
        samples = Samples.of_points(truth.joint_names, theta,
                                    x + rng.normal(0, 0.02, x.shape), markers)
        proj = fit(nominal, samples, FitSpec(method="projection"))
        cons = fit(nominal, samples, FitSpec(method="constrained"))
        grid = random_theta(truth, 300, np.random.default_rng(7))
        k = np.arange(300) % 3
        worse = (np.linalg.norm(Chain.from_model(proj.model).points(grid, k)[0]
                                - Chain.from_model(truth).points(grid, k)[0], axis=1).max()
                 / np.linalg.norm(Chain.from_model(cons.model).points(grid, k)[0]
                                  - Chain.from_model(truth).points(grid, k)[0], axis=1).max())
        verdicts.append(proj.converged)
        if proj.converged:
            assert worse < 1.5, (seed, worse)
        else:
            assert "projection stalled" in proj.reason and "constrained" in proj.reason
    assert not all(verdicts)  # the stall happens on these data (it was called converged)
    # through the CLI: the JSON says so
    from poe_calibration.io.model_yaml import save_model as save
    from poe_calibration.io.samples_csv import write_points_csv

    rng = np.random.default_rng(1)
    theta = random_theta(truth, 60, rng)
    markers = np.arange(60) % 3
    x = Chain.from_model(truth).points(theta, markers)[0]
    save(tmp_path / "m.yaml", nominal)
    write_points_csv(tmp_path / "p.csv", Samples.of_points(
        truth.joint_names, theta, x + rng.normal(0, 0.02, x.shape), markers), "mm",
        ["T0", "T1", "T2"])
    proc = run_cli("calibrate", tmp_path / "m.yaml", tmp_path / "p.csv", "--method",
                   "projection", "--json", "--output", tmp_path / "r.yaml")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["converged"] is False


# ------------------------------------------------- no false alarm on what is shipped


def test_shipped_examples_pass_every_check_without_an_override(tmp_path: Path) -> None:
    nominal = CONFIG / "paper_6dof" / "nominal.yaml"
    for csv in ("samples_example.csv", "held_out_example.csv"):
        model = load_model(nominal)
        samples = read_samples_csv(CONFIG / "paper_6dof" / csv, model.joint_names,
                                   length_unit=model.length_unit)
        sanity.check_samples(model, samples)
    proc = run_cli("calibrate", nominal, CONFIG / "paper_6dof" / "samples_example.csv",
                   "--method", "constrained", "--output", tmp_path / "r.yaml")
    assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr
    assert run_cli("evaluate", tmp_path / "r.yaml",
                   CONFIG / "paper_6dof" / "held_out_example.csv").returncode == 0
    for bag, model in (("paper_6dof_session", "paper_6dof"),
                       ("paper_scara_session", "paper_scara")):
        proc = run_cli("replay", ROOT / "bags" / bag, CONFIG / model / "nominal.yaml",
                       "--method", "constrained", "--output", tmp_path / f"{bag}.yaml")
        assert proc.returncode == 0, proc.stderr
        assert "warning" not in proc.stderr, proc.stderr
        assert yaml.safe_load((tmp_path / f"{bag}.yaml").read_text())[
            "calibration"]["warnings"] == []


def test_real_data_pass_every_check_without_an_override() -> None:
    import datasets

    from poe_calibration.core.choice.identify import identify

    for name, load in (("two_axis_positioner", datasets.positioner),
                       ("franka_fr3_wrist_camera", datasets.franka)):
        datasets.need(name)
        problem = load()
        for p in (problem, datasets.as_points(problem)):
            train, _ = datasets.split(p.samples)
            sanity.check_samples(p.model, p.samples)  # in their own frames, as loaded
            start = datasets.start_model(p, train)
            sanity.check_samples(start, train)
            assert identify(start, train).warnings == (), name


# --------------------------------------------------------------------------- the replay


def _mistaken_bag(mb, path: Path, model, spec, mistake: str) -> None:
    """A UR5e session bag (test/session_bags.py) as a mistaken recorder would write it:
    ``degrees``: joint positions in degrees; ``wxyz``: the tracker's quaternion with
    w, x, y, z in its x, y, z, w fields; ``none``: as it should be."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = mb.TYPESTORE
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        conns = {spec.joint_topic: writer.add_connection(spec.joint_topic, mb.JOINT_STATE,
                                                         typestore=store),
                 spec.pose_topic: writer.add_connection(spec.pose_topic, mb.POSE_STAMPED,
                                                        typestore=store)}
        for msg in mb.simulate(model, spec):
            data = msg.data
            if mistake == "degrees" and msg.msgtype == mb.JOINT_STATE:
                m = store.deserialize_cdr(data, msg.msgtype)
                m.position = np.degrees(m.position)
                data = bytes(store.serialize_cdr(m, msg.msgtype))
            elif mistake == "wxyz" and msg.msgtype == mb.POSE_STAMPED:
                m = store.deserialize_cdr(data, msg.msgtype)
                q = m.pose.orientation
                q.x, q.y, q.z, q.w = q.w, q.x, q.y, q.z
                data = bytes(store.serialize_cdr(m, msg.msgtype))
            writer.write(conns[msg.topic], msg.log_time_ns, data)


@pytest.mark.parametrize("mistake", ["degrees", "wxyz", "none"])
def test_replay_refuses_what_calibrate_refuses(mb, robot, tmp_path: Path,
                                               mistake: str) -> None:
    bag = tmp_path / f"ur5e_{mistake}"
    _mistaken_bag(mb, bag, robot["truth"], mb.SimSpec(dwells=30, seed=12, dwell=0.8,
                                                      move=0.5), mistake)
    out = tmp_path / "result.yaml"
    args = ("replay", bag, robot["model"], "--output", out)
    if mistake == "none":
        proc = run_cli(*args)
        assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr
        assert "session: 30 samples" in proc.stdout
        assert yaml.safe_load(out.read_text())["calibration"]["warnings"] == []
        assert tool_error(load_model(out), robot["truth"]) < 0.05
        return
    refused(console(*args), "degrees?" if mistake == "degrees" else "w,x,y,z?")
    assert not out.exists()


@pytest.mark.parametrize("name", ["calibration_node", "sim_robot"])
def test_node_help_prints_the_parameters(name: str) -> None:
    """``--help`` on a node's console script lists its parameters with their defaults
    (it used to start the node, which refused for want of a model)."""
    if name == "calibration_node":
        from poe_calibration.ros.parameters import PARAMETERS

        names = list(PARAMETERS)
    else:
        from poe_calibration.ros.sim_robot import PARAMETERS as SIM

        names = list(SIM)
    exe = shutil.which(name, path=str(Path(sys.executable).parent)) or name
    proc = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60,
                          env=os.environ | {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert proc.returncode == 0, proc.stderr
    assert "FATAL" not in proc.stdout + proc.stderr
    assert proc.stdout.startswith(f"usage: {name} [--ros-args -p NAME:=VALUE ...]")
    listed = [line.split()[0] for line in proc.stdout.splitlines()
              if line.startswith("  ") and not line.startswith("   ")]
    assert listed == names
    assert "  model ['']" in proc.stdout
