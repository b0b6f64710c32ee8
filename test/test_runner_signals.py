"""A node run by ``poe_calibration.ros.runner.run`` ends on Ctrl-C by the context's
shutdown, never by a KeyboardInterrupt in the middle of a callback: the callback that
is running when SIGINT comes (a message taken, a sample written) runs to its end, and
the process exits 0 without a traceback.
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

from ros_domain import domain_id
from ros_rig import GUARD, NodeProcess, ros_environment, shm_clean

DOMAIN_ID = domain_id()

# a timer callback that is signalled in its middle: SIGINT to its own process, then
# more Python work (where a KeyboardInterrupt would come), then a file written
NODE = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from rclpy.node import Node
    from poe_calibration.ros.runner import run

    class Signalled(Node):
        def __init__(self):
            super().__init__("signalled")
            self.timer = self.create_timer(0.2, self.tick)

        def tick(self):
            self.timer.cancel()
            os.kill(os.getpid(), signal.SIGINT)
            total = sum(k * k for k in range(2_000_000))
            Path(sys.argv[1]).write_text(f"{total}\\n")

    sys.exit(run(Signalled, "signalled", sys.argv[2:]))
""")


def test_ctrl_c_lets_the_running_callback_finish(tmp_path: Path) -> None:
    done = tmp_path / "callback_done.txt"
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    node = NodeProcess([sys.executable, "-c", NODE, str(done)], env, tmp_path / "node.log",
                       cwd=tmp_path)
    try:
        code = node.wait(GUARD)
    finally:
        node.stop()
        shm_clean()
    out = node.output()
    assert code == 0, out
    assert "Traceback" not in out, out
    assert done.exists(), "the signal cut the running callback off:\n" + out
    assert done.read_text() == f"{sum(k * k for k in range(2_000_000))}\n", out
