"""`poe-calibrate simulate`: the paper's Monte Carlo study (III.E, IV.C)."""

from __future__ import annotations

import argparse

from poe_calibration.cli.common import write_json
from poe_calibration.cli.main import COMMANDS
from poe_calibration.core.fit.spec import METHODS, PAPER_METHODS, WEIGHTINGS
from poe_calibration.errors import ConfigError, ModelError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help=COMMANDS["simulate"],
                       description="Each trial: noisy measurements of the true robot at random "
                                   "poses, identification of the nominal model by each method, "
                                   "the four-point error on noise-free verification poses.")
    p.add_argument("--nominal", required=True, help="nominal MODEL.yaml")
    p.add_argument("--truth", required=True, help="true MODEL.yaml")
    p.add_argument("--trials", type=int, default=100, metavar="N",
                   help="Monte Carlo trials (default 100)")
    p.add_argument("--seed", type=int, default=0,
                   help="trial t draws its poses and noise from the seed (SEED, t) (default 0)")
    p.add_argument("--methods", default=",".join(PAPER_METHODS),
                   help=f"comma-separated, from {','.join(METHODS)} (default: the "
                        f"paper's {','.join(PAPER_METHODS)})")
    p.add_argument("--weighting", choices=WEIGHTINGS, default="whiten",
                   help="whiten each sample by the measurement noise (default) or none")
    p.add_argument("--compliance", choices=("off", "on", "auto"), default="off",
                   help="fit the joint-compliance term under gravity in each trial: off "
                        "(default, the paper's geometric model), on, or auto (kept when the "
                        "data favour it); a truth with a compliance section sags under gravity")
    p.add_argument("--calibration-poses", type=int, default=100, metavar="N",
                   help="noisy calibration poses a trial (default 100)")
    p.add_argument("--verification-poses", type=int, default=500, metavar="N",
                   help="noise-free verification poses a trial (default 500)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--json", metavar="OUT", help="write the per-trial errors and percentiles")
    p.add_argument("--plot", metavar="OUT.png", help="histograms like the paper's Figs. 4, 6")
    p.add_argument("--samples-out", metavar="SAMPLES.csv",
                   help="also write trial 0's calibration samples (the true robot measured "
                        "with the nominal model's noise), for `calibrate`")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from poe_calibration.cli.progress import Progress
    from poe_calibration.core.planning.simulate import Setup, monte_carlo
    from poe_calibration.io.model_yaml import load_model

    methods = tuple(m for m in args.methods.split(",") if m)
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise ConfigError(f"--methods: unknown {bad or 'empty list'}; expected a "
                          f"comma-separated list from {','.join(METHODS)}")
    if args.trials < 1 or args.calibration_poses < 1 or args.verification_poses < 1:
        raise ConfigError("--trials and the pose counts must be positive")
    nominal, truth = load_model(args.nominal), load_model(args.truth)
    if nominal.joint_names != truth.joint_names:
        raise ModelError(f"{args.truth}: joints {truth.joint_names} differ from the "
                         f"nominal's {nominal.joint_names}")
    setup = Setup(nominal, truth, methods, args.weighting, args.calibration_poses,
                  args.verification_poses, compliance=args.compliance)
    if args.samples_out:
        from poe_calibration.core.planning.simulate import trial_samples
        from poe_calibration.io.samples_csv import write_samples_csv

        samples = trial_samples(setup, args.seed, 0)
        write_samples_csv(args.samples_out, samples, nominal.length_unit)
        print(f"wrote {args.samples_out} ({len(samples)} samples of trial 0, "
              f"{nominal.length_unit})")
    bar = Progress("trials")
    study = monte_carlo(setup, args.trials, args.seed, args.workers, progress=bar)
    bar.close()
    summary = study.summary()
    unit = nominal.length_unit
    print(f"{args.trials} trials, {args.calibration_poses} calibration / "
          f"{args.verification_poses} verification poses, weighting {args.weighting}; "
          f"four-point error in {unit} (p5 / p50 / p95 over trials)")
    print(f"  {'':12s} {'max error':>30s}   {'mean error':>30s}")
    for name, s in summary.items():
        mx, mn = s["max_error"], s["mean_error"]
        print(f"  {name:12s} {mx['p5']:9.4g} {mx['p50']:9.4g} {mx['p95']:9.4g}   "
              f"{mn['p5']:9.4g} {mn['p50']:9.4g} {mn['p95']:9.4g}")
    if args.json:
        write_json(summary | {"unit": unit, "trials": args.trials, "seed": args.seed,
                              "weighting": args.weighting}, args.json)
    if args.plot:
        from poe_calibration.io.plots import error_histograms  # matplotlib only when asked

        error_histograms({"nominal": {"nominal": study.max_error["nominal"]},
                          "calibrated": {m: study.max_error[m] for m in methods}},
                         args.plot, unit, f"{nominal.name} vs {truth.name}")
    return 0
