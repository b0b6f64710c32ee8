"""The README's Quick start runs as written.

Every shell command of the file Quick start (its code blocks that start no ROS node)
is run by bash, unchanged, in a fresh folder that sees the repository's `config/`,
`bags/` and `.venv` (links), as a user in a clone would run them; each must exit 0 and
leave the files the README promises. The calibrated model is then checked against the
truth the example samples were simulated from, and the written URDF and DH table
against the model they were converted from.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SECTION = "## Quick start (files)"
# what the commands write (README names each one)
OUTPUTS = ("sim.json", "sim_samples.csv", "result.yaml", "replay_result.yaml",
           "replay_samples.csv", "report/index.html", "calibration_report/index.html",
           "poses.csv", "robot_calibrated.urdf", "from_urdf.yaml", "dh.yaml",
           "reflectors_result.yaml", "robot_reflectors.urdf",
           "robot_reflectors.tf_static.yaml")


def section(text: str, title: str) -> str:
    """The README text from ``title`` to the next level-2 heading."""
    start = text.index(title)
    end = text.find("\n## ", start + len(title))
    return text[start:end if end >= 0 else None]


def code_blocks(text: str) -> list[list[str]]:
    """Indented (4-space) code blocks, each a list of commands (continuation lines,
    those after a trailing backslash, joined)."""
    blocks: list[list[str]] = [[]]
    for line in text.splitlines():
        if line.startswith("    ") and line.strip():
            blocks[-1].append(line[4:])
        elif blocks[-1]:
            blocks.append([])
    return [re.sub(r"\\\n\s*", "", "\n".join(b)).splitlines() for b in blocks if b]


def quick_start_commands() -> list[str]:
    """The Quick start's commands, less the blocks that run ROS nodes (they run until
    stopped; the node tests cover them)."""
    blocks = code_blocks(section(README.read_text(), SECTION))
    return [cmd for block in blocks if not any(c.startswith("ros2 ") for c in block)
            for cmd in block]


def test_quick_start_parsed() -> None:
    commands = quick_start_commands()
    assert commands[0] == ". .venv/bin/activate"
    names = {c.split()[1] for c in commands[1:]}
    assert {"identifiability", "simulate", "calibrate", "evaluate", "replay", "plan",
            "convert"} <= names
    text = section(README.read_text(), SECTION)
    for out in OUTPUTS:
        assert out.split("/")[0] in text, out
    assert README.read_text().splitlines()[2].split()[0:1] == ["make"]
    assert "make demo" in README.read_text().splitlines()[2]
    assert "make test" in README.read_text().splitlines()[3]


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """A folder laid out like a clone, after every Quick start command ran in it."""
    work = tmp_path_factory.mktemp("quick_start")
    for name in ("config", "bags"):
        (work / name).symlink_to(ROOT / name)
    (work / ".venv").symlink_to(Path(sys.prefix))
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    outputs = []
    for command in quick_start_commands():
        if command.startswith(". "):
            continue
        script = f"set -euo pipefail\n. .venv/bin/activate\n{command}\n"
        proc = subprocess.run(["bash", "-c", script], cwd=work, env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"{command}\n{proc.stdout}\n{proc.stderr}"
        outputs.append(proc.stdout)
    return work, outputs


def test_quick_start_runs_as_written(clone: tuple[Path, list[str]]) -> None:
    work, _ = clone
    for out in OUTPUTS:
        assert (work / out).is_file() and (work / out).stat().st_size > 0, out


def test_quick_start_result_against_truth(clone: tuple[Path, list[str]]) -> None:
    """The calibrated model of the example samples is within 0.05 mm of the strict
    robot they were simulated from; the nominal is 100s of mm off."""
    work, _ = clone
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    theta = random_theta(truth, 300, np.random.default_rng(5))
    nominal = model_error(load_model(ROOT / "config/paper_6dof/nominal.yaml"), truth, theta)
    calibrated = model_error(load_model(work / "result.yaml"), truth, theta)
    assert nominal.max() > 100.0
    assert calibrated.max() < 0.05, calibrated.max()


def test_quick_start_conversions_keep_fk(clone: tuple[Path, list[str]]) -> None:
    """URDF generated without a template, read back, gives the result's FK."""
    work, _ = clone
    result, back = load_model(work / "result.yaml"), load_model(work / "from_urdf.yaml")
    assert back.joint_names == result.joint_names
    theta = random_theta(result, 200, np.random.default_rng(1))
    diff = Chain.from_model(back).forward(theta) - Chain.from_model(result).forward(theta)
    assert np.abs(diff[:, :3, 3]).max() < 1e-6  # mm
    assert np.abs(diff[:, :3, :3]).max() < 1e-9


def test_quick_start_reflectors_reach_the_base_frame(clone: tuple[Path, list[str]]) -> None:
    """The reflector walk-through: the result (tracker frame) is within 0.05 mm of the
    true robot seen from the tracker; the URDF is in the robot's base frame, and the
    transform beside it composed with the URDF is the result."""
    import yaml

    from poe_calibration.core.measurement.frames import express_in
    from poe_calibration.core.spatial import se3
    from poe_calibration.io.urdf import urdf_forward

    sys.path.insert(0, str(ROOT / "config" / "paper_6dof"))
    try:
        import make_examples  # the truth the example was simulated from
    finally:
        sys.path.pop(0)
    work, _ = clone
    result = load_model(work / "reflectors_result.yaml")
    truth = express_in(make_examples.true_reflectors(load_model(
        ROOT / "config/paper_6dof/strict.yaml")), se3.inverse(make_examples.TRACKER))
    theta = random_theta(truth, 300, np.random.default_rng(5))
    markers = np.arange(300) % 3  # the tool frame is not identified from points: targets
    got = Chain.from_model(result).points(theta, markers)[0]
    want = Chain.from_model(truth).points(theta, markers)[0]
    assert np.linalg.norm(got - want, axis=1).max() < 0.05  # mm
    [tf] = yaml.safe_load((work / "robot_reflectors.tf_static.yaml").read_text())["transforms"]
    base = se3.from_pose(np.array(tf["translation"]), np.array(tf["rotation"]))
    assert (tf["parent"], tf["child"]) == ("measurement", "base_link")
    assert abs(np.linalg.norm(base[:3, 3]) - 2.5) < 0.01  # m: the tracker's distance
    urdf = urdf_forward((work / "robot_reflectors.urdf").read_text(), "base_link", "tool0",
                        theta)
    tool = Chain.from_model(result).forward(theta)
    np.testing.assert_allclose((base @ urdf)[:, :3, 3] * 1e3, tool[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose((base @ urdf)[:, :3, :3], tool[:, :3, :3], atol=1e-9)
    # in base_link, joint 1 is the nominal's vertical axis through the origin, to the
    # calibration's size (the paper's truth moves it by tens of mm and a few deg)
    z = urdf_forward((work / "robot_reflectors.urdf").read_text(), "base_link",
                     "joint_1_link", np.zeros((1, 6)))[0]
    assert np.linalg.norm(z[:2, 3]) < 0.1 and z[2, 2] > np.cos(np.radians(5))


def test_simulate_samples_out_is_trial_zero(clone: tuple[Path, list[str]]) -> None:
    """`simulate --samples-out` writes the samples trial 0 fitted (seed 0), readable by
    `calibrate`."""
    from poe_calibration.core.planning.simulate import Setup, trial_samples
    from poe_calibration.io.samples_csv import read_samples_csv

    work, _ = clone
    nominal = load_model(ROOT / "config/paper_6dof/nominal.yaml")
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    expect = trial_samples(Setup(nominal, truth), 0, 0)
    got = read_samples_csv(work / "sim_samples.csv", nominal.joint_names, length_unit="mm")
    assert np.array_equal(got.theta, expect.theta)
    assert np.allclose(got.poses, expect.poses, rtol=0, atol=1e-12)
