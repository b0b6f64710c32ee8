"""`poe-calibrate calibrate MODEL.yaml SAMPLES.csv`: identify and write RESULT.yaml."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from poe_calibration.cli.common import (
    add_fit_arguments,
    fit_options,
    load_model_argument,
    report_warnings,
)
from poe_calibration.cli.main import COMMANDS

if TYPE_CHECKING:
    from poe_calibration.core.choice.options import Options
    from poe_calibration.core.choice.result import Result
    from poe_calibration.core.measurement.frames import FramesEstimate
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Model


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help=COMMANDS["calibrate"],
                       description="SAMPLES.csv: a header, one column per joint (the model's "
                                   "names), then x,y,z,qx,qy,qz,qw of the measured tool pose "
                                   "(or marker,x,y,z of a target), in the model's units, and "
                                   "optionally the noise covariance columns cov_<a>_<b>.")
    p.add_argument("model", help="nominal MODEL.yaml (or a DH.yaml table)")
    p.add_argument("samples", help="SAMPLES.csv")
    add_fit_arguments(p)
    p.add_argument("--uncertainty", action="store_true",
                   help="also report the parameters' covariance, the predicted accuracy over "
                        "the workspace and, with relations declared, whether the data support "
                        "them (free vs constrained test)")
    p.add_argument("--output", metavar="RESULT.yaml",
                   help="where to write the result (default: SAMPLES.result.yaml, the "
                        "samples file's name in the working directory)")
    p.add_argument("--json", action="store_true",
                   help="print the fit and its residuals as JSON (the keys of replay --json)")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write the HTML report replay --report writes (DIR/index.html), "
                        "with its held-out check")
    p.set_defaults(run=run)


def summary(result: Result) -> str:
    """A few lines a person reads after a calibration."""
    from poe_calibration.io.format import residual_table

    lines = [
        f"{result.fitted or result.method} / {result.weighting}: {result.samples_used} "
        f"samples, rank "
        f"{result.rank} of {result.parameters} parameters, {result.iterations} iterations "
        f"({result.reason})",
        "  residuals on the calibration samples:",
        residual_table({"nominal": result.before, "calibrated": result.after},
                       result.model.length_unit, indent="    ")]
    if result.noise is not None:
        lines.append("  " + noise_summary(result))
    if result.check_targets:
        lines.append(f"  check targets {', '.join(result.check_targets)} (in no sample) "
                     "carried with the rigid part of the measured targets' change")
    if result.method != "free":
        lines.append(f"  relations kept to {result.constraint_violation:.2g}")
    from poe_calibration.io.format import compliance_lines, method_lines, set_aside_lines

    lines += (method_lines(result, result.model.length_unit) + compliance_lines(result)
              + set_aside_lines(result))
    return "\n".join(lines)


def noise_summary(result: Result) -> str:
    """One line: the noise the fit was whitened with and how it came about."""
    from poe_calibration.io.format import number

    est, u = result.noise, result.model.length_unit
    assert est is not None
    nz = est.noise
    if nz.position.ndim == 2 and result.model.targets:
        pos = ", ".join(f"{t.name} {number(p)}" for t, p in zip(
            result.model.targets, np.sqrt(np.mean(nz.position ** 2, axis=1)), strict=True))
        what = f"position {pos} {u}"
    else:
        what = (f"position {_axes(nz.position)} {u}, orientation {_axes(nz.orientation)} rad")
    how = (f"estimated in {est.refits} fits{'' if est.converged else ' (NOT settled)'}"
           if est.mode == "auto" else "as stated")
    return (f"noise ({est.mode}, {nz.frame} frame, {est.frame_choice}): {what}; {how}; "
            f"chi-square {number(est.chi2)} for {est.dof} degrees of freedom"
            + (f"; {est.note}" if est.note else ""))


def _axes(x: np.ndarray) -> str:
    from poe_calibration.io.format import number

    x = np.ravel(x)
    return number(x[0]) if np.allclose(x, x[0]) else "[" + ", ".join(map(number, x)) + "]"



def run(args: argparse.Namespace) -> int:
    from poe_calibration.core.choice.identify import identify
    from poe_calibration.io.result import save_result
    from poe_calibration.io.samples_csv import read_samples_csv

    model = load_model_argument(args.model)
    samples = read_samples_csv(args.samples, model.joint_names, length_unit=model.length_unit,
                               target_names=[t.name for t in model.targets])
    opt = fit_options(args)
    result = identify(model, samples, opt)
    if result.frames is not None:
        print(frames_summary(result.frames, model.length_unit))
    out = (Path(args.output) if args.output else
           Path(Path(args.samples).with_suffix(".result.yaml").name))
    report_warnings(list(result.warnings), "calibrate")
    extra: dict[str, object] = {}
    if args.uncertainty:  # the result is written even when this cannot be computed
        from poe_calibration.errors import PoeCalibrationError

        try:
            extra["uncertainty"] = uncertainty_report(result.model, samples, result)
        except PoeCalibrationError as exc:
            extra["uncertainty"] = {"error": str(exc)}
            report_warnings([f"no uncertainty: {exc}"], "calibrate")
    offered = relations_note(model)
    if offered:
        extra["undeclared_relations"] = offered
    save_result(out, result, source=str(args.samples), extra=extra, nominal=model)
    if args.report:
        _report(args, model, samples, result, opt)
    if args.json:
        from poe_calibration.cli.common import write_json
        from poe_calibration.io.format import summary_dict

        write_json(summary_dict(result, output=str(out),
                                extra={"warnings": list(result.warnings)}), None)
        return 0
    print(summary(result))
    if offered:
        print(f"  the nominal model satisfies relations it does not declare: "
              f"{'; '.join(offered)} (declare them under constraints: to keep them with "
              f"--method constrained)")
    print(f"  wrote {out}")
    return 0


def _report(args: argparse.Namespace, model: Model, samples: Samples, result: Result,
            opt: Options) -> None:
    """The HTML report of ``io.report`` (matplotlib only when asked), as replay's; the
    nominal shown is the one the fit started from (moved onto estimated frames)."""
    import sys

    from poe_calibration.core.analysis.holdout import hold_out
    from poe_calibration.core.measurement.frames import apply_frames
    from poe_calibration.io.report import write_report

    start = model if result.frames is None else apply_frames(model, result.frames)
    page = write_report(args.report, start, result, None, samples=samples,
                        source=str(args.samples), held_out=hold_out(model, samples, opt))
    print(f"  wrote {page}", file=sys.stderr if args.json else sys.stdout)


def relations_note(model: Model) -> list[str]:
    """The relations the nominal satisfies exactly but does not declare
    (``core.model.detect``), as text: offered, never assumed."""
    from poe_calibration.core.model.detect import undeclared

    return [f"{c.kind} {', '.join(c.joints)}" for c in undeclared(model)]


def frames_summary(frames: FramesEstimate, unit: str) -> str:
    """How far the estimated frames moved the nominal model."""
    from scipy.spatial.transform import Rotation

    from poe_calibration.io.format import angle, length, number

    turn = float(np.degrees(Rotation.from_matrix(frames.base[:3, :3]).magnitude()))
    b, a = frames.before, frames.after
    text = (f"frames: instrument<-base moved {length(np.linalg.norm(frames.base[:3, 3]), unit)}"
            f" and {number(turn)} deg; position residual RMS "
            f"{length(b.rms_position, unit)} -> {length(a.rms_position, unit)}")
    if a.rms_orientation == a.rms_orientation:
        text += f", orientation {angle(b.rms_orientation)} -> {angle(a.rms_orientation)}"
    return text


def uncertainty_report(model: Model, samples: Samples, result: Result) -> dict[str, object]:
    """Covariance and predicted accuracy of the fit, printed and returned for RESULT.yaml
    (whether the data support the relations is the model choice's table)."""
    from poe_calibration.core.analysis.uncertainty import covariance, predicted_accuracy
    from poe_calibration.core.model.model import random_theta

    kept = _fitted_samples(samples, result)
    # whitened with the fit's own noise (estimated or stated), which the result carries
    cov = covariance(model, kept, result)
    grid = random_theta(model, 500, np.random.default_rng(0))
    acc = predicted_accuracy(model, kept, result, grid)
    unit = model.length_unit
    print(f"  {cov.sentence()}")
    from poe_calibration.io.format import length

    what = "target-position" if samples.position_only else "tool-position"
    print(f"  predicted {what} accuracy over 500 workspace poses (1 sigma): median "
          f"{length(np.median(acc), unit)}, max {length(acc.max(), unit)}")
    return {"s2": cov.s2, "dof": cov.dof,
            "predicted_position_std": {"median": float(np.median(acc)),
                                       "max": float(acc.max()), "unit": unit}}


def _fitted_samples(samples: Samples, result: Result) -> Samples:
    """The samples the fit used: less the repeated ones and the outliers."""
    left = {d.index for d in result.duplicates} | {o.index for o in result.outliers}
    if not left:
        return samples
    return samples.subset(np.array([i for i in range(len(samples)) if i not in left]))
