"""``~/run_plan`` takes one goal at a time, and a goal that fails any way, even before its
plan thread could start, frees the server for the next (real node, real Fast DDS).

The failure is a real one: the running node's address space is limited (``prlimit``
``RLIMIT_AS``) to just above what it uses, so the new plan thread gets no stack ("can't
start new thread"). That goal is aborted with the reason, and once the limit is lifted
the next goal is accepted (the server holds the goal being run, under a lock, as
ros2/examples' single-goal server does; nothing else marks it busy).
"""

from __future__ import annotations

import resource
from pathlib import Path
from typing import Any

import pytest
from ros_domain import domain_id
from ros_rig import GUARD, node_rig

pytest.importorskip("control_msgs.action", reason="control_msgs is not installed: "
                    "~/run_plan is not served (make setup installs it from "
                    "../shared/ros2-tools)")

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
HEADROOM = 4 << 20  # bytes of address space beyond what the node maps: room for the
# goal's own allocations, none for a thread stack (8 MiB)


def _mapped(pid: int) -> int:
    """The process's address space (bytes), from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmSize for {pid}")


def _goal(rig: Any, poses_file: str) -> tuple[bool, Any]:
    """(accepted, the result once ended) of a goal naming ``poses_file``."""
    from poe_calibration_msgs.action import RunPlan

    handle = rig.send_goal(rig.action, RunPlan.Goal(poses_file=poses_file, identify=False))
    if not handle.accepted:
        return False, None
    return True, rig.goal_end(handle).result


def test_a_goal_that_fails_before_its_thread_starts_frees_the_server(tmp_path: Path) -> None:
    from poe_calibration_msgs.action import RunPlan

    # no next-pose planner (built lazily on a status tick: under the limit it would find
    # no memory); limited once the node has settled
    params = [f"model:={CONFIG / 'nominal.yaml'}", "next_pose_candidates:=0",
              "status_period:=0.2"]
    with node_rig(tmp_path, DOMAIN_ID, params, "test_run_plan_goals_client") as rig:
        rig.action = rig.action_client(RunPlan, "/poe_calibration/run_plan")
        assert rig.spin_until(lambda: len(rig.statuses) >= 3, GUARD)
        pid = rig.process.pid
        resource.prlimit(pid, resource.RLIMIT_AS,
                         (_mapped(pid) + HEADROOM, resource.RLIM_INFINITY))
        try:
            accepted, result = _goal(rig, "/nowhere.csv")
        finally:
            resource.prlimit(pid, resource.RLIMIT_AS,
                             (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
        assert accepted and not result.success
        assert "can't start new thread" in result.message, result.message
        accepted, result = _goal(rig, "/nowhere.csv")  # the next goal is taken
        assert accepted, rig.process.output()[-2000:]
        assert "refused" in result.message
        assert rig.process.alive()
        assert "Traceback" not in rig.process.output()
