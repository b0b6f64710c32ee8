"""`poe-calibrate plan MODEL.yaml --count N`: choose calibration poses (D-optimal / O1).

Draws candidate joint vectors within the model's joint limits, picks ``--count`` of
them by the observability criterion (``core.planning.poses``) and writes them as a CSV with
the model's joint names as header (rad for revolute joints, the model's length unit for
prismatic ones; ``io.poses_csv``). ``sim_robot`` follows such a file (``-p
poses:=POSES.csv``); on a robot, drive it to the rows in order and let the calibration
node capture a sample at each dwell. It prints the criterion of the plan next to that
of as many random candidates.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from poe_calibration.cli.main import COMMANDS
from poe_calibration.core.errors import ConfigError
from poe_calibration.core.planning.poses import (
    CRITERIA,
    candidates_within_limits,
    criterion_value,
    plan_poses,
    pose_jacobians,
    with_candidate_compliance,
)
from poe_calibration.io.atomic import atomic_file
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import write_poses_csv


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help=COMMANDS["plan"],
                       description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("model", help="nominal MODEL.yaml")
    p.add_argument("--count", type=int, required=True, metavar="N", help="poses to choose")
    p.add_argument("--candidates", type=int, default=2000, metavar="C",
                   help="random candidates within the joint limits (default 2000)")
    p.add_argument("--criterion", choices=CRITERIA, default="D",
                   help="D: log det(JᵀJ) (default); O1: geometric mean of the singular values "
                        "over sqrt(m) (the same choice for a fixed count)")
    p.add_argument("--method", choices=("free", "constrained"), default="free",
                   help="error basis the poses should determine (default free)")
    p.add_argument("--compliance", choices=("on", "off"), default="on",
                   help="on (default): the poses should also determine the joint-compliance "
                        "coefficients that calibrate fits when the data favour them; off: "
                        "the geometry only")
    p.add_argument("--seed", type=int, default=0, help="candidate sampling seed (default 0)")
    p.add_argument("--output", metavar="POSES.csv",
                   help="where to write the joint values (default: stdout, report on stderr)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.candidates < 1:
        raise ConfigError(f"--candidates must be at least 1, got {args.candidates}")
    if not 1 <= args.count <= args.candidates:
        raise ConfigError(f"--count must be from 1 to --candidates ({args.candidates}), "
                          f"got {args.count}")
    model = load_model(args.model)
    rng = np.random.default_rng(args.seed)
    cand = candidates_within_limits(model, args.candidates, rng)
    if args.compliance == "on":
        model = with_candidate_compliance(model, cand)
    plan = plan_poses(model, cand, args.count, args.criterion, args.method, seed=args.seed)
    rnd = rng.choice(len(cand), min(args.count, len(cand)), replace=False)
    jac_rnd = pose_jacobians(model, cand[rnd], args.method)
    r_logdet, r_o1 = criterion_value(jac_rnd, "D"), criterion_value(jac_rnd, "O1")
    if args.output:
        with atomic_file(args.output) as fh:
            write_poses_csv(fh, model.joint_names, plan.theta)
        report = sys.stdout
    else:
        write_poses_csv(sys.stdout, model.joint_names, plan.theta)
        report = sys.stderr
    p = jac_rnd.shape[2]
    terms = 0 if model.compliance is None else model.compliance.size
    print(f"{plan.method} basis, {p} parameters ({terms} of them compliance coefficients): "
          f"{args.count} of {len(cand)} candidates by "
          f"{args.criterion} ({plan.exchanges} exchanges)", file=report)
    print(f"  planned: log det(JᵀJ) {plan.log_det:.4g}, O1 {plan.o1:.4g}", file=report)
    print(f"  random:  log det(JᵀJ) {r_logdet:.4g}, O1 {r_o1:.4g}", file=report)
    if np.isfinite(r_logdet):
        ratio = np.exp((plan.log_det - r_logdet) / (2 * p))
        print(f"  planned/random: parameter std smaller by {ratio:.3g}x on average "
              "(geometric mean over the confidence axes)", file=report)
    if args.output:
        print(f"  wrote {args.output}", file=report)
    return 0
