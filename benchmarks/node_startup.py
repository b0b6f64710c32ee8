"""calibration_node: time from process start to ready (its services answerable).

Each run starts the console script (the paper's 6-DoF nominal model, an empty sample
log) and a client in this process waits, on loopback Fast DDS, until ``~/capture`` and
``~/identify`` are available (ready), then for the first ``~/status``; times are from
the ``Popen`` call. The node's own start-up log line (its wall clock) splits the time
into the node's work and discovery. Runs alternate with two import
timings in fresh interpreters: the modules the node imports before it is ready, and the
same plus scipy.signal and scipy.ndimage, which the node imported at start before they
were made lazy (only the clock-offset estimate uses them). The speed gauge of
``benchmarks/run.py`` is read before and after, to tell a slower moment of the machine
from a regression.

Usage: benchmarks/node_startup.py [--runs N] [--out benchmarks/NODE_STARTUP.md]
Loopback only, ROS_DOMAIN_ID 87 by default.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "test"))  # the test rig is not part of the package
sys.path.insert(0, str(HERE))
from node_throughput import machine  # noqa: E402
from ros_rig import NodeProcess, RosClient, ros_environment, script, shm_clean  # noqa: E402
from run import reference_workload  # noqa: E402

CONFIG = HERE.parent / "config" / "paper_6dof"
TARGET_S = 1.5
NODE_IMPORTS = "import poe_calibration.ros.node"
OLD_IMPORTS = NODE_IMPORTS + "; import scipy.signal, scipy.ndimage"


def import_time(statement: str) -> float:
    """Wall time (s) of a fresh interpreter running ``statement``."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", statement], check=True)
    return time.perf_counter() - start


def start_to_ready(client: RosClient, env: dict[str, str], work: Path,
                   run: int) -> tuple[float, float, float]:
    """Seconds from starting the node to its start-up log line (the node built, about to
    spin), to both services available here, and to the first status received."""
    from poe_calibration_msgs.msg import CalibrationStatus
    from poe_calibration_msgs.srv import Identify
    from std_srvs.srv import Trigger

    statuses: list[CalibrationStatus] = []
    sub = client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                          statuses.append, 10)
    capture = client.node.create_client(Trigger, "/poe_calibration/capture")
    identify = client.node.create_client(Identify, "/poe_calibration/identify")
    cmd = [script("calibration_node"), "--ros-args",
           "-p", f"model:={CONFIG / 'nominal.yaml'}",
           "-p", f"sample_log:={work / f'run{run}' / 'samples.csv'}"]
    wall, start = time.time(), time.monotonic()
    node = NodeProcess(cmd, env, work / f"node{run}.log")
    try:
        if not client.spin_until(lambda: capture.service_is_ready()
                                 and identify.service_is_ready(), 60):
            raise RuntimeError(f"node not ready within 60 s:\n{node.output()}")
        services = time.monotonic() - start
        client.spin_until(lambda: statuses, 60)
        status = time.monotonic() - start
        line = next(x for x in node.output().splitlines() if "logging samples to" in x)
        built = float(re.search(r"\[(\d+\.\d+)\]", line).group(1)) - wall  # node's clock
        return built, services, status
    finally:
        node.stop()
        client.node.destroy_subscription(sub)
        client.node.destroy_client(capture)
        client.node.destroy_client(identify)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--domain-id", type=int, default=87)
    parser.add_argument("--out", type=Path, default=HERE / "NODE_STARTUP.md")
    args = parser.parse_args(argv)
    gauge = reference_workload()
    load = Path("/proc/loadavg").read_text().split()[:3]
    built, ready, status, new, old, gauges = [], [], [], [], [], []
    with tempfile.TemporaryDirectory(prefix="node_startup.") as tmp:
        work = Path(tmp)
        env = ros_environment(args.domain_id, work / "ros_log")
        os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                "ROS_DOMAIN_ID", "ROS_LOG_DIR")})
        client = RosClient("node_startup_bench", args.domain_id)
        try:
            for run in range(args.runs):
                gauges.append(reference_workload())
                times = start_to_ready(client, env, work, run)
                for column, value in zip((built, ready, status), times, strict=True):
                    column.append(value)
                new.append(import_time(NODE_IMPORTS))
                old.append(import_time(OLD_IMPORTS))
        finally:
            client.close()
            shm_clean()
    gauge_after = reference_workload()
    load_after = Path("/proc/loadavg").read_text().split()[:3]
    median = statistics.median(ready)
    calm = min(range(args.runs), key=gauges.__getitem__)  # the run at the quietest moment

    def row(label: str, times: list[float]) -> str:
        return (f"| {label} | {statistics.median(times):.2f} s | {min(times):.2f}-"
                f"{max(times):.2f} s |")

    text = "\n".join([
        "# calibration_node start-up",
        "",
        f"{dt.date.today().isoformat()}, {machine()}; `benchmarks/node_startup.py` "
        f"({args.runs} runs each, interleaved). Load average {' '.join(load)} before, "
        f"{' '.join(load_after)} after; speed gauge {gauge:.0f} us before, "
        f"{gauge_after:.0f} us after (see RESULTS.md for what it reads in quiet minutes).",
        "",
        "| measure | median | min-max |",
        "|---|---:|---:|",
        row("start to the node's start-up log line (built, about to spin)", built),
        row("start to ready: `~/capture` and `~/identify` available to a client", ready),
        row("start to the first `~/status` received", status),
        row(f"fresh interpreter: `{NODE_IMPORTS}`", new),
        row("fresh interpreter: the same + scipy.signal, scipy.ndimage (before)", old),
        "",
        f"Target: start to ready under {TARGET_S} s on a quiet machine. This run: median "
        f"{median:.2f} s; the run at the lowest gauge ({gauges[calm]:.0f} us, read just "
        f"before it): {ready[calm]:.2f} s ({'ok' if ready[calm] < TARGET_S else 'over'}).",
        "",
    ])
    print(text)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
