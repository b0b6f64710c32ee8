"""`poe-calibrate evaluate MODEL.yaml SAMPLES.csv`: a model's errors on held-out samples."""

from __future__ import annotations

import argparse

from poe_calibration.cli.common import write_json
from poe_calibration.cli.main import COMMANDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help=COMMANDS["evaluate"],
                       description="The paper's four-point error (tool points 0 and 100 mm "
                                   "along each axis, in the model's unit) and residual RMS.")
    p.add_argument("model", help="MODEL.yaml or RESULT.yaml")
    p.add_argument("samples", help="SAMPLES.csv (held out from calibration)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from poe_calibration.core.metrics import evaluate
    from poe_calibration.io.model_yaml import load_model
    from poe_calibration.io.samples_csv import read_samples_csv

    model = load_model(args.model)
    samples = read_samples_csv(args.samples, model.joint_names, length_unit=model.length_unit,
                               target_names=[t.name for t in model.targets])
    ev = evaluate(model, samples)
    if args.json:
        write_json(ev.to_dict() | {"unit": model.length_unit}, None)
    else:
        u = model.length_unit
        print(f"{ev.samples} samples: four-point error max {ev.max_error:.6g} {u}, mean "
              f"{ev.mean_error:.6g} {u}; RMS position {ev.rms_position:.6g} {u}, orientation "
              f"{ev.rms_orientation:.6g} rad")
    return 0
