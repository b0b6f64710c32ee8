"""Start-up of the ``poe-calibrate`` commands and of the node, as whole processes.

Each round runs, one after the other: ``python -c "import numpy"`` (the reference),
``poe-calibrate --help``, ``calibrate`` on 100 samples (the paper's 6-DoF robot, written
seeded into a temporary folder first), a plain rosbags decode of
``bags/paper_6dof_session`` (a process that opens it with rosbags' AnyReader and
deserialises every message), ``replay`` of the same bag, and ``python -c pass`` with
and without the ROS wheels' bootstrapper (which re-executes the interpreter once to set
the library path). Rounds alternate the processes so that a busy spell of the machine
slows all of them alike; the tables give medians over rounds, of all runs and of each
(the load changes from one run to the next on a shared machine). Then one ``-X
importtime`` run of each command says where its time goes, and the node
(``calibration_node`` with the 6-DoF model) is started a few times and timed from
process start until its services answer discovery, on loopback.

Usage: benchmarks/startup.py [--runs N] [--rounds N] [--node-runs N] [--out benchmarks/STARTUP.md]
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
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BAG = ROOT / "bags" / "paper_6dof_session"
MODEL = ROOT / "config" / "paper_6dof" / "nominal.yaml"
BIN = Path(sys.executable).parent
DECODE = ("import sys\nfrom pathlib import Path\nfrom rosbags.highlevel import AnyReader\n"
          "with AnyReader([Path(sys.argv[1])]) as reader:\n"
          "    for conn, _, raw in reader.messages(connections=reader.connections):\n"
          "        reader.deserialize(raw, conn.msgtype)\n")
TARGETS = {"poe-calibrate --help": ("import numpy", 1.5),
           "calibrate, 100 samples": ("import numpy", 3.0),
           "replay, bundled 6-DoF bag": ("rosbags decode of the bag", 2.0)}
NODE_TARGET = 1.5  # s, start to services up, on a quiet machine


def user_environment() -> dict[str, str]:
    """This environment as a user's shell has it: without the marker and library path
    the bootstrapper set for this process, so that each child bootstraps itself."""
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env.pop("LD_LIBRARY_PATH", None)
    return env


def commands(work: Path) -> dict[str, list[str]]:
    py, cli = str(sys.executable), str(BIN / "poe-calibrate")
    return {
        "python -c pass (bootstrapped already)": [py, "-c", "pass"],
        "python -c pass": [py, "-c", "pass"],
        "import numpy": [py, "-c", "import numpy"],
        "import numpy, scipy.linalg (for scale; no command needs it)": [
            py, "-c", "import numpy, scipy.linalg"],
        "poe-calibrate --help": [cli, "--help"],
        "calibrate, 100 samples": [cli, "calibrate", str(MODEL), str(work / "samples.csv"),
                                   "--output", str(work / "result.yaml")],
        "rosbags decode of the bag": [py, "-c", DECODE, str(BAG)],
        "replay, bundled 6-DoF bag": [cli, "replay", str(BAG), str(MODEL)],
    }


def write_samples(work: Path) -> None:
    from poe_calibration.core.planning.simulate import Setup, simulated_samples
    from poe_calibration.io.model_yaml import load_model
    from poe_calibration.io.samples_csv import write_samples_csv

    nominal = load_model(MODEL)
    truth = load_model(MODEL.with_name("strict.yaml"))
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(0))
    write_samples_csv(work / "samples.csv", samples, nominal.length_unit)


def run_once(cmd: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True, timeout=300)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr}")
    return elapsed


def rounds_of(cmds: dict[str, list[str]], rounds: int) -> dict[str, list[float]]:
    env, bootstrapped = user_environment(), dict(os.environ)
    times: dict[str, list[float]] = {name: [] for name in cmds}
    for name, cmd in cmds.items():  # one untimed round: files in the page cache
        run_once(cmd, bootstrapped if "already" in name else env)
    for _ in range(rounds):
        for name, cmd in cmds.items():
            times[name].append(run_once(cmd, bootstrapped if "already" in name else env))
    return times


def import_profile(cmd: list[str], top: int = 6) -> str:
    """The slowest top-level imports of one ``-X importtime`` run, cumulative ms."""
    if Path(cmd[0]).name == "poe-calibrate":
        cmd = [sys.executable, "-X", "importtime", "-m", "poe_calibration.cli.main", *cmd[1:]]
    else:
        cmd = [cmd[0], "-X", "importtime", *cmd[1:]]
    err = subprocess.run(cmd, env=user_environment(), stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, timeout=300).stderr
    rows = []
    for line in err.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|")
        if cumulative.strip().isdigit() and not name.startswith("  "):  # top level
            rows.append((int(cumulative) / 1e3, name.strip()))
    total = sum(ms for ms, _ in rows)
    slow = sorted(rows, reverse=True)[:top]
    return (f"{total:.0f} ms of imports: " +
            ", ".join(f"{name} {ms:.0f}" for ms, name in slow))


def node_start(runs: int, domain_id: int) -> list[float]:
    """Seconds from starting ``calibration_node`` until its ``~/identify`` and
    ``~/capture`` services are seen by a client on loopback (``runs`` fresh nodes):
    the measure of benchmarks/node_startup.py, which splits it further."""
    sys.path.insert(0, str(ROOT / "test"))  # the test rig is not part of the package
    sys.path.insert(0, str(HERE))
    from node_startup import start_to_ready
    from ros_rig import RosClient, ros_environment, shm_clean

    out = []
    with tempfile.TemporaryDirectory(prefix="startup_node.") as tmp:
        env = ros_environment(domain_id, Path(tmp) / "ros_log")
        env["AMENT_PREFIX_PATH"] = env.get("AMENT_PREFIX_PATH", str(BIN.parent))
        env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        env.pop("LD_LIBRARY_PATH", None)
        client = RosClient("startup_probe", domain_id)
        try:
            for run in range(runs):
                out.append(start_to_ready(client, env, Path(tmp), run)[1])
                client.spin_for(1.0)  # let the node's endpoints leave discovery
        finally:
            client.close()
            shm_clean()
    return out


def spread(values: list[float]) -> str:
    p10, p50, p90 = np.percentile(values, [10, 50, 90])
    return f"{p50:.3f} | {p10:.3f}-{p90:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=9, help="rounds of each run")
    parser.add_argument("--runs", type=int, default=3,
                        help="runs (a minute or more apart, as the load changes)")
    parser.add_argument("--node-runs", type=int, default=5, help="0: skip the node")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID",
                                                                            "70")))
    parser.add_argument("--out", type=Path, default=HERE / "STARTUP.md")
    args = parser.parse_args()
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    with tempfile.TemporaryDirectory(prefix="startup.") as tmp:
        work = Path(tmp)
        write_samples(work)
        cmds = commands(work)
        times: dict[str, list[float]] = {name: [] for name in cmds}
        runs = []  # per run: load average before, and each process's median
        for _ in range(args.runs):
            before = os.getloadavg()[0]
            run = rounds_of(cmds, args.rounds)
            for name, t in run.items():
                times[name] += t
            runs.append((before, {name: statistics.median(t) for name, t in run.items()}))
        profiles = {name: import_profile(cmd) for name, cmd in cmds.items()
                    if "pass" not in name}
        # the node itself (the calibration_node entry point imports it inside main)
        profiles["the node's module (import only)"] = import_profile(
            [sys.executable, "-c", "import poe_calibration.ros.node"])
    load_after = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    node = node_start(args.node_runs, args.domain_id) if args.node_runs else []
    med = {name: statistics.median(t) for name, t in times.items()}
    lines = [
        "# Start-up of the commands and the node",
        "",
        f"Made by `benchmarks/startup.py` on {dt.date.today().isoformat()}: "
        f"{os.cpu_count()} cores, {platform.system()} {platform.release()}, Python "
        f"{platform.python_version()}, numpy {np.__version__}. Whole processes, "
        f"{args.runs} runs of {args.rounds} interleaved rounds, each after an untimed "
        f"one (wall time, s: median over all rounds | 10th-90th percentile). Load "
        f"average before: {load}; after: {load_after}.",
        "",
        "| process | median | p10-p90 | ratio | target |",
        "|---|---:|---:|---:|---|",
    ]
    for name, t in times.items():
        ref, limit = TARGETS.get(name, ("import numpy", None))
        ratio = med[name] / med[ref]
        verdict = "" if limit is None else (
            f"<= {limit:g} x {ref}: {'met' if ratio <= limit else 'NOT met'}")
        lines.append(f"| {name} | {spread(t)} | "
                     f"{ratio:.2f} x {ref} | {verdict} |")
    lines += ["", "Per run (medians of its rounds):", "",
              "| run | load (1 min) | " + " | ".join(TARGETS) + " |",
              "|---:|---:|" + "---:|" * len(TARGETS)]
    for i, (before, m) in enumerate(runs, start=1):
        lines.append(f"| {i} | {before:.2f} | " + " | ".join(
            f"{m[name] / m[ref]:.2f} x" for name, (ref, _) in TARGETS.items()) + " |")
    boot = med["python -c pass"] - med["python -c pass (bootstrapped already)"]
    lines += [
        "",
        f"The bootstrapper's re-exec costs {boot * 1e3:.0f} ms a process (`python -c pass` "
        "with and without its marker). Where the rest goes, from one `python -X "
        "importtime` run each (top-level imports, cumulative; importtime itself adds a "
        "little):",
        "",
        *[f"- {name}: {text}" for name, text in profiles.items()],
        "",
    ]
    if node:
        lines += [
            f"Node start to ready (`calibration_node`, 6-DoF model, until `~/identify` and "
            f"`~/capture` are discovered by a client on loopback), {len(node)} fresh "
            f"nodes: median {statistics.median(node):.2f} s, range {min(node):.2f}-"
            f"{max(node):.2f} s (target < {NODE_TARGET:g} s on a quiet machine).",
            "",
        ]
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
