"""calibration_node and sim_robot validate their parameters at start.

A bad value makes the node log a message naming the parameter and exit with code 2
(never a traceback); good values start it.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from ros_domain import domain_id
from ros_rig import NodeProcess, ros_environment, script, shm_clean

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
NOMINAL = str(CONFIG / "nominal.yaml")


def run(tmp_path: Path, name: str, *params: str) -> tuple[int, str]:
    """Start ``name`` with ``params`` (name:=value), wait for its exit."""
    args = [script(name), "--ros-args"]
    for p in params:
        args += ["-p", p]
    proc = NodeProcess(args, ros_environment(DOMAIN_ID, tmp_path / "ros_log"),
                       tmp_path / f"{name}.log")
    try:
        code = proc.wait(timeout=20)
    finally:
        proc.stop()
    return code, proc.output()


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
    ((f"model:={NOMINAL}", "max_time_offset:=0.9"), "'max_time_offset'", "window"),
    ((f"model:={NOMINAL}", "min_samples:=-3"), "'min_samples'", ">= 0"),
    ((f"model:={NOMINAL}", "auto_capture:=maybe"), "'auto_capture'", "boolean"),
    ((f"model:={NOMINAL}", "point_topic:=/tracker/point", "pose_topic:=/other/pose"),
     "'point_topic'", "both set"),
    ((f"model:={NOMINAL}", "point_topic:=/tracker/point"), "'point_topic'", "no targets"),
    ((f"model:={NOMINAL}", "point_target:=T0"), "'point_target'", "'point_topic'"),
    ((f"model:={NOMINAL}", "next_pose_candidates:=-1"), "'next_pose_candidates'", ">= 0"),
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
