"""calibration_node under load: 1 kHz JointState + 250 Hz PoseStamped over Fast DDS.

Phase 1 (buffering): a fresh node (auto capture on) receives a simulated robot's
streams (the strict 6-DoF truth dwelling and moving, tracker noise 0.02 mm / 0.2 mrad)
from this process. Over a measurement window its CPU time is read from
/proc/<pid>/stat; its ``~/status`` counts of accepted messages are compared with what
was published (a node that does not keep up drops from its bounded queues, so the
counts fall behind), and the gap at the start and the end of the window tells whether a
backlog grows.

Phase 2 (identify): a node resuming a log of 200 noisy samples (auto capture off),
with the same streams still running, answers ``~/identify`` repeatedly; the round trip
is timed.

Usage: benchmarks/node_throughput.py [--window S] [--out benchmarks/NODE.md]
Loopback only, ROS_DOMAIN_ID 88 by default.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from poe_calibration_msgs.msg import CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rclpy.parameter import Parameter

from poe_calibration.core.model import random_theta
from poe_calibration.core.samples import Samples
from poe_calibration.core.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import write_samples_csv
from poe_calibration.ros.sim_robot import SimRobot

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "test"))  # the test rig is not part of the package
from ros_rig import NodeProcess, RosClient, ros_environment, script, shm_clean  # noqa: E402

CONFIG = HERE.parent / "config" / "paper_6dof"
JOINT_RATE, POSE_RATE = 1000.0, 250.0
CPU_TARGET, IDENTIFY_TARGET = 0.25, 1.0
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def machine() -> str:
    cpu = "unknown CPU"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    return (f"{os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}")


def node_cmd(log: Path, *params: str) -> list[str]:
    args = [script("calibration_node"), "--ros-args", "-p", f"model:={CONFIG / 'nominal.yaml'}",
            "-p", f"sample_log:={log}", "-p", "window:=0.3",
            "-p", "pose_still_tol_position:=0.0002", "-p", "pose_still_tol_orientation:=0.002",
            "-p", "status_period:=0.5"]
    for p in params:
        args += ["-p", p]
    return args


class Bench:
    """The load generator (an in-process SimRobot) and a status/service client."""

    def __init__(self, domain_id: int, work: Path) -> None:
        self.work = work
        self.env = ros_environment(domain_id, work / "ros_log")
        os.environ.update({k: self.env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                     "ROS_DOMAIN_ID", "ROS_LOG_DIR")})
        self.client = RosClient("node_throughput_bench", domain_id)
        self.statuses: list[CalibrationStatus] = []
        self.client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                             self.statuses.append, 10)
        overrides = [Parameter("model", value=str(CONFIG / "strict.yaml")),
                     Parameter("joint_rate", value=JOINT_RATE),
                     Parameter("pose_rate", value=POSE_RATE),
                     Parameter("dwell", value=1.0), Parameter("move_time", value=0.5),
                     Parameter("seed", value=1)]
        self.sim = SimRobot(context=self.client.context, parameter_overrides=overrides)
        self.sim.start()

    def status_after(self, after: float, timeout: float = 5.0) -> CalibrationStatus:
        """The first status published after monotonic time ``after`` (node side)."""
        count = len(self.statuses)
        ok = self.client.spin_until(lambda: len(self.statuses) > count, timeout)
        if not ok:
            raise TimeoutError("no status from the node")
        return self.statuses[-1]

    def buffering(self, window: float) -> dict[str, float]:
        log = self.work / "buffering" / "samples.csv"
        node = NodeProcess(node_cmd(log, "resume:=false"), self.env, self.work / "node1.log")
        try:
            self.client.spin_until(lambda: self.statuses and self.statuses[-1].poses > 0, 20)
            self.client.spin_for(2.0)  # warm up
            s0 = self.status_after(time.monotonic())
            p0, c0, t0 = list(self.sim.published), cpu_seconds(node.pid), time.monotonic()
            self.client.spin_for(window)
            s1 = self.status_after(time.monotonic())
            p1, c1, t1 = list(self.sim.published), cpu_seconds(node.pid), time.monotonic()
            return {
                "window": t1 - t0,
                "cpu": (c1 - c0) / (t1 - t0),
                "joint_rate": (s1.joint_states - s0.joint_states) / (t1 - t0),
                "pose_rate": (s1.poses - s0.poses) / (t1 - t0),
                "joint_received": (s1.joint_states - s0.joint_states) / max(p1[0] - p0[0], 1),
                "pose_received": (s1.poses - s0.poses) / max(p1[1] - p0[1], 1),
                "joint_gap_start": p0[0] - s0.joint_states,
                "joint_gap_end": p1[0] - s1.joint_states,
                "pose_gap_start": p0[1] - s0.poses,
                "pose_gap_end": p1[1] - s1.poses,
                "samples": s1.samples,
            }
        finally:
            node.stop()

    def identify(self, repeats: int) -> dict[str, float]:
        log = self.work / "identify" / "samples.csv"
        log.parent.mkdir(parents=True)
        truth = load_model(CONFIG / "strict.yaml")
        rng = np.random.default_rng(7)
        theta = random_theta(truth, 200, rng)
        write_samples_csv(log, Samples(truth.joint_names, theta,
                                       measure(truth, theta, 0.02, 2e-4, rng),
                                       np.arange(200.0)), "mm")
        node = NodeProcess(node_cmd(log, "auto_capture:=false"), self.env,
                           self.work / "node2.log")
        try:
            self.statuses.clear()
            self.client.spin_until(lambda: self.statuses and self.statuses[-1].poses > 0, 20)
            times, used, message = [], 0, ""
            for _ in range(repeats):
                t = time.perf_counter()
                response = self.client.call(Identify, "/poe_calibration/identify",
                                            Identify.Request(), timeout=30)
                times.append(time.perf_counter() - t)
                if response is None or not response.success:
                    raise RuntimeError(f"identify failed: {response and response.message}")
                used, message = response.model.samples_used, response.message
                self.client.spin_for(0.2)
            return {"median": statistics.median(times), "max": max(times), "samples": used,
                    "repeats": repeats, "message": message}
        finally:
            node.stop()

    def close(self) -> None:
        self.sim.stop()
        self.sim.destroy_node()
        self.client.close()


def table(buf: dict[str, float], ident: dict[str, float]) -> list[str]:
    ok_cpu = buf["cpu"] < CPU_TARGET
    keeps_up = min(buf["joint_received"], buf["pose_received"]) > 0.99 and (
        buf["joint_gap_end"] - buf["joint_gap_start"] < 0.01 * JOINT_RATE * buf["window"])
    ok_id = ident["max"] < IDENTIFY_TARGET
    return [
        "| measure | value | target | |",
        "|---|---:|---:|---|",
        f"| node CPU while buffering ({buf['window']:.0f} s window) | {buf['cpu'] * 100:.1f} % "
        f"of one core | < 25 % | {'ok' if ok_cpu else 'MISSED'} |",
        f"| JointState accepted | {buf['joint_rate']:.0f} /s ({buf['joint_received'] * 100:.2f} %"
        f" of published) | 1000 /s | {'ok' if keeps_up else 'MISSED'} |",
        f"| PoseStamped accepted | {buf['pose_rate']:.0f} /s ({buf['pose_received'] * 100:.2f} %"
        f" of published) | 250 /s | {'ok' if keeps_up else 'MISSED'} |",
        f"| published - accepted, window start → end | joints {buf['joint_gap_start']:.0f} → "
        f"{buf['joint_gap_end']:.0f}, poses {buf['pose_gap_start']:.0f} → "
        f"{buf['pose_gap_end']:.0f} | not growing | {'ok' if keeps_up else 'MISSED'} |",
        f"| samples captured while buffering | {buf['samples']:.0f} | | |",
        f"| `~/identify` round trip, {ident['samples']:.0f} samples, streams running "
        f"(median / max of {ident['repeats']:.0f}) | {ident['median'] * 1e3:.0f} / "
        f"{ident['max'] * 1e3:.0f} ms | < 1 s | {'ok' if ok_id else 'MISSED'} |",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--window", type=float, default=10.0, help="measurement window (s)")
    parser.add_argument("--repeats", type=int, default=5, help="identify calls")
    parser.add_argument("--domain-id", type=int, default=88)
    parser.add_argument("--out", type=Path, default=HERE / "NODE.md")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="node_throughput.") as tmp:
        bench = Bench(args.domain_id, Path(tmp))
        try:
            buf = bench.buffering(args.window)
            ident = bench.identify(args.repeats)
        finally:
            bench.close()
            shm_clean()
    rows = table(buf, ident)
    text = "\n".join([
        "# calibration_node throughput",
        "",
        f"{dt.date.today().isoformat()}, {machine()}; `benchmarks/node_throughput.py` "
        f"(window {args.window:g} s). Load: an in-process `sim_robot` publishing the strict "
        "6-DoF robot at 1 kHz JointState and 250 Hz PoseStamped over Fast DDS on loopback; "
        "the node runs from its console script (stream subscriptions drained in batches by a "
        "pump thread every 5 ms, services and status on a single-threaded executor, "
        "`~/identify` on its own thread). CPU from /proc/<pid>/stat (user + system). "
        "Accepted counts come from `~/status` snapshots, published counts from the "
        "generator, read a few ms apart: hence ratios a hair above 100 %.",
        "",
        *rows,
        "",
        f"Last identify answer: {ident['message']}",
        "",
    ])
    print(text)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
