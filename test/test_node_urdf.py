"""calibration_node takes its nominal model from a URDF: the `robot_description`
parameter (XML text, as ROS passes it) or a `.urdf` file, with base_link and tip_link."""

from __future__ import annotations

from pathlib import Path

import yaml
from poe_calibration_msgs.msg import CalibrationStatus
from ros_domain import domain_id
from ros_rig import GUARD, NodeProcess, RosClient, ros_environment, script, shm_clean
from test_urdf_dh import PAPER_URDF

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)


def start(tmp_path: Path, params: dict[str, object]) -> NodeProcess:
    """The node with a --params-file (multi-line XML does not fit on a command line)."""
    file = tmp_path / "params.yaml"
    file.write_text(yaml.safe_dump({"poe_calibration": {"ros__parameters": params}}))
    return NodeProcess([script("calibration_node"), "--ros-args", "--params-file", str(file)],
                       ros_environment(DOMAIN_ID, tmp_path / "ros_log"), tmp_path / "node.log")


def test_robot_description_gives_the_nominal_model(tmp_path: Path, monkeypatch) -> None:
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, env[key])
    node = start(tmp_path, {"robot_description": PAPER_URDF, "base_link": "base_link",
                            "tip_link": "tool0", "sample_log": str(tmp_path / "s.csv"),
                            "status_period": 0.2})
    client = RosClient("test_urdf_client", DOMAIN_ID)
    statuses: list[CalibrationStatus] = []
    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    statuses.append, 10)
    try:
        assert client.spin_until(lambda: statuses, GUARD), node.output()
        # six revolute joints from the URDF: 4r + 2t + 6 = 30 identifiable parameters
        assert statuses[-1].expected_rank == 30, node.output()
        assert node.alive()
    finally:
        client.close()
        node.stop()
        shm_clean()


def test_urdf_without_links_or_with_an_unknown_link_exits_2(tmp_path: Path) -> None:
    node = start(tmp_path, {"robot_description": PAPER_URDF, "base_link": "base_link",
                            "sample_log": str(tmp_path / "s.csv")})
    assert node.wait(timeout=20) == 2
    assert "'base_link' and 'tip_link'" in node.output()
    node = start(tmp_path, {"robot_description": PAPER_URDF, "base_link": "base_link",
                            "tip_link": "flange_x", "sample_log": str(tmp_path / "s2.csv")})
    assert node.wait(timeout=20) == 2
    out = node.output()
    assert "'robot_description'" in out and "flange_x" in out and "Traceback" not in out, out
