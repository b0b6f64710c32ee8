"""Action goals that a plain thread completes, on a single-threaded executor.

An action server's execute callback runs on the node's executor; the nodes here spin a
single-threaded one, so a callback that blocked for a whole goal would stall every
other callback of the node (the status timer, the services, cancel requests). Instead
the execute callback is a coroutine that awaits a :func:`thread_future`: the work runs
on the node's own thread, which completes the future when it is done. Completing it
schedules a done callback on the executor, which wakes it, so the coroutine resumes at
once and the executor never polls while it waits.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.task import Future


def thread_future(node: Node) -> Future:
    """A future that another thread may complete with ``set_result``; awaiting it in a
    coroutine callback of ``node`` resumes as soon as it is done."""
    future = Future(executor=node.executor)
    future.add_done_callback(_wake)
    return future


def on_executor(node: Node, call: Callable[..., Any], *args: Any) -> Future:
    """Run ``call(*args)`` on ``node``'s executor thread; its future holds the return.

    rclpy's ActionClient is not thread-safe: a goal (or cancel, or result) request sent
    from another thread can be answered before it is registered, and the answer is then
    dropped. Sending it from the executor's own thread leaves no such window."""
    executor = node.executor
    if executor is None:
        raise RuntimeError(f"node {node.get_name()} is on no executor")
    return executor.create_task(call, *args)


def _wake(_future: Any) -> None:
    """The done callback: scheduling it on the executor is what wakes the executor."""
