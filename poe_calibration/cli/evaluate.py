"""`poe-calibrate evaluate MODEL.yaml SAMPLES.csv`: a model's errors on held-out samples."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from poe_calibration.cli.common import check_samples, load_model_argument, write_json
from poe_calibration.cli.main import COMMANDS

if TYPE_CHECKING:
    from poe_calibration.core.model.model import Model


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help=COMMANDS["evaluate"],
                       description="The paper's four-point error (tool points 0 and 100 mm "
                                   "along each axis, in the model's unit) and residual RMS; "
                                   "for target positions the target error, per target.")
    p.add_argument("model", help="MODEL.yaml or RESULT.yaml (or a DH.yaml table)")
    p.add_argument("samples", help="SAMPLES.csv (held out from calibration)")
    p.add_argument("--json", action="store_true",
                   help="print JSON (unit, samples, residuals as calibrate/replay --json, "
                        "and the errors)")
    p.add_argument("--no-scale-check", dest="check_scale", action="store_false",
                   help="do not refuse samples whose scale (units), frame or joint values "
                        "(degrees for rad) cannot be the model's")
    p.add_argument("--no-orientation-check", dest="check_orientation", action="store_false",
                   help="do not refuse orientations whose quaternion order is evidently "
                        "swapped (w,x,y,z under an x,y,z,w header)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from poe_calibration.core.analysis.metrics import evaluate
    from poe_calibration.io.format import length, residual_table, residuals_dict
    from poe_calibration.io.samples_csv import read_samples_csv

    model = load_model_argument(args.model)
    samples = read_samples_csv(args.samples, model.joint_names, length_unit=model.length_unit,
                               target_names=[t.name for t in model.targets])
    # the checks calibrate makes, but for the count (a few held-out samples are fine)
    check_samples(args, model, samples, count=False)
    ev = evaluate(model, samples)
    calibrated = isinstance(model.extra.get("calibration"), dict)
    label = "calibrated" if calibrated else "nominal"
    if args.json:
        write_json(ev.to_dict() | {"unit": model.length_unit, "model": label,
                                   "residuals": {"model": residuals_dict(ev)}}, None)
        return 0
    u = model.length_unit
    what = "target error" if samples.position_only else "four-point error"
    print(f"{model.name} ({label}), {ev.samples} samples: {what} max "
          f"{length(ev.max_error, u)}, mean {length(ev.mean_error, u)}")
    print("  residuals on these samples:")
    print(residual_table({label: ev}, u, indent="    "))
    if samples.position_only:
        checks = _check_targets(model)
        for name, t in ev.targets.items():
            print(f"  {name}{' (check target)' if name in checks else ''}: {t.samples} "
                  f"samples, RMS {length(t.rms_error, u)}, mean {length(t.mean_error, u)}, "
                  f"max {length(t.max_error, u)}")
    return 0


def _check_targets(model: Model) -> set[str]:
    """Targets RESULT.yaml says were carried through the fit, never measured."""
    section = model.extra.get("calibration")
    checks = section.get("check_targets") if isinstance(section, dict) else None
    return set(checks.get("targets", [])) if isinstance(checks, dict) else set()
