"""`poe-calibrate identifiability MODEL.yaml`: ranks, kernel and singular values."""

from __future__ import annotations

import argparse

from poe_calibration.cli.common import write_json
from poe_calibration.cli.main import COMMANDS
from poe_calibration.core.analysis.identifiability import RANK_TOLERANCE


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identifiability", help=COMMANDS["identifiability"],
                       description="Ranks of A_all, A and A_r (eqs. 3, 8, 36), the kernel "
                                   "(eqs. 14-15) and what is not identifiable, at the model.")
    p.add_argument("model", help="MODEL.yaml")
    p.add_argument("--samples", type=int, default=100,
                   help="random samples within the joint limits (default 100)")
    p.add_argument("--strategy", choices=("random", "paper"), default="random",
                   help="random poses (default), or the 2n samples of eq. (16)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the random poses (default 0)")
    p.add_argument("--rank-tolerance", type=float, default=RANK_TOLERANCE, metavar="TOL",
                   help="singular values (unit-norm columns) above TOL times the largest count "
                        f"in the rank (default {RANK_TOLERANCE:g})")
    p.add_argument("--measure", choices=("auto", "poses", "targets"), default="auto",
                   help="what the instrument measures: full tool poses, or the positions of "
                        "the model's targets (the tool frame is then absorbed and each target "
                        "adds 3: 4r + 2t + 3K); auto (default): targets where the model has a "
                        "targets section, as calibrate fits them")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from poe_calibration.core.analysis.identifiability import sample_joints, study
    from poe_calibration.io.model_yaml import load_model

    model = load_model(args.model)
    theta = sample_joints(model, args.samples, args.strategy, args.seed)
    points = args.measure == "targets" or (args.measure == "auto" and bool(model.targets))
    if points and not model.targets:
        from poe_calibration.errors import ConfigError

        raise ConfigError("--measure targets: the model has no targets section",
                          source=str(args.model))
    report = study(model, theta, points=points, tol=args.rank_tolerance)
    if args.json:
        data = report.to_dict()
        data["strategy"] = args.strategy
        write_json(data, None)
    else:
        print(report.text())
    return 0
