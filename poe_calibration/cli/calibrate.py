"""`poe-calibrate calibrate MODEL.yaml SAMPLES.csv`: identify and write RESULT.yaml."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from poe_calibration.cli.common import add_fit_arguments, fit_options
from poe_calibration.cli.main import COMMANDS
from poe_calibration.core.robust import LOSSES

if TYPE_CHECKING:
    from poe_calibration.core.frames import FramesEstimate
    from poe_calibration.core.identify import Options, Result
    from poe_calibration.core.model import Model
    from poe_calibration.core.robust import Outlier
    from poe_calibration.core.samples import Samples


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help=COMMANDS["calibrate"],
                       description="SAMPLES.csv: a header, one column per joint (the model's "
                                   "names), then x,y,z,qx,qy,qz,qw of the measured tool pose, "
                                   "in the model's units.")
    p.add_argument("model", help="nominal MODEL.yaml")
    p.add_argument("samples", help="SAMPLES.csv")
    add_fit_arguments(p)
    p.add_argument("--loss", choices=LOSSES, default="linear",
                   help="robust loss on each sample's whitened residual (default linear)")
    p.add_argument("--reject-outliers", action="store_true",
                   help="drop samples the fit does not explain (chi-square test, Bonferroni) "
                        "and refit; they are listed in the result")
    p.add_argument("--alpha", type=float, default=0.01,
                   help="false-alarm rate of the outlier test over all samples (0.01)")
    p.add_argument("--estimate-frames", action="store_true",
                   help="first estimate the instrument<-base and tool transforms in closed "
                        "form (AX = YB), for a nominal model given in the robot's base frame")
    p.add_argument("--uncertainty", action="store_true",
                   help="also report the parameters' covariance, the predicted accuracy over "
                        "the workspace and, with relations declared, whether the data support "
                        "them (free vs constrained test)")
    p.add_argument("--output", metavar="RESULT.yaml",
                   help="where to write the result (default: SAMPLES.result.yaml)")
    p.set_defaults(run=run)


def summary(result: Result) -> str:
    """A few lines a person reads after a calibration."""
    u = result.model.length_unit
    b, a = result.before, result.after
    return "\n".join([
        f"{result.method} / {result.weighting}: {result.samples_used} samples, rank "
        f"{result.rank} of {result.parameters} parameters, {result.iterations} iterations "
        f"({result.reason})",
        f"  position residual RMS {b.rms_position:.6g} -> {a.rms_position:.6g} {u} "
        f"(max {a.max_position:.6g})",
        f"  orientation residual RMS {b.rms_orientation:.6g} -> {a.rms_orientation:.6g} rad",
    ] + ([f"  relations kept to {result.constraint_violation:.2g}"]
         if result.method != "free" else []))


def run(args: argparse.Namespace) -> int:
    from poe_calibration.core.robust import fit_without_outliers, robust_identify
    from poe_calibration.io.model_yaml import load_model
    from poe_calibration.io.result import save_result
    from poe_calibration.io.samples_csv import read_samples_csv

    model = load_model(args.model)
    samples = read_samples_csv(args.samples, model.joint_names, length_unit=model.length_unit,
                               target_names=[t.name for t in model.targets])
    opt = fit_options(args)
    frames = None
    if args.estimate_frames:
        from poe_calibration.core.frames import apply_frames, estimate_frames  # scipy.optimize

        frames = estimate_frames(model, samples, sigma_position=args.sigma_position,
                                 sigma_orientation=args.sigma_orientation)
        model = apply_frames(model, frames)
        print(frames_summary(frames, model.length_unit))
    outliers: list[Outlier] = []
    if args.reject_outliers:
        result, outliers = fit_without_outliers(model, samples, opt, args.loss, args.alpha)
    else:
        result = robust_identify(model, samples, opt, args.loss)
    out = Path(args.output) if args.output else Path(args.samples).with_suffix(".result.yaml")
    extra: dict[str, object] = {
        "loss": args.loss,
        "outliers": [{"row": o.index + 1, "reason": o.reason} for o in outliers]}
    if frames is not None:
        extra["frames"] = {"base": frames.base.tolist(), "tool": frames.tool.tolist(),
                           "note": "nominal model moved to X g(theta) Y before identifying"}
    if args.uncertainty:
        extra["uncertainty"] = uncertainty_report(model, samples, result, opt)
    save_result(out, result, source=str(args.samples), extra=extra)
    print(summary(result))
    for o in outliers:
        print(f"  dropped sample {o.index + 1}: {o.reason}")
    print(f"  wrote {out}")
    return 0


def frames_summary(frames: FramesEstimate, unit: str) -> str:
    """How far the estimated frames moved the nominal model."""
    from scipy.spatial.transform import Rotation

    angle = float(np.degrees(Rotation.from_matrix(frames.base[:3, :3]).magnitude()))
    return (f"frames: instrument<-base moved {np.linalg.norm(frames.base[:3, 3]):.6g} {unit} "
            f"and {angle:.3f} deg; residual RMS {frames.before.rms_position:.6g} -> "
            f"{frames.after.rms_position:.6g} {unit}")


def uncertainty_report(model: Model, samples: Samples, result: Result,
                       opt: Options) -> dict[str, object]:
    """Covariance, predicted accuracy and (with relations) the method test, printed
    and returned for RESULT.yaml."""
    from poe_calibration.core.model import random_theta
    from poe_calibration.core.uncertainty import compare_methods, covariance, predicted_accuracy

    cov = covariance(model, samples, result, sigma_position=opt.sigma_position,
                     sigma_orientation=opt.sigma_orientation)
    grid = random_theta(model, 500, np.random.default_rng(0))
    acc = predicted_accuracy(model, samples, result, grid, sigma_position=opt.sigma_position,
                             sigma_orientation=opt.sigma_orientation)
    unit = model.length_unit
    print(f"  {cov.sentence()}")
    print(f"  predicted tool-position accuracy over 500 workspace poses (1 sigma): median "
          f"{np.median(acc):.4g}, max {acc.max():.4g} {unit}")
    out: dict[str, object] = {"s2": cov.s2, "dof": cov.dof,
                              "predicted_position_std": {"median": float(np.median(acc)),
                                                         "max": float(acc.max()),
                                                         "unit": unit}}
    if model.constraints and not samples.position_only:
        choice = compare_methods(model, samples, options=opt)
        print(f"  method: {choice.recommendation}: {choice.explanation}")
        out["recommended_method"] = choice.recommendation
        out["method_test"] = choice.explanation
    return out
