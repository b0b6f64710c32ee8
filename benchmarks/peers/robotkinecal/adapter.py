"""robotkinecal 0.1.0 (POE, Li et al. 2016 adjoint-error model) adapter.

Run with benchmarks/peers/.venvs/robotkinecal/bin/python. The nominal POE model
is given to it as a roboticstoolbox PoERobot (PoERevolute(ω, point) per joint,
T0 = our tool frame), in metres as in its examples. Full SE(3) observations
(its pose mode), solve() with its defaults (max 100 iterations, step 1.0,
convergence |Δ‖y‖| < 1e-4). Its B matrix uses np.random.rand: seeded with 0
before every run.
"""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import common
import numpy as np
import roboticstoolbox as rtb
from robotkinecal import SerialRobotKineCal, __version__
from spatialmath import SE3

MM = 1e-3  # metres per mm


def to_m(g):
    g = np.array(g, float)
    g[..., :3, 3] *= MM
    return g


def to_mm(g):
    g = np.array(g, float)
    g[..., :3, 3] /= MM
    return g


def build(d):
    twists = d["nominal_twists"].copy()
    links = []
    for w, p in common.axis_lines(twists):
        links.append(rtb.PoERevolute(w, p * MM))
    return rtb.PoERobot(links, SE3(to_m(d["nominal_tool"]), check=False))


def kinecal(robot):
    """SerialRobotKineCal on a PoERobot, with the workaround for roboticstoolbox
    >= 1.4 (whose PoERobot wraps the joints in a base and an end-effector
    PoELink, which robotkinecal 0.1.0 then counts as two extra joints with zero
    screws and an IndexError in forward_kinematics): keep the joint links only."""
    cal = SerialRobotKineCal(robot)
    joints = [link for link in robot.links if link.isjoint]
    cal.joints = joints
    cal.joint_screw_axis = [link.S.A for link in joints]
    cal.N_JOINTS = len(joints)
    return cal


def fk(cal, theta):
    n = cal.N_JOINTS
    return np.array([cal.forward_kinematics(n + 1, q).A for q in theta])


def main() -> None:
    d, repeats = common.arguments()
    if common.skipped_unless_revolute(d, "robotkinecal", "only revolute joints are supported "
                                      "(SerialRobotKineCal raises ValueError on prismatic joints)"):
        return
    robot = build(d)
    nominal = kinecal(robot)
    fk_err = common.check_nominal(to_mm(fk(nominal, d["check_theta"])),
                                  d["check_poses"], "robotkinecal")
    obs = [SE3(g, check=False) for g in to_m(d["poses"])]
    conf = [q for q in d["theta"]]

    def run():
        np.random.seed(0)
        cal = kinecal(build(d))
        cal.set_observations(conf, obs)
        with contextlib.redirect_stdout(io.StringIO()) as out:
            res = cal.solve()
        return cal, res, out.getvalue()

    (cal, res, log), med, times = common.timed(run, repeats)
    g_cal = to_mm(fk(cal, d["verify_theta"]))
    common.emit({"tool": "robotkinecal", "version": __version__, "robot": str(d["robot"]),
                 "seed": int(d["seed"]), "n": int(d["n"]), "nominal_fk_err": fk_err,
                 "iterations": res.nb_iterations_executed, "converged": bool(res.has_converged),
                 "diverging": bool(res.is_diverging), "warnings": log.count("WARNING"),
                 "identify_s": med, "identify_all_s": times,
                 **common.accuracy(d["verify_poses"], g_cal)})


if __name__ == "__main__":
    main()
