"""Ctrl-C of a node run by ``poe_calibration.ros.runner.run`` ends it with exit code 0
and no traceback also when the KeyboardInterrupt comes inside a message's conversion
in C++: pybind11 raises it again as a ``TypeError`` caused by it, out of the spin.
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

from ros_domain import domain_id
from ros_rig import GUARD, NodeProcess, ros_environment, shm_clean

DOMAIN_ID = domain_id()

# a timer callback that signals its own process and, as pybind11 does for an interrupt
# inside a conversion, raises the KeyboardInterrupt again as the cause of a TypeError
NODE = textwrap.dedent("""
    import os, signal, sys, time
    from rclpy.node import Node
    from poe_calibration.ros.runner import run

    class Signalled(Node):
        def __init__(self):
            super().__init__("signalled")
            self.timer = self.create_timer(0.2, self.tick)

        def tick(self):
            self.timer.cancel()
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(30)
            except KeyboardInterrupt as exc:
                raise TypeError("Unable to convert function return value") from exc

    sys.exit(run(Signalled, "signalled", sys.argv[1:]))
""")


def test_ctrl_c_inside_a_conversion_ends_the_node_cleanly(tmp_path: Path) -> None:
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    node = NodeProcess([sys.executable, "-c", NODE], env, tmp_path / "node.log", cwd=tmp_path)
    try:
        code = node.wait(GUARD)
    finally:
        node.stop()
        shm_clean()
    out = node.output()
    assert code == 0, out
    assert "Traceback" not in out and "TypeError" not in out, out
