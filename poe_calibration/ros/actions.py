"""Long work off a single-threaded executor: action goals and service requests that a
plain thread completes.

An action server's execute callback, or a service callback, runs on the node's
executor; the nodes here spin a single-threaded one, so a callback that blocked for a
whole goal or a whole identification would stall every other callback of the node (the
status timer, the services, cancel requests, the streams where the pump is off).
Instead the callback is a coroutine that awaits a :func:`thread_future`: the work runs
on a thread of the node's own (a :class:`Worker`, or the plan thread), which completes
the future when it is done (:func:`complete`). Completing it schedules a done callback
on the executor, which wakes it, so the coroutine resumes at once and the executor
never polls while it waits. This uses only rclpy's public API, on every version.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any, TypeVar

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
    if executor is None or executor_gone(node):
        raise ExecutorGone(f"node {node.get_name()} is on no running executor")
    try:
        return executor.create_task(call, *args)
    except AttributeError as exc:  # shut down under us (Ctrl-C): its guard is destroyed
        raise ExecutorGone(f"node {node.get_name()}'s executor is shut down") from exc


def executor_gone(node: Node) -> bool:
    """Whether ``node``'s executor is shut down (or there is none): nothing it was
    handed runs any more. ``Executor.shutdown`` forgets its nodes before it destroys
    its guard, so a thread that just failed on the destroyed guard sees this True."""
    executor = node.executor
    return executor is None or node not in executor.get_nodes()


class ExecutorGone(RuntimeError):
    """The node's executor is shut down (or was never there): nothing runs on it."""


def _wake(_future: Any) -> None:
    """The done callback: scheduling it on the executor is what wakes the executor."""


T = TypeVar("T")


def complete(future: Future, work: Callable[[], T],
             failed: Callable[[Exception], T]) -> None:
    """Complete ``future`` with ``work()`` (``failed(exc)`` when it raised: a bug must
    not leave a request unanswered); nothing when the executor is gone (shutting
    down)."""
    try:
        value = work()
    except Exception as exc:
        value = failed(exc)
    try:
        future.set_result(value)
    except Exception:  # the executor is shut down (its guard destroyed): nobody waits
        pass


class Worker:
    """One thread that runs the jobs handed to :meth:`submit`, one at a time, in order
    (``~/identify`` requests and ``auto_identify``)."""

    def __init__(self, name: str, logger: Any) -> None:
        self.logger = logger
        self._jobs: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        """Run ``job`` on the worker thread after what is queued already."""
        self._jobs.put(job)

    def stop(self) -> None:
        """End the thread after the job it runs (waited for: a fit is never left running
        behind a node that is gone); the jobs still queued are dropped."""
        while True:
            try:
                self._jobs.get_nowait()
            except queue.Empty:
                break
        self._jobs.put(None)
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                job()
            except Exception as exc:  # a bug in a job must not end the worker
                self.logger.error(f"{self._thread.name} worker failed: {exc!r}")
