"""A live calibration over ROS 2 on the local host (``python -m poe_calibration.ros.demo``).

Starts ``calibration_node`` (nominal: the paper's 6-DoF model) and ``sim_robot``
(truth: the strict 6-DoF model, tracker noise 0.02 mm / 0.0002 rad, driven through its
FollowJointTrajectory server) as subprocesses, discovering on loopback only in a private
ROS domain; sends the node's ``~/run_plan`` goal for the 50 planned poses of
config/paper_6dof/poses_50.csv, 10 of them held out for verification, prints a line per
pose captured or skipped, the RMS errors before/after on the calibration samples and
on the verification poses, then the paper's four-point error of the nominal and of the
calibrated model (the RESULT.yaml the node wrote) against the truth on 500 fresh poses,
and the calibrated twists. Everything is stopped at the end
(SIGINT, then SIGKILL of each process group). The work folder (``--output``, default a
new ``poe_calibration_demo.*`` folder in the temporary directory) is kept: the sample
log, RESULT.yaml and the nodes' logs, and its path is printed.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.model.model import PAPER_SIGMA_ORIENTATION as SIGMA_O
from poe_calibration.core.model.model import PAPER_SIGMA_POSITION_M as SIGMA_P
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.io.model_yaml import load_model

DEFAULT_DOMAIN_ID = 89
MAX_JOINT_SPEED = 3.0  # rad/s: the simulated arm's moves (a real arm: far slower)
RUN_GUARD_S = 600.0  # the whole driven session, a hang guard
SERVER_WAIT_S = 30.0  # for the node's ~/run_plan, a hang guard
CONFIG = Path(__file__).resolve().parents[2] / "config" / "paper_6dof"


def _config_dir() -> Path:
    if CONFIG.is_dir():
        return CONFIG
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("poe_calibration")) / "config" / "paper_6dof"


def run(verification: int, domain_id: int, workdir: Path) -> int:
    """The demo; returns the exit code."""
    import rclpy
    from poe_calibration_msgs.action import RunPlan
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    config = _config_dir()
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id),
                      ROS_LOG_DIR=str(workdir / "ros_log"))
    os.environ.pop("ROS_STATIC_PEERS", None)
    session = workdir / "session"
    node_cmd = [*_module("calibration_node"), "--ros-args",
                "-p", f"model:={config / 'nominal.yaml'}",
                "-p", f"sample_log:={session / 'samples.csv'}", "-p", "resume:=false",
                "-p", f"planned_poses:={config / 'poses_50.csv'}",
                "-p", "window:=0.25",  # pose tolerances: from the model's noise
                "-p", f"sigma_position:={SIGMA_P!r}", "-p", f"sigma_orientation:={SIGMA_O!r}",
                "-p", f"max_joint_speed:={MAX_JOINT_SPEED}", "-p", "min_move_time:=0.3"]
    sim_cmd = [*_module("sim_robot"), "--ros-args", "-p", f"model:={config / 'strict.yaml'}",
               "-p", "motion:=trajectory", "-p", "joint_rate:=200.0", "-p", "pose_rate:=100.0",
               "-p", f"noise_position:={SIGMA_P!r}", "-p", f"noise_orientation:={SIGMA_O!r}"]
    print(f"ROS_DOMAIN_ID={domain_id}, loopback only; work folder {workdir}")
    procs = [_start(node_cmd, workdir / "calibration_node.log"),
             _start(sim_cmd, workdir / "sim_robot.log")]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("poe_calibration_demo", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    client = ActionClient(node, RunPlan, "/poe_calibration/run_plan")
    t0 = time.monotonic()
    try:
        if not _alive(procs):
            return 1
        if not client.wait_for_server(timeout_sec=SERVER_WAIT_S):
            print(f"error: no ~/run_plan action server after {SERVER_WAIT_S:g} s (the "
                  "calibration node's log below says why)", file=sys.stderr)
            return 1
        print(f"driving the 50 poses of {config / 'poses_50.csv'} ({verification} held out "
              f"for verification) at up to {MAX_JOINT_SPEED:g} rad/s:")
        goal = RunPlan.Goal(poses_file="", verification_count=verification, identify=True)
        sent = client.send_goal_async(goal, feedback_callback=lambda fb: _show(fb, t0))
        executor.spin_until_future_complete(sent, timeout_sec=30.0)
        handle = sent.result()
        if handle is None or not handle.accepted:
            print("error: the run_plan goal was not accepted", file=sys.stderr)
            return 1
        got = handle.get_result_async()
        while not got.done() and time.monotonic() - t0 < RUN_GUARD_S and _alive(procs):
            executor.spin_once(timeout_sec=0.1)
        if not got.done():  # a node that exited has been named by _alive
            if time.monotonic() - t0 >= RUN_GUARD_S:
                print(f"error: the driven session did not end within {RUN_GUARD_S:g} s",
                      file=sys.stderr)
            return 1
        result = got.result().result
        print(f"\nrun_plan: {result.message}")
        if not result.success:
            print("error: the run_plan goal failed (the message above)", file=sys.stderr)
            return 1
        _errors(result)
    finally:
        for proc in reversed(procs):
            _stop(proc)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    if not (session / "RESULT.yaml").is_file():
        print(f"error: run_plan succeeded but the node wrote no {session / 'RESULT.yaml'}",
              file=sys.stderr)
        return 1
    report(load_model(config / "nominal.yaml"), load_model(config / "strict.yaml"),
           load_model(session / "RESULT.yaml"))
    print(f"done in {time.monotonic() - t0:.1f} s")
    return 0


def _alive(procs: list[subprocess.Popen[bytes]]) -> bool:
    for proc, name in zip(procs, ("calibration_node", "sim_robot"), strict=True):
        if proc.poll() is not None:
            print(f"error: {name} exited with {proc.returncode}", file=sys.stderr)
            return False
    return True


def _show(message: Any, t0: float) -> None:
    """One line per pose captured or skipped, and every pause."""
    fb = message.feedback
    if fb.state.endswith("captured") or "skipped" in fb.state or "paused" in fb.state:
        print(f"  {time.monotonic() - t0:5.1f} s  pose {fb.pose_index:2d}  "
              f"({fb.pose_count} to drive)  samples {fb.samples:3d}  {fb.state}", flush=True)


def _errors(result: Any) -> None:
    """The RMS errors of the result: calibration samples and verification poses."""
    print("\nRMS error on the measured samples (m, rad), nominal -> calibrated:")
    for name, count in (("calibration", result.samples - result.verification_samples),
                        ("verification", result.verification_samples)):
        pos = [getattr(result, f"{name}_rms_position_{w}") for w in ("before", "after")]
        ori = [getattr(result, f"{name}_rms_orientation_{w}") for w in ("before", "after")]
        print(f"  {name:12s} ({count:2d} samples): position {pos[0]:.3e} -> {pos[1]:.3e} m, "
              f"orientation {ori[0]:.3e} -> {ori[1]:.3e} rad")


def _module(node: str) -> list[str]:
    """The command running ``node``'s console script with this interpreter (found
    wherever the package is importable: a venv or a colcon install)."""
    return [sys.executable, "-m", f"poe_calibration.ros.{node}"]


def _start(cmd: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``cmd`` in its own process group, its output in ``log``."""
    with open(log, "wb") as out:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)


def _stop(proc: subprocess.Popen[bytes], grace: float = 5.0) -> None:
    """SIGINT the process group (a node ends cleanly), SIGKILL it after ``grace`` s."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        if proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=grace)


def report(nominal: Model, truth: Model, calibrated: Model) -> None:
    """Four-point errors before/after on fresh poses, and the calibrated twists."""
    from poe_calibration.io.format import four_point_table

    theta = random_theta(truth, 500, np.random.default_rng(2024))
    unit = truth.length_unit
    print("\nfour-point error against the truth on 500 fresh verification poses:")
    errors = {label: model_error(model, truth, theta)
              for label, model in (("nominal", nominal), ("calibrated", calibrated))}
    print(four_point_table({k: (e.max(), e.mean()) for k, e in errors.items()}, unit))
    print(f"\ncalibrated twists [v ({unit}); ω] and difference to the truth:")
    for joint, true_joint in zip(calibrated.joints, truth.joints, strict=True):
        v, w = joint.twist[:3], joint.twist[3:]
        dv = np.linalg.norm(joint.twist[:3] - true_joint.twist[:3])
        dw = np.linalg.norm(joint.twist[3:] - true_joint.twist[3:])
        print(f"  {joint.name}: v = [{v[0]:10.3f} {v[1]:10.3f} {v[2]:10.3f}]  "
              f"ω = [{w[0]:8.5f} {w[1]:8.5f} {w[2]:8.5f}]  |Δv| {dv:.3f}  |Δω| {dw:.1e}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m poe_calibration.ros.demo``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--verification", type=int, default=10,
                        help="of the 50 planned poses, how many to hold out and measure "
                             "after the identification (default 10)")
    parser.add_argument("--domain-id", type=int,
                        default=int(os.environ.get("POE_DEMO_DOMAIN_ID", DEFAULT_DOMAIN_ID)),
                        help="private ROS_DOMAIN_ID, 0-101 (default: $POE_DEMO_DOMAIN_ID, else "
                             f"{DEFAULT_DOMAIN_ID})")
    parser.add_argument("--output", type=Path, metavar="DIR",
                        help="work folder to keep (created; default: a new "
                             "poe_calibration_demo.* folder in the temporary directory)")
    args = parser.parse_args(argv)
    if args.output:
        args.output.mkdir(parents=True, exist_ok=True)
        work = args.output.resolve()
    else:
        work = Path(tempfile.mkdtemp(prefix="poe_calibration_demo."))
    code = run(args.verification, args.domain_id, work)
    if code:
        for log in sorted(work.glob("*.log")):
            lines = log.read_text(errors="replace").splitlines()[-15:]
            print(f"--- last lines of {log.name}:", *lines, sep="\n", file=sys.stderr)
    print(kept(work))
    return code


def kept(work: Path) -> str:
    """The line naming the work folder and the files in it (only those written)."""
    files = [p for p in (work / "session" / "samples.csv", work / "session" / "RESULT.yaml")
             if p.is_file()] + sorted(work.glob("*.log"))
    listed = ", ".join(str(p.relative_to(work)) for p in files) or "nothing was written"
    return f"kept {work}: {listed}"


if __name__ == "__main__":
    sys.exit(main())
