"""The one place that reaches into rclpy internals: the streams taken by the node's own
thread, not the executor.

Why: rclpy's supported executors were measured at the node's load (1 kHz JointState +
250 Hz PoseStamped, ``benchmarks/NODE.md``) and none comes within 1.5x of this pump's
CPU: the single- and multi-threaded executors take about 1.9x and drop most joint
states, and Jazzy's ``rclpy.experimental.EventsExecutor`` never returned from
``spin()`` there. So this module, and only this one, takes messages through the
subscriptions' handles (``handle.take_message``) and uses a callback group the executor
never runs. ``test_rclpy_public`` names it as the
single allowed place.

The internals are used only on the rclpy versions they were checked on
(:data:`TESTED_RCLPY`, Jazzy); on any other (or an unknown) version :data:`POLLING` is
False, and the same entities are ordinary callbacks in callback groups of their own,
run by the executor (supported everywhere, at the executor's cost).

- :class:`StreamPump` drains the two stream subscriptions in batches every few ms. rclpy's
  executor costs a fraction of a millisecond of Python per message; at 1 kHz JointState
  plus 250 Hz PoseStamped that alone would take a large share of a core
  (``benchmarks/NODE.md`` has the numbers), while batch draining stays cheap. A capture
  drains the queues first, so it always holds the newest data. The subscriptions are
  drained in turn, :data:`CHUNK` messages at a time and at most :data:`MAX_BATCH` each a
  pass, so a flood on one topic never starves the other.

``~/identify`` needs no internals: its callback is a coroutine the executor runs,
awaiting the identify worker (:mod:`.actions`), on every rclpy.

The subscriptions are of :func:`group` (a :class:`PolledGroup` when polling), so every
entity still belongs to the one node and shows in ``ros2 node info``.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclpy.callback_groups import CallbackGroup, MutuallyExclusiveCallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

if TYPE_CHECKING:
    from poe_calibration.io.bag_writer import BagRecorder

WARN_THROTTLE_S = 2.0
CHUNK = 10  # messages taken from one subscription before the other's turn
MAX_BATCH = 200  # messages a subscription a pass (twice the queue depth): a pass ends
TESTED_RCLPY = (7,)  # major versions the internals were checked on: 7 = Jazzy


def rclpy_version() -> str:
    """rclpy's version: its package.xml in the ament index, else its wheel's metadata;
    empty when neither says."""
    try:
        from ament_index_python.packages import get_package_share_directory

        text = (Path(get_package_share_directory("rclpy")) / "package.xml").read_text()
        found = re.search(r"<version>\s*([^<\s]+)\s*</version>", text)
        if found:
            return found.group(1)
    except (LookupError, OSError, ValueError):
        pass
    from importlib import metadata

    for dist in ("ros-jazzy-rclpy", "ros-rclpy", "rclpy"):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return ""


def _polling(version: str) -> bool:
    major = version.split(".", 1)[0]
    return major.isdigit() and int(major) in TESTED_RCLPY


POLLING = _polling(rclpy_version())
"""Whether the streams are taken by the pump thread (this rclpy was checked) or run by
the executor."""


def group() -> CallbackGroup:
    """The callback group of the stream subscriptions: one the executor never runs when
    :data:`POLLING`, else an ordinary one of its own."""
    return PolledGroup() if POLLING else MutuallyExclusiveCallbackGroup()


class PolledGroup(CallbackGroup):
    """A callback group the executor never runs: our own threads take its entities."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class StreamPump:
    """Drains subscriptions in batches from a plain thread every ``period`` s."""

    def __init__(self, period: float, logger: Any) -> None:
        self.period = period
        self.logger = logger
        self._subs: list[tuple[Subscription, Callable[[Any], None]]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="streams", daemon=True)

    def add(self, sub: Subscription, handler: Callable[[Any], None]) -> None:
        """Hand every message of ``sub`` to ``handler`` (call before :meth:`start`)."""
        self._subs.append((sub, handler))

    def drain(self) -> int:
        """Take and handle the queued messages now, the subscriptions in turn
        (:data:`CHUNK` at a time, at most :data:`MAX_BATCH` each); returns how many (0
        when the executor delivers them: not :data:`POLLING`)."""
        count = 0
        if not POLLING:
            return count
        with self._lock:
            left = {index: MAX_BATCH for index in range(len(self._subs))}
            while left:
                for index in list(left):
                    sub, handler = self._subs[index]
                    took = self._take(sub, handler, min(CHUNK, left[index]))
                    count += took
                    left[index] -= took
                    if took < CHUNK or not left[index]:
                        del left[index]  # empty (or its share taken): the others' turn
        return count

    @staticmethod
    def _take(sub: Subscription, handler: Callable[[Any], None], most: int) -> int:
        """Up to ``most`` messages of ``sub`` to ``handler``; how many."""
        with sub.handle:
            for k in range(most):
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    return k
                handler(taken[0])
        return most

    def start(self) -> None:
        if POLLING:
            self._thread.start()

    def stop(self) -> None:
        """Stop and join the pump thread. No timeout: the node closes the sample log and
        the bag recorder next, which the thread must not be writing to (a drain is
        bounded: at most MAX_BATCH non-blocking takes a subscription)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        wait = self.period
        while not self._stop.wait(wait):
            try:
                # a full pass (a flood): go on at once, else wait for the next batch
                wait = 0.0 if self.drain() >= MAX_BATCH else self.period
            except InvalidHandle:  # shutting down
                return
            except Exception as exc:  # a bug in a handler must not stop the streams
                wait = self.period
                self.logger.error(f"stream handler failed: {exc!r}",
                                  throttle_duration_sec=WARN_THROTTLE_S)


def recording(recorder: BagRecorder, topic: str, msg_type: Any, now_ns: Callable[[], int],
              handler: Callable[[Any, int], None]) -> Callable[[bytes], None]:
    """A raw-subscription handler: record the CDR bytes as received at ``now_ns()`` (the
    node's clock), then hand the deserialised message and that log time (ns) to
    ``handler`` (the bytes are never re-serialised), so a replay of the bag sees the same
    times."""
    def handle(raw: bytes) -> None:
        received_ns = recorder.record(topic, raw, now_ns())
        handler(deserialize_message(raw, msg_type), received_ns)
    return handle
