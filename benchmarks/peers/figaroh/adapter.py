"""FIGAROH 1.0.2 (pinocchio 4.1.0) adapter.

Run with benchmarks/peers/.venvs/figaroh/bin/python. FIGAROH works on a URDF:
the nominal POE model is written as one (metres) with the joint frames of
common.mdh_frames (joint_i origin = frame_{i-1}⁻¹ frame_i, axis z; a fixed
"tool" link = frame_n⁻¹ · our tool). Calibration as in its UR10 example: a
BaseCalibration subclass whose cost_function is the SE(3) log-map residual
with apply_measurement_weighting, calibration_level full_params, base frame
"universe" unknown (estimated), tool frame estimated, all 6 DOF measured,
data through its CSV loader; solve(method="lm"). Weights 1/σ (σ = 2e-5 m,
2e-4 rad), the same whitening as ours; outlier threshold left at its default.
"""

from __future__ import annotations

import contextlib
import io
import logging
import sys
import tempfile
import time
import warnings
from importlib.metadata import version
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import common
import numpy as np
import pinocchio as pin
from figaroh.calibration.base_calibration import BaseCalibration
from figaroh.calibration.calibration_tools import calc_updated_fkm
from figaroh.tools.robot import load_robot

MM = 1e-3


def rpy(r):
    return pin.rpy.matrixToRpy(np.asarray(r))


def origin(g):
    xyz = " ".join(repr(float(v)) for v in g[:3, 3] * MM)
    return f'<origin xyz="{xyz}" rpy="{" ".join(repr(float(v)) for v in rpy(g[:3, :3]))}"/>'


def write_urdf(d, path: Path) -> None:
    frames = common.mdh_frames(d["nominal_twists"], d["nominal_tool"])
    lo, hi = d["limits"]
    parts = ['<?xml version="1.0"?>', '<robot name="paper">', '<link name="base_link"/>']
    parent, prev = "base_link", np.eye(4)
    for i, f in enumerate(frames):
        name = str(d["joint_names"][i])
        parts += [f'<link name="link_{i + 1}"/>',
                  f'<joint name="{name}" type="revolute">{origin(common.inv(prev) @ f)}'
                  f'<parent link="{parent}"/><child link="link_{i + 1}"/><axis xyz="0 0 1"/>'
                  f'<limit lower="{lo[i] - 1}" upper="{hi[i] + 1}" effort="1" velocity="1"/>'
                  "</joint>"]
        parent, prev = f"link_{i + 1}", f
    parts += ['<link name="tool"/>',
              '<joint name="tool_joint" type="fixed">'
              f'{origin(common.inv(prev) @ d["nominal_tool"])}'
              f'<parent link="{parent}"/><child link="tool"/></joint>', "</robot>"]
    path.write_text("\n".join(parts))


CONFIG = """\
robot:
  name: paper_6dof
  properties:
    joints:
      active_joints: [{joints}]
tasks:
  calibration:
    enabled: true
    parameters:
      calibration_level: full_params
      include_non_geometric: false
    kinematics:
      base_frame: universe
      tool_frame: tool
    measurements:
      markers:
        - name: tool_marker
          reference_joint: {last}
          measurable_dof: [true, true, true, true, true, true]
      poses:
        base_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        tool_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    data:
      source_file: {csv}
      number_of_samples: {n}
"""


class PaperCalibration(BaseCalibration):
    SIGMA_P, SIGMA_O = 2e-5, 2e-4  # m, rad; set from the data file (sigma_p mm, sigma_o)

    def cost_function(self, var):
        est = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
        raw = self._compute_logmap_residuals(self.PEE_measured, est)
        return self.apply_measurement_weighting(raw, pos_weight=1 / self.SIGMA_P,
                                                orient_weight=1 / self.SIGMA_O)


def write_csv(d, path: Path) -> None:
    g = d["poses"]
    cols = ["x1", "y1", "z1", "phix1", "phiy1", "phiz1", *map(str, d["joint_names"])]
    rows = [np.r_[gi[:3, 3] * MM, rpy(gi[:3, :3]), q] for gi, q in zip(g, d["theta"], strict=True)]
    np.savetxt(path, np.array(rows), delimiter=",", header=",".join(cols), comments="",
               fmt="%.17g")


def fk(model, data, frame_id, theta):
    out = []
    for q in theta:
        pin.framesForwardKinematics(model, data, np.asarray(q, float))
        g = np.array(data.oMf[frame_id].homogeneous)
        g = g.copy()
        g[:3, 3] /= MM
        out.append(g)
    return np.array(out)


def main() -> None:
    d, repeats = common.arguments()
    if common.skipped_unless_revolute(d, "figaroh", "not run: the SCARA's reduction ratios "
                                      "and ball-screw coupling have no URDF/FIGAROH parameter"):
        return
    logging.disable(logging.INFO)
    warnings.simplefilter("ignore")
    work = Path(tempfile.mkdtemp(prefix="figaroh-"))
    urdf, csv, cfg = work / "paper.urdf", work / "calibration.csv", work / "config.yaml"
    write_urdf(d, urdf)
    write_csv(d, csv)
    names = [str(j) for j in d["joint_names"]]
    cfg.write_text(CONFIG.format(joints=", ".join(names), last=names[-1], csv=csv,
                                 n=int(d["n"])))
    PaperCalibration.SIGMA_P = float(d["sigma_p"]) * MM
    PaperCalibration.SIGMA_O = float(d["sigma_o"])
    robot = load_robot(str(urdf), load_by_urdf=True)
    fid = robot.model.getFrameId("tool")
    fk_err = common.check_nominal(fk(robot.model, robot.data, fid, d["check_theta"]),
                                  d["check_poses"], "figaroh")

    def run():
        # construction and CSV loading (BaseCalibration.initialize's first half)
        # are not timed; parameter selection (create_param_list) and solve are
        cal = PaperCalibration(robot, str(cfg))
        # workaround: figaroh 1.0.2's unified-config translation never sets
        # these two keys, and initialize()/create_param_list() then fails with
        # "Parameter list creation failed: 'known_baseframe'"
        cal.calib_config.setdefault("known_baseframe", False)
        cal.calib_config.setdefault("known_tipframe", False)
        cal.load_data_set()
        t = time.perf_counter()
        cal.create_param_list()
        with contextlib.redirect_stdout(io.StringIO()):
            res = cal.solve(method="lm", enable_logging=False)
        return cal, res, time.perf_counter() - t

    def section():
        cal, res, s = run()
        return (cal, res), s

    # same warm-up rule as common.timed: a first section < 5 s is not counted
    (cal, res), med, times = common.timed_inner(section, repeats)
    cfgd = cal.calib_config
    est = calc_updated_fkm(cal.model, cal.data, res.x, d["verify_theta"],
                           {**cfgd, "NbSample": len(d["verify_theta"])})
    nv = len(d["verify_theta"])
    e = np.asarray(est).reshape(6, nv)
    g_cal = np.zeros((nv, 4, 4))
    for k in range(nv):
        g_cal[k, :3, :3] = pin.rpy.rpyToMatrix(e[3:, k])
        g_cal[k, :3, 3] = e[:3, k] / MM
        g_cal[k, 3, 3] = 1
    common.emit({"tool": "figaroh", "version": version("figaroh"), "robot": str(d["robot"]),
                 "seed": int(d["seed"]), "n": int(d["n"]), "nominal_fk_err": fk_err,
                 "iterations": int(res.nfev), "converged": bool(res.success),
                 "parameters": len(res.x),
                 "workaround": "known_baseframe/known_tipframe set by hand",
                 "status": str(res.message),
                 "identify_s": med, "identify_all_s": times,
                 **common.accuracy(d["verify_poses"], g_cal)})


if __name__ == "__main__":
    main()
