"""Running one node as a process: start, spin, and end cleanly on Ctrl-C or SIGTERM.

Shared by ``calibration_node`` and ``sim_robot``. rclpy's signal handlers (installed by
``rclpy.init``) end the spin on the first SIGINT or SIGTERM. ``ros2 launch`` then sends
the node a second SIGINT of its own while it is tearing down, so further signals are
ignored from the first one on: teardown runs to its end, the exit code is 0 and no
traceback is printed. Python's KeyboardInterrupt can come at any line of the main
thread, also inside a message's conversion in C++, where pybind11 raises it again as a
``TypeError`` caused by it (:func:`_interrupted`). A bad parameter or file ends the
process with code 2 and one line naming it.

The executor is rclpy's, one of :data:`EXECUTORS`; the nodes run on
:data:`DEFAULT_EXECUTOR`, single-threaded (the calibration node serves its streams and
``~/identify`` from threads of its own, :mod:`.pump`). ``benchmarks/NODE.md`` measures
the others at the calibration node's stream rates.
"""

from __future__ import annotations

import signal
import sys
import textwrap
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node

from poe_calibration.errors import ConfigError

EXIT_OK = 0
EXIT_BAD_CONFIG = 2


def _events(context: Context | None = None) -> Executor:
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def _multi(context: Context | None = None) -> Executor:
    return MultiThreadedExecutor(num_threads=2, context=context)


EXECUTORS: dict[str, Callable[..., Executor]] = {
    "single": SingleThreadedExecutor,
    "multi": _multi,  # two threads: the streams beside a running ~/identify
    # rclpy.experimental.EventsExecutor: on the Jazzy wheels measured (rclpy 7.1.5) its
    # spin() never returned, not even for a timer and a subscription (benchmarks/NODE.md)
    "events": _events,
}
DEFAULT_EXECUTOR = "single"


def run(make_node: Callable[[], Node], name: str, args: list[str] | None = None,
        executor: str = DEFAULT_EXECUTOR) -> int:
    """Run the node ``make_node()`` builds on the executor ``executor`` (a key of
    :data:`EXECUTORS`) until shutdown.

    A node with threads of its own has ``start()`` (called once it is on the executor)
    and ``stop()`` (called before it is destroyed, also after a failed start).

    Returns the exit code: 0 after Ctrl-C, SIGTERM or an external shutdown, 2 when the
    node refused its configuration (:class:`ConfigError`, logged as one fatal line).
    """
    node: Node | None = None
    code = EXIT_OK
    try:
        rclpy.init(args=args)
        spinner = EXECUTORS[executor]()
        try:
            node = make_node()
            spinner.add_node(node)
            _start(node)
            spinner.spin()
        finally:
            ignore_further_signals()
            spinner.shutdown(timeout_sec=0.5)
            _stop(node)
            if node is not None:
                node.destroy_node()
    except ConfigError as exc:
        rclpy.logging.get_logger(name).fatal(f"bad configuration: {exc}")
        code = EXIT_BAD_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not _interrupted(exc):
            raise
    finally:
        ignore_further_signals()
        rclpy.try_shutdown()
    return code


def wants_help(args: Sequence[str] | None) -> bool:
    """Whether the command line (``sys.argv[1:]`` when None) asks for ``-h``/``--help``
    before any ``--ros-args`` (which rclpy parses and would refuse the node for)."""
    argv = list(sys.argv[1:] if args is None else args)
    head = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    return "-h" in head or "--help" in head


def help_text(program: str, summary: str,
              parameters: Iterable[tuple[str, Any, str]]) -> str:
    """``--help`` of a node: how to pass parameters, then each one with its default."""
    lines = [f"usage: {program} [--ros-args -p NAME:=VALUE ...]", "", summary, "",
             "parameters (-p NAME:=VALUE; default in brackets):"]
    for name, default, text in parameters:
        shown = repr(default) if isinstance(default, str) else str(default).lower() \
            if isinstance(default, bool) else f"{default:g}" if isinstance(default, float) \
            else str(default)
        lines.append(f"  {name} [{shown}]")
        lines.extend(textwrap.wrap(text, 84, initial_indent="      ",
                                   subsequent_indent="      "))
    return "\n".join(lines)


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is Ctrl-C's KeyboardInterrupt raised again as another exception
    (by pybind11 when it came inside a conversion): one in its chain of causes."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def ignore_further_signals() -> None:
    """From now on SIGINT and SIGTERM do nothing (the process is ending anyway; SIGKILL
    still ends a teardown that hangs)."""
    rclpy.signals.uninstall_signal_handlers()  # else rclpy restores Python's at shutdown
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _start(node: Node) -> None:
    start = getattr(node, "start", None)
    if start is not None:
        start()


def _stop(node: Node | None) -> None:
    stop = getattr(node, "stop", None)
    if stop is not None:
        stop()
