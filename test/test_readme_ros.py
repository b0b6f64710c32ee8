"""The README's path from `plan` to a session runs as written.

The Quick start's `plan` command writes poses.csv; then its ROS block is run as
written (`ros2 run` of the calibration node and of sim_robot following poses.csv,
then `ros2 service call .../identify` until enough samples are in) in a folder laid
out like a clone, loopback only, in this process's own domain. The node's samples
must be the planned poses in the file's order, and its RESULT.yaml within 0.05 mm
of the true robot sim_robot simulates.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import GUARD, NEEDS_ROS2, NodeProcess, ros_environment, shm_clean
from test_readme_commands import README, ROOT, SECTION, code_blocks, section

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv

pytestmark = NEEDS_ROS2

DOMAIN_ID = domain_id()


def ros_block() -> list[str]:
    """The README's ROS block: ``export`` lines, then ``ros2`` commands."""
    blocks = code_blocks(section(README.read_text(), SECTION))
    return next(b for b in blocks if any(c.startswith("ros2 ") for c in b)
                and all(c.startswith(("ros2 ", "export ")) for c in b))


def ros_commands() -> tuple[str, list[str]]:
    """The block's exports (one line of shell) and its ros2 commands."""
    block = ros_block()
    return ("\n".join(c for c in block if c.startswith("export ")),
            [c for c in block if c.startswith("ros2 ")])


def test_ros_block_parsed() -> None:
    exports, block = ros_commands()
    # what ros2 needs to find the package is set before ros2 is used
    assert ros_block()[0] == exports == "export AMENT_PREFIX_PATH=$VIRTUAL_ENV"
    assert [c.split()[:3] for c in block] == [
        ["ros2", "run", "poe_calibration"], ["ros2", "run", "poe_calibration"],
        ["ros2", "service", "call"]]
    assert "poses:=poses.csv" in block[1]

FULL = 12  # samples for the free fit's 30 parameters, what a complete calibration takes


def _logged(work: Path) -> int:
    """Samples in the session's log so far (0 before the node wrote one)."""
    logs = list((work / "ros_home" / "poe_calibration").glob("*/samples.csv"))
    if not logs:
        return 0
    return sum(1 for line in logs[0].read_text().splitlines()
               if line and not line.startswith("#")) - 1  # less the header



def test_plan_to_session_as_written(tmp_path: Path) -> None:
    work = tmp_path
    for name in ("config", "bags"):
        (work / name).symlink_to(ROOT / name)
    (work / ".venv").symlink_to(Path(sys.prefix))
    env = ros_environment(DOMAIN_ID, work / "ros_log") | {"ROS_HOME": str(work / "ros_home")}
    env.pop("VIRTUAL_ENV", None)
    env.pop("AMENT_PREFIX_PATH", None)  # the README's block sets it
    plan = next(c for b in code_blocks(section(README.read_text(), SECTION)) for c in b
                if c.startswith("poe-calibrate plan"))

    exports, _ = ros_commands()

    def bash(command: str) -> list[str]:
        return ["bash", "-c", f"set -euo pipefail\n. .venv/bin/activate\n{exports}\n"
                f"{command}"]

    proc = subprocess.run(bash(plan), cwd=work, env=env, capture_output=True, text=True,
                          timeout=GUARD)
    assert proc.returncode == 0, proc.stderr
    planned = np.loadtxt(work / "poses.csv", delimiter=",", skiprows=1)
    node_cmd, sim_cmd, identify = ros_commands()[1]
    procs = [NodeProcess(bash("exec " + node_cmd), env, work / "node.log", cwd=work)]
    try:
        procs.append(NodeProcess(bash("exec " + sim_cmd), env, work / "sim.log", cwd=work))
        deadline, out = time.monotonic() + 4 * GUARD, ""
        while time.monotonic() < deadline:
            for p in procs:
                assert p.alive(), p.output()
            if _logged(work) < FULL:  # method auto would fit less: a full model wanted
                time.sleep(1.0)
                continue
            try:
                run = subprocess.run(bash(identify), cwd=work, env=env, capture_output=True,
                                     text=True, timeout=GUARD)
                out = run.stdout + run.stderr
            except subprocess.TimeoutExpired:
                continue
            if run.returncode == 0 and "success=True" in out:
                break
            time.sleep(2.0)
        else:
            pytest.fail(f"~/identify never succeeded: {out}\n{procs[0].output()}")
    finally:
        for p in reversed(procs):
            p.stop()
        shm_clean()
    (session,) = (work / "ros_home" / "poe_calibration").iterdir()
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    joints = read_samples_csv(session / "samples.csv", truth.joint_names).theta
    assert len(joints) >= FULL
    # each sample is a planned pose, in the file's order (a dwell may be missed), to
    # within the joint stillness tolerance (1e-4 rad: a window may reach into the slow
    # start of the next move)
    index = [int(np.argmin(np.abs(planned - row).max(axis=1))) for row in joints]
    off = max(float(np.abs(planned[i] - row).max()) for i, row in zip(index, joints,
                                                                      strict=True))
    assert off <= 1e-4, off
    assert index == sorted(index) and len(set(index)) == len(index)
    theta = random_theta(truth, 300, np.random.default_rng(4))
    assert model_error(load_model(session / "RESULT.yaml"), truth, theta).max() < 0.05
