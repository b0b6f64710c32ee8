"""Console script ``calibration_node``: the calibration node as a process.

The node is :class:`poe_calibration.ros.node.CalibrationNode`; :func:`.runner.run` spins
it and ends it cleanly. Before anything else this checks that the interface package
``poe_calibration_msgs`` can be imported, and says how to build it when it cannot: it
is nested in this repository, where ``colcon build`` does not look by itself.
"""

from __future__ import annotations

import sys

EXIT_NO_INTERFACES = 2
BUILD_HINT = (
    "build it together with poe_calibration: in a colcon workspace with this repository as "
    "src/poe_calibration, `colcon build --base-paths src/poe_calibration "
    "src/poe_calibration/msg_defs/poe_calibration_msgs` and `source install/setup.bash`; "
    "in the repository's own venv, `make setup`")


def main(args: list[str] | None = None) -> int:
    """Run the node; exit code 2 on a bad parameter, a bad file or missing interfaces;
    ``-h``/``--help`` prints the parameters and exits 0."""
    from poe_calibration.ros.runner import help_text, wants_help

    if wants_help(args):
        from poe_calibration.ros.parameters import PARAMETERS

        print(help_text("calibration_node", "The calibration node: captures a sample at "
                        "every still dwell of joint states and tracker, identifies on "
                        "~/identify, publishes ~/calibrated_model.",
                        [(n, s.default, s.description) for n, s in PARAMETERS.items()]))
        return 0
    try:
        try:
            import poe_calibration_msgs.msg
            import poe_calibration_msgs.srv  # noqa: F401
        except ImportError as exc:
            print(f"[FATAL] [poe_calibration]: the message package poe_calibration_msgs "
                  f"cannot be imported ({exc}); {BUILD_HINT}", file=sys.stderr)
            return EXIT_NO_INTERFACES
        from poe_calibration.ros.node import NODE_NAME, CalibrationNode
        from poe_calibration.ros.runner import run
    except KeyboardInterrupt:  # Ctrl-C while starting: nothing to clean up yet
        return 0
    return run(CalibrationNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
