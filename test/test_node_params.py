"""calibration_node and sim_robot validate their parameters at start.

A bad value (of the wrong type, out of its declared range, a name the node does not
have) makes the node log a message naming the parameter and exit with code 2 (never a
traceback); good values start it. Files are found from absolute paths, paths relative
to the working directory, and package:// URLs; the default sample log lives in a
session folder under $ROS_HOME, and a resumed log is announced.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_domain import domain_id
from ros_rig import GUARD, NodeProcess, ros_environment, script, shm_clean
from test_urdf_dh import PAPER_URDF

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import write_samples_csv

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
NOMINAL = str(CONFIG / "nominal.yaml")


NOMINAL_URL = "package://poe_calibration/config/paper_6dof/nominal.yaml"
READY = "logging samples to"  # the node's start-up line (or "resumed N samples from")


def run(tmp_path: Path, name: str, *params: str) -> tuple[int, str]:
    """Start ``name`` with ``params`` (name:=value), wait for its exit."""
    args = [script(name), "--ros-args"]
    for p in params:
        args += ["-p", p]
    proc = NodeProcess(args, ros_environment(DOMAIN_ID, tmp_path / "ros_log"),
                       tmp_path / f"{name}.log")
    try:
        code = proc.wait(timeout=GUARD)
    finally:
        proc.stop()
    return code, proc.output()


def start(tmp_path: Path, *params: str, cwd: Path | None = None, ros_home: Path | None = None,
          wait_for: str = READY) -> tuple[int | None, str]:
    """Start calibration_node, wait until it printed ``wait_for`` (or ended), then stop it
    with SIGINT; its exit code and output."""
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    env["ROS_HOME"] = str(ros_home or tmp_path / "ros_home")
    args = [script("calibration_node"), "--ros-args", *(x for p in params for x in ("-p", p))]
    proc = NodeProcess(args, env, tmp_path / f"node{time.monotonic_ns()}.log", cwd=cwd)
    deadline = time.monotonic() + GUARD
    while proc.alive() and wait_for not in proc.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc.stop(), proc.output()


@pytest.fixture(autouse=True, scope="module")
def _clean_shm():
    yield
    shm_clean()


@pytest.mark.parametrize(("params", "named", "says"), [
    ((f"model:={NOMINAL}", "method:=magic"), "'method'", "free, constrained, projection"),
    ((), "'model'", "required"),
    (("model:=/nonexistent/MODEL.yaml",), "'model'", "/nonexistent/MODEL.yaml"),
    ((f"model:={NOMINAL}", "window:=abc"), "'window'", "double"),
    ((f"model:={NOMINAL}", "window:=1"), "'window'", "double"),
    ((f"model:={NOMINAL}", "window:=-0.5"), "'window'", "positive"),
    ((f"model:={NOMINAL}", "weighting:=equal"), "'weighting'", "whiten, none"),
    ((f"model:={NOMINAL}", "noise:=sometimes"), "'noise'", "auto, fixed"),
    ((f"model:={NOMINAL}", "noise_frame:=camera"), "'noise_frame'", "measurement, tool"),
    ((f"model:={NOMINAL}", "max_time_offset:=0.9"), "'max_time_offset'", "window"),
    ((f"model:={NOMINAL}", "min_samples:=-3"), "'min_samples'", ">= 0"),
    ((f"model:={NOMINAL}", "auto_capture:=maybe"), "'auto_capture'", "boolean"),
    ((f"model:={NOMINAL}", "point_topic:=/tracker/point", "pose_topic:=/other/pose"),
     "'point_topic'", "both set"),
    ((f"model:={NOMINAL}", "point_topic:=/tracker/point"), "'point_topic'", "no targets"),
    ((f"model:={NOMINAL}", "point_target:=T0"), "'point_target'", "'point_topic'"),
    ((f"model:={NOMINAL}", "next_pose_candidates:=-1"), "'next_pose_candidates'", ">= 0"),
    ((f"model:={NOMINAL}", "planned_poses:=/nonexistent/poses.csv"), "'planned_poses'",
     "/nonexistent/poses.csv"),
])
def test_bad_parameter_exits_2_naming_it(tmp_path, params, named, says):
    code, out = run(tmp_path, "calibration_node", f"sample_log:={tmp_path / 's.csv'}", *params)
    assert code == 2, out
    assert named in out and says in out, out
    assert "Traceback" not in out, out


def test_sample_log_of_another_robot_is_refused(tmp_path):
    log = tmp_path / "s.csv"
    log.write_text("# lengths in mm\nother_joint,x,y,z,qx,qy,qz,qw,stamp\n")
    code, out = run(tmp_path, "calibration_node", f"model:={NOMINAL}", f"sample_log:={log}")
    assert code == 2 and "'sample_log'" in out, out


def test_sim_robot_bad_rate_exits_2(tmp_path):
    code, out = run(tmp_path, "sim_robot", f"model:={NOMINAL}", "joint_rate:=0.0")
    assert code == 2 and "'joint_rate'" in out, out
    code, out = run(tmp_path, "sim_robot")
    assert code == 2 and "'model'" in out, out
    code, out = run(tmp_path, "sim_robot", f"model:={NOMINAL}", "mode:=targets")
    assert code == 2 and "'mode'" in out and "targets" in out, out


def test_a_misspelt_parameter_is_refused_with_the_closest_name(tmp_path: Path) -> None:
    code, out = run(tmp_path, "calibration_node", f"model:={NOMINAL}",
                    f"sample_log:={tmp_path / 's.csv'}", "sigma_postion:=2e-05")
    assert code == 2, out
    assert "unknown parameter 'sigma_postion'" in out and "'sigma_position'" in out, out
    params = tmp_path / "params.yaml"  # the same from a params file
    params.write_text(yaml.safe_dump({"/poe_calibration": {"ros__parameters": {
        "model": NOMINAL, "sample_log": str(tmp_path / "s.csv"), "windw": 0.2}}}))
    proc = NodeProcess([script("calibration_node"), "--ros-args", "--params-file", str(params)],
                       ros_environment(DOMAIN_ID, tmp_path / "ros_log"), tmp_path / "pf.log")
    assert proc.wait(timeout=GUARD) == 2
    assert "unknown parameter 'windw' (did you mean 'window'?)" in proc.output()


def test_model_from_package_url_and_log_relative_to_the_working_folder(tmp_path: Path) -> None:
    code, out = start(tmp_path, f"model:={NOMINAL_URL}", "sample_log:=run/samples.csv",
                      cwd=tmp_path)
    assert code == 0, out
    assert f"{READY} {tmp_path / 'run' / 'samples.csv'}" in out, out
    relative = os.path.relpath(NOMINAL, tmp_path)  # ../../.. from the working folder
    code, out = start(tmp_path, f"model:={relative}", "sample_log:=run2/samples.csv",
                      cwd=tmp_path)
    assert code == 0 and "model paper_6dof_nominal" in out, out


def test_a_package_that_is_not_installed_is_named(tmp_path: Path) -> None:
    code, out = run(tmp_path, "calibration_node", "model:=package://no_such_pkg/x.yaml",
                    f"sample_log:={tmp_path / 's.csv'}")
    assert code == 2 and "'model'" in out and "'no_such_pkg'" in out, out
    assert "Traceback" not in out, out


def test_robot_description_may_name_a_urdf_file(tmp_path: Path) -> None:
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(PAPER_URDF)
    code, out = start(tmp_path, f"robot_description:={urdf}", "base_link:=base_link",
                      "tip_link:=tool0", f"sample_log:={tmp_path / 's.csv'}")
    assert code == 0 and READY in out, out


def test_default_log_is_a_session_folder_under_ros_home_and_resume_is_said(
        tmp_path: Path) -> None:
    home = tmp_path / "home"
    code, out = start(tmp_path, f"model:={NOMINAL}", ros_home=home)
    log = home / "poe_calibration" / "paper_6dof_nominal" / "samples.csv"
    assert code == 0 and f"{READY} {log}" in out, out
    model = load_model(NOMINAL)
    rng = np.random.default_rng(1)
    theta = random_theta(model, 3, rng)
    session = home / "poe_calibration" / "cell_7" / "samples.csv"
    session.parent.mkdir(parents=True)
    write_samples_csv(session, Samples(model.joint_names, theta,
                                       measure(model, theta, 0.02, 2e-4, rng),
                                       np.arange(3.0)), "mm")
    code, out = start(tmp_path, f"model:={NOMINAL}", "session_name:=cell_7", ros_home=home,
                      wait_for="resumed")
    assert code == 0, out
    line = next(x for x in out.splitlines() if "resumed" in x)
    assert "WARN" in line and f"resumed 3 samples from {session}" in line, out


def test_missing_message_package_says_how_to_build_it(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['poe_calibration_msgs'] = None\n"
            "from poe_calibration.ros.calibration_node import main\n"
            "sys.exit(main())\n")
    run_ = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=GUARD)
    assert run_.returncode == 2, run_.stderr
    assert "poe_calibration_msgs" in run_.stderr and "colcon build --base-paths" in \
        run_.stderr and "make setup" in run_.stderr, run_.stderr
    assert "Traceback" not in run_.stderr


def without(packages: tuple[str, ...], module: str) -> list[str]:
    """The command running ``module``'s console script where ``packages`` cannot be
    imported (None in sys.modules: Python then raises ImportError, as for a missing one)."""
    code = (f"import sys; sys.modules.update(dict.fromkeys({list(packages)!r}))\n"
            f"from {module} import main\nsys.exit(main())\n")
    return [sys.executable, "-c", code]


def test_sim_robot_without_control_msgs_dwells_but_cannot_be_driven(tmp_path: Path) -> None:
    """control_msgs is for motion trajectory alone: the dwelling robot runs without it,
    and the driven one exits 2 naming the package and how to get it."""
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    cmd = [*without(("control_msgs",), "poe_calibration.ros.sim_robot"), "--ros-args",
           "-p", f"model:={CONFIG / 'strict.yaml'}"]
    proc = NodeProcess(cmd, env, tmp_path / "dwell.log")
    deadline = time.monotonic() + GUARD
    while proc.alive() and "true robot" not in proc.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.stop() == 0 and "true robot" in proc.output(), proc.output()
    driven = subprocess.run([*cmd, "-p", "motion:=trajectory"], env=env, capture_output=True,
                            text=True, timeout=GUARD)
    said = driven.stdout + driven.stderr
    assert driven.returncode == 2, said
    assert "parameter 'motion' is trajectory, but the ROS interface package control_msgs " \
           "cannot be imported" in said and "make setup" in said, said
    assert "Traceback" not in said


def test_node_without_control_msgs_and_tf2_msgs_says_what_it_leaves_out(tmp_path: Path) -> None:
    """The node runs without them (they are only for ~/run_plan and the RViz view), and
    says once what it does not serve and which package that needs."""
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    env["ROS_HOME"] = str(tmp_path / "ros_home")
    cmd = [*without(("control_msgs", "tf2_msgs"), "poe_calibration.ros.calibration_node"),
           "--ros-args", "-p", f"model:={NOMINAL}"]
    proc = NodeProcess(cmd, env, tmp_path / "node.log")
    deadline = time.monotonic() + GUARD
    while proc.alive() and READY not in proc.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    code, out = proc.stop(), proc.output()
    assert code == 0 and READY in out, out
    assert "~/run_plan not served: the ROS interface package control_msgs cannot be " \
           "imported" in out, out
    assert "~/markers and /tf_static not published: the ROS interface package tf2_msgs " \
           "cannot be imported" in out, out
    assert "Traceback" not in out


def test_sim_robot_takes_a_package_url(tmp_path: Path) -> None:
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    proc = NodeProcess([script("sim_robot"), "--ros-args", "-p",
                        "model:=package://poe_calibration/config/paper_6dof/strict.yaml"],
                       env, tmp_path / "sim.log")
    deadline = time.monotonic() + GUARD
    while proc.alive() and "true robot" not in proc.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    code = proc.stop()
    assert code == 0 and "true robot paper_6dof_strict" in proc.output(), proc.output()
