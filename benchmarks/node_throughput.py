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

Both phases run once per variant of the node, one after the other under the same load:
the node on each of rclpy's executors of ``poe_calibration.ros.runner.EXECUTORS``
(``--executors``), and with ``--before REV`` the node of an earlier commit (its package
exported with ``git archive`` and put first on PYTHONPATH, run from its own
``calibration_node`` module), e.g. the stream pump the executors replaced.

Usage: benchmarks/node_throughput.py [--window S] [--executors events,multi]
       [--before REV] [--out benchmarks/NODE.md]
Loopback only, ROS_DOMAIN_ID 88 by default.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from poe_calibration_msgs.msg import CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rclpy.parameter import Parameter

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import write_samples_csv
from poe_calibration.ros.sim_robot import SimRobot

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "test"))  # the test rig is not part of the package
from ros_rig import NodeProcess, RosClient, ros_environment, shm_clean  # noqa: E402

CONFIG = HERE.parent / "config" / "paper_6dof"
JOINT_RATE, POSE_RATE = 1000.0, 250.0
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


# The node with the pump off (every entity an ordinary callback, as on an rclpy version
# the pump was not checked on) on the executor sys.argv[1]
SERVE = ("import sys; from poe_calibration.ros import pump; pump.POLLING = False; "
         "from poe_calibration.ros.node import NODE_NAME, CalibrationNode; "
         "from poe_calibration.ros.runner import run; "
         "sys.exit(run(CalibrationNode, NODE_NAME, sys.argv, executor=sys.argv[1]))")



@dataclass(frozen=True)
class Variant:
    """One node under test: a label, how to start it, and its environment additions."""

    label: str
    prefix: tuple[str, ...]
    env: tuple[tuple[str, str], ...] = ()


def executor_variant(name: str) -> Variant:
    """This checkout's node on the executor ``name`` of ``runner.EXECUTORS``, the pump
    off; ``pump``: the node as its console script runs it."""
    if name == "pump":
        return Variant("pump", (sys.executable, "-m", "poe_calibration.ros.calibration_node"))
    return Variant(f"{name} executor", (sys.executable, "-c", SERVE, name))


def before_variant(rev: str, work: Path) -> Variant:
    """The node of commit ``rev``: its package exported beside the checkout's."""
    repo = HERE.parent
    commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", rev],
                            capture_output=True, text=True, check=True).stdout.strip()
    code = work / f"before-{commit}"
    code.mkdir()
    archive = subprocess.run(["git", "-C", str(repo), "archive", commit, "poe_calibration"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(code)], input=archive, check=True)
    return Variant(f"{commit} (before)", (sys.executable, "-m",
                                          "poe_calibration.ros.calibration_node"),
                   (("PYTHONPATH", str(code)),))


def node_cmd(variant: Variant, log: Path, *params: str) -> list[str]:
    args = [*variant.prefix, "--ros-args", "-p", f"model:={CONFIG / 'nominal.yaml'}",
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

    def buffering(self, variant: Variant, window: float) -> dict[str, float]:
        run = self.work / f"buffering-{len(list(self.work.glob('buffering-*')))}"
        node = NodeProcess(node_cmd(variant, run / "samples.csv", "resume:=false"),
                           self.env | dict(variant.env), self.work / f"{run.name}.log",
                           cwd=self.work)  # not the checkout: it would come first on sys.path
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
                "joint_published": (p1[0] - p0[0]) / (t1 - t0),
                "pose_published": (p1[1] - p0[1]) / (t1 - t0),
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

    def identify(self, variant: Variant, repeats: int) -> dict[str, float]:
        log = self.work / f"identify-{len(list(self.work.glob('identify-*')))}" / "samples.csv"
        log.parent.mkdir(parents=True)
        truth = load_model(CONFIG / "strict.yaml")
        rng = np.random.default_rng(7)
        theta = random_theta(truth, 200, rng)
        write_samples_csv(log, Samples(truth.joint_names, theta,
                                       measure(truth, theta, 0.02, 2e-4, rng),
                                       np.arange(200.0)), "mm")
        node = NodeProcess(node_cmd(variant, log, "auto_capture:=false"),
                           self.env | dict(variant.env), self.work / f"{log.parent.name}.log",
                           cwd=self.work)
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


def keeps_up(buf: dict[str, float]) -> bool:
    """Every message accepted and no backlog growing over the window."""
    return min(buf["joint_received"], buf["pose_received"]) > 0.99 and (
        buf["joint_gap_end"] - buf["joint_gap_start"] < 0.01 * JOINT_RATE * buf["window"])


def table(runs: list[tuple[Variant, dict[str, float], dict[str, float]]]) -> list[str]:
    """One column per variant, side by side; the first is the bar for the CPU ratio."""
    bar = runs[0][1]["cpu"]

    def row(name: str, cell: Callable[[dict[str, float], dict[str, float]], str]) -> str:
        return f"| {name} | " + " | ".join(cell(b, i) for _, b, i in runs) + " |"

    return [
        "| measure | " + " | ".join(v.label for v, _, _ in runs) + " |",
        "|---|" + "---:|" * len(runs),
        row("generator published, JointState / PoseStamped",
            lambda b, i: f"{b['joint_published']:.0f} / {b['pose_published']:.0f} /s"),
        row("node CPU while buffering (% of one core; target < 25 %)",
            lambda b, i: f"{b['cpu'] * 100:.1f} %"),
        row(f"CPU / {runs[0][0].label}'s (supported API adopted if <= 1.5)",
            lambda b, i: f"{b['cpu'] / bar:.2f}"),
        row("JointState accepted (of published)",
            lambda b, i: f"{b['joint_rate']:.0f} /s ({b['joint_received'] * 100:.2f} %)"),
        row("PoseStamped accepted (of published)",
            lambda b, i: f"{b['pose_rate']:.0f} /s ({b['pose_received'] * 100:.2f} %)"),
        row("published - accepted, joints, window start → end",
            lambda b, i: f"{b['joint_gap_start']:.0f} → {b['joint_gap_end']:.0f}"),
        row("keeps up (all accepted, no growing backlog)",
            lambda b, i: "ok" if keeps_up(b) else "MISSED"),
        row("samples captured while buffering", lambda b, i: f"{b['samples']:.0f}"),
        row("`~/identify` round trip, 200 samples, streams running, median / max "
            "(target < 1 s)", lambda b, i: f"{i['median'] * 1e3:.0f} / {i['max'] * 1e3:.0f} ms"),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--window", type=float, default=10.0, help="measurement window (s)")
    parser.add_argument("--repeats", type=int, default=5, help="identify calls")
    parser.add_argument("--executors", default="pump,multi,single",
                        help="comma-separated: pump (the node as shipped) and keys of "
                             "runner.EXECUTORS (the node with the pump off)")
    parser.add_argument("--before", metavar="REV", default="",
                        help="also measure the node of this commit, first (the bar)")
    parser.add_argument("--domain-id", type=int, default=88)
    parser.add_argument("--out", type=Path, default=HERE / "NODE.md")
    args = parser.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory(prefix="node_throughput.") as tmp:
        variants = [executor_variant(name) for name in args.executors.split(",") if name]
        if args.before:
            variants.insert(0, before_variant(args.before, Path(tmp)))
        bench = Bench(args.domain_id, Path(tmp))
        try:
            for variant in variants:
                print(f"== {variant.label}", flush=True)
                buf = bench.buffering(variant, args.window)
                ident = bench.identify(variant, args.repeats)
                runs.append((variant, buf, ident))
        finally:
            bench.close()
            shm_clean()
    rerun = ("benchmarks/node_throughput.py" + (f" --before {args.before}" if args.before else "")
             + f" --executors {args.executors} --window {args.window:g}")
    text = "\n".join([
        "# calibration_node throughput",
        "",
        f"{dt.date.today().isoformat()}, {machine()}, load average "
        f"{os.getloadavg()[0]:.1f} at the end (the machine is shared). Load: an in-process "
        "`sim_robot` publishing the strict 6-DoF robot at 1 kHz JointState and 250 Hz "
        "PoseStamped over Fast DDS on loopback (the rates it reached are the first row). "
        "Each column is one node process, measured one after the other under the same "
        "load; CPU from /proc/<pid>/stat (user + system). Accepted counts come from "
        "`~/status` snapshots, published counts from the generator, read a few ms apart: "
        "hence ratios a hair above 100 %.",
        "",
        *table(runs),
        "",
        "Columns: `pump` is the node as shipped (streams drained by the pump thread, "
        "`~/identify` on its own thread, the rest on a single-threaded executor); the "
        "`executor` columns are the same node with the pump off (`pump.POLLING = False`), "
        "every entity an ordinary callback in a callback group of its own, the streams and "
        "`~/identify` apart, on `poe_calibration.ros.runner.EXECUTORS[name]` (`multi`: a "
        "MultiThreadedExecutor of two threads, `single`: SingleThreadedExecutor, "
        "`events`: rclpy.experimental.EventsExecutor); a commit `(before)` is the node "
        "at that commit.",
        "",
        f"Rerun: `AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python {rerun}` "
        "(writes this file; `--out` elsewhere).",
        "",
    ])
    print(text)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
