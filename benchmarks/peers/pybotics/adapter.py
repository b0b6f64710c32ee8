"""pybotics 3.1.2 (modified DH, Craig) adapter.

Run with benchmarks/peers/.venvs/pybotics/bin/python. The nominal POE model is
converted to MDH by common.poe_to_mdh (world frame = joint-1 frame, one MDH row
per joint, tool = last frame⁻¹ · our tool), in mm. pybotics calibrates from
positions only (optimization.optimize_accuracy: one residual per pose, the
distance |p_meas − p_model|), with scipy.optimize.least_squares(method="lm") as
in its tests/examples; the orientation half of our poses is not used. Masks:
every MDH parameter, the world frame's 6, the tool's 3 position parameters
(the tool orientation is not observable from positions).
"""

from __future__ import annotations

import sys
from importlib.metadata import version
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import common
import numpy as np
import scipy.optimize
from pybotics.kinematic_chain import MDHKinematicChain
from pybotics.optimization import OptimizationHandler, optimize_accuracy
from pybotics.robot import Robot
from pybotics.tool import Tool


def build(d):
    world, rows, tool, _ = common.poe_to_mdh(d["nominal_twists"], d["nominal_tool"])
    n = len(rows)
    robot = Robot(MDHKinematicChain(rows.copy()), tool=Tool(tool.copy()), world_frame=world.copy())
    robot.joint_limits = np.array([np.full(n, -1e6), np.full(n, 1e6)])
    return robot


def fk(robot, theta):
    return np.array([robot.fk(q) for q in theta])


def main() -> None:
    d, repeats = common.arguments()
    if common.skipped_unless_revolute(d, "pybotics", "not run: the SCARA's reduction ratios "
                                      "and ball-screw coupling have no MDH/pybotics parameter"):
        return
    robot = build(d)
    fk_err = common.check_nominal(fk(robot, d["check_theta"]), d["check_poses"], "pybotics")
    qs, positions = d["theta"], d["poses"][:, :3, 3]

    def run():
        handler = OptimizationHandler(robot=build(d), kinematic_chain_mask=True,
                                      tool_mask=[True, True, True, False, False, False],
                                      world_mask=True)
        x0 = handler.generate_optimization_vector()
        res = scipy.optimize.least_squares(fun=optimize_accuracy, x0=x0,
                                           args=(handler, qs, positions), method="lm")
        handler.apply_optimization_vector(res.x)
        return handler, res

    (handler, res), med, times = common.timed(run, repeats)
    g_cal = fk(handler.robot, d["verify_theta"])
    common.emit({"tool": "pybotics", "version": version("pybotics"), "robot": str(d["robot"]),
                 "seed": int(d["seed"]), "n": int(d["n"]), "nominal_fk_err": fk_err,
                 "iterations": int(res.nfev), "iterations_kind": "residual evaluations (nfev)",
                 "converged": bool(res.success), "status": res.message,
                 "identify_s": med, "identify_all_s": times,
                 **common.accuracy(d["verify_poses"], g_cal)})


if __name__ == "__main__":
    main()
