"""Work handed to the executor from the node's own threads, and what those threads see
when Ctrl-C shut the executor down under them (a real rclpy context and executor, in
this process, on loopback Fast DDS).

``ros2 launch`` sends SIGINT: the spin ends and the executor is shut down before the
node's ``stop()`` is called, so a plan thread in the middle of a run meets a destroyed
executor. It must read that as the node shutting down (the run ends canceled, every
sample kept), not as a bug logged at ERROR.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_domain import domain_id
from ros_rig import GUARD, own_context

from poe_calibration.ros.actions import ExecutorGone, executor_gone, on_executor

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"


@pytest.fixture()
def context() -> Iterator[Any]:
    with own_context(DOMAIN_ID) as context:
        yield context


def _spinning(node: Any, context: Any) -> tuple[SingleThreadedExecutor, threading.Thread]:
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, name="spin", daemon=True)
    thread.start()
    return executor, thread


def test_a_call_runs_on_the_executor_thread_until_it_is_shut_down(context: Any) -> None:
    node = rclpy.create_node("actions_probe", context=context)
    executor, spin = _spinning(node, context)
    try:
        assert not executor_gone(node)
        task = on_executor(node, lambda: threading.current_thread().name)
        done = threading.Event()
        task.add_done_callback(lambda _f: done.set())
        assert done.wait(GUARD), "the executor never ran the call"
        assert task.result() == "spin"
    finally:
        executor.shutdown(timeout_sec=GUARD)
        spin.join(GUARD)
    assert executor_gone(node)
    with pytest.raises(ExecutorGone, match="actions_probe"):
        on_executor(node, lambda: None)
    node.destroy_node()


def test_a_node_on_no_executor_is_said_to_have_none(context: Any) -> None:
    node = rclpy.create_node("actions_alone", context=context)
    try:
        assert executor_gone(node)
        with pytest.raises(ExecutorGone, match="on no running executor"):
            on_executor(node, lambda: None)
    finally:
        node.destroy_node()


def test_the_plan_thread_reads_a_shut_down_executor_as_shutting_down(
        tmp_path: Path, context: Any) -> None:
    pytest.importorskip("control_msgs.action",
                        reason="control_msgs is not installed: no ~/run_plan")
    from poe_calibration.ros.node import CalibrationNode

    node = CalibrationNode(context=context, parameter_overrides=[
        Parameter("model", value=str(CONFIG / "nominal.yaml")),
        Parameter("sample_log", value=str(tmp_path / "samples.csv")),
        Parameter("next_pose_candidates", value=0)])
    runner = node.plan_runner
    assert runner is not None
    executor, spin = _spinning(node, context)
    try:
        node.start()
        assert not runner._shutting_down()  # spinning: an exception now is a bug
        executor.shutdown(timeout_sec=GUARD)  # what the end of a Ctrl-C'd spin does
        spin.join(GUARD)
        assert context.ok()  # stop() not called yet, rclpy not shut down yet
        assert runner._shutting_down()
    finally:
        node.stop()
        node.destroy_node()


def test_fast_dds_log_lines_are_taken_out_of_a_commands_output() -> None:
    from ros_rig import without_middleware_log

    # as Fast DDS 2.14 colours it, once a shared-memory port could not be locked
    line = ("\x1b[37;1m2026-12-25 10:01:19.133 \x1b[31;1m[\x1b[37;1mRTPS_TRANSPORT_SHM"
            "\x1b[31;1m Error] \x1b[37mFailed init_port fastrtps_port7000: open_and_lock_file "
            "failed\x1b[34;1m -> Function \x1b[36mopen_port_internal\x1b[m\n")
    out, logged = without_middleware_log(line + "Set parameter successful\n" + line)
    assert out == "Set parameter successful\n"
    assert logged == 2 * line
    plain = "name: free\nstamp: 2026-12-25 10:01:19.133 [x Error] inside a value\n"
    assert without_middleware_log(plain) == (plain, "")
