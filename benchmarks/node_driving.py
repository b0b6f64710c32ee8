"""calibration_node while ``~/run_plan`` drives: node CPU against the buffering budget.

The load of benchmarks/node_throughput.py (1 kHz JointState + 250 Hz PoseStamped of the
strict 6-DoF truth over Fast DDS on loopback), but from ``sim_robot`` in its own
process with ``motion:=trajectory``, driven by the node through FollowJointTrajectory:
a ``~/run_plan`` goal for the first ``--poses`` rows of config/paper_6dof/poses_50.csv
(no identification). The node's CPU time (/proc/<pid>/stat, user + system) is read at
the goal's acceptance and at its result; the budget is the buffering one of
benchmarks/NODE.md (< 25 % of one core).

Usage: benchmarks/node_driving.py [--poses N] [--out benchmarks/NODE_DRIVING.md]
Loopback only, ROS_DOMAIN_ID 87 by default.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
import tempfile
import time
from pathlib import Path

from node_throughput import CONFIG, CPU_TARGET, JOINT_RATE, POSE_RATE, cpu_seconds, machine

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "test"))  # the test rig is not part of the package
from ros_rig import NodeProcess, RosClient, ros_environment, script, shm_clean  # noqa: E402


def run(poses: int, domain_id: int, work: Path) -> dict[str, float]:
    from poe_calibration_msgs.action import RunPlan
    from rclpy.action import ActionClient

    plan = work / "poses.csv"
    lines = (CONFIG / "poses_50.csv").read_text().splitlines()
    plan.write_text("\n".join(lines[:poses + 1]) + "\n")
    env = ros_environment(domain_id, work / "ros_log")
    sim = NodeProcess([script("sim_robot"), "--ros-args", "-p", f"model:={CONFIG / 'strict.yaml'}",
                       "-p", "motion:=trajectory", "-p", f"joint_rate:={JOINT_RATE}",
                       "-p", f"pose_rate:={POSE_RATE}"], env, work / "sim.log")
    node = NodeProcess([script("calibration_node"), "--ros-args",
                        "-p", f"model:={CONFIG / 'nominal.yaml'}",
                        "-p", f"sample_log:={work / 'samples.csv'}", "-p", "window:=0.3",
                        "-p", "sigma_position:=2e-05", "-p", "sigma_orientation:=0.0002",
                        "-p", "max_joint_speed:=1.5", "-p", "status_period:=0.5"],
                       env, work / "node.log")
    client = RosClient("node_driving_bench", domain_id)
    try:
        action = ActionClient(client.node, RunPlan, "/poe_calibration/run_plan")
        if not client.spin_until(action.server_is_ready, 60):
            raise RuntimeError(f"no ~/run_plan:\n{node.output()}")
        client.spin_for(3.0)  # discovery settles, the streams flow
        sent = action.send_goal_async(RunPlan.Goal(poses_file=str(plan), identify=False))
        client.spin_until(sent.done, 30)
        cpu0, t0 = cpu_seconds(node.pid), time.monotonic()
        got = sent.result().get_result_async()
        client.spin_until(got.done, 30.0 * poses)
        cpu1, t1 = cpu_seconds(node.pid), time.monotonic()
        result = got.result().result
        return {"cpu": (cpu1 - cpu0) / (t1 - t0), "seconds": t1 - t0,
                "captured": result.captured, "skipped": result.skipped, "poses": poses}
    finally:
        client.close()
        node.stop()
        sim.stop()
        shm_clean()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--domain-id", type=int, default=87)
    parser.add_argument("--out", type=Path, default=HERE / "NODE_DRIVING.md")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="node_driving.") as tmp:
        r = run(args.poses, args.domain_id, Path(tmp))
    ok = "ok" if r["cpu"] < CPU_TARGET else "OVER"
    text = "\n".join([
        "# calibration_node while ~/run_plan drives", "",
        f"{dt.date.today()}, {machine()}; `benchmarks/node_driving.py --poses {r['poses']}`. "
        f"sim_robot (own process, motion trajectory) publishes {JOINT_RATE:g} Hz JointState "
        f"and {POSE_RATE:g} Hz PoseStamped while the node drives it through "
        "FollowJointTrajectory at max_joint_speed 1.5 rad/s; node CPU from /proc/<pid>/stat "
        "(user + system) from the goal's acceptance to its result.", "",
        "| measure | value | target | |", "|---|---:|---:|---|",
        f"| node CPU while driving | {r['cpu'] * 100:.1f} % of one core | "
        f"< {CPU_TARGET * 100:g} % (buffering budget, NODE.md) | {ok} |",
        f"| poses captured / skipped | {r['captured']:.0f} / {r['skipped']:.0f} of "
        f"{r['poses']:.0f} | | |",
        f"| driving time | {r['seconds']:.1f} s | | |", ""])
    args.out.write_text(text)
    print(text)
    return 0 if ok == "ok" else 1


if __name__ == "__main__":
    sys.exit(main())
