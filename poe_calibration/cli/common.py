"""Arguments and output shared by the commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from poe_calibration.core.compliance import MODES as COMPLIANCE_MODES
from poe_calibration.core.identify import (
    METHOD_CHOICES,
    NOISE_FRAME_CHOICES,
    WEIGHTINGS,
    Options,
)
from poe_calibration.core.noise import NOISE_MODES

if TYPE_CHECKING:
    from poe_calibration.core.model import Model


def sigma(text: str) -> float | tuple[float, ...]:
    """A σ on the command line: one number, or three per axis separated by commas."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a number or three (x,y,z), got {text!r}"
                                         ) from err
    if len(values) not in (1, 3) or not all(v > 0 and v < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"expected one positive number or three (x,y,z), "
                                         f"got {text!r}")
    return values[0] if len(values) == 1 else values


def vector3(text: str) -> tuple[float, float, float]:
    """A direction on the command line: X,Y,Z."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z, got {text!r}") from err
    if len(values) != 3 or not any(values):
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, not all zero, got "
                                         f"{text!r}")
    return values[0], values[1], values[2]


def prior_tolerances(text: str) -> tuple[float, float]:
    """LENGTH,ANGLE on the command line: both positive."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected LENGTH,ANGLE, got {text!r}") from err
    if len(values) != 2 or not all(0 < v < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"expected two positive numbers LENGTH,ANGLE, got "
                                         f"{text!r}")
    return values[0], values[1]


def add_fit_arguments(parser: argparse.ArgumentParser) -> None:
    """--method, --weighting, the measurement noise used for whitening and the checks."""
    parser.add_argument("--method", choices=METHOD_CHOICES, default="auto",
                        help="auto (default): free, constrained with the declared (else the "
                             "detected) relations, or the prior (--prior), whichever has the "
                             "lowest 5-fold held-out error, with the table it chose from; or "
                             "free, constrained, projection (section III)")
    parser.add_argument("--prior", type=prior_tolerances, metavar="LENGTH,ANGLE",
                        default=None,
                        help="a prior on the errors (regularised fit toward the nominal): "
                             "how far the robot may be from it, model length unit and rad; "
                             "with --method auto the scale is chosen by held-out error "
                             "(default 1 mm, 0.001 rad), else the prior is applied as given")
    parser.add_argument("--weighting", choices=WEIGHTINGS, default="whiten",
                        help="whiten each sample by its measurement noise (default) or none")
    parser.add_argument("--noise", choices=NOISE_MODES, default="auto",
                        help="auto (default): estimate the position and orientation noise "
                             "(per target for points) from the residuals and refit until it "
                             "settles, starting from the sigmas; fixed: whiten with the sigmas")
    parser.add_argument("--noise-frame", choices=NOISE_FRAME_CHOICES, default=None,
                        help="where the noise lives: measurement (a tracker, a fixed camera) or "
                             "tool (a wrist camera seeing a fixed board); default: the model "
                             "file's measurement.noise_frame, else with --noise auto the more "
                             "likely of the two for poses (auto), else measurement")
    parser.add_argument("--sigma-position", type=sigma, metavar="S",
                        help="position noise, model length unit, one number or SX,SY,SZ along "
                             "the noise frame's axes (default: the model file's measurement "
                             "section, else 0.02 mm)")
    parser.add_argument("--sigma-orientation", type=sigma, metavar="S",
                        help="orientation noise, rad, one number or three (default: the model "
                             "file's, else 0.0002)")
    parser.add_argument("--compliance", choices=COMPLIANCE_MODES, default=None,
                        help="joint compliance under gravity: auto keeps the term only when a "
                             "nested F-test and a 5-fold held-out comparison both favour it; "
                             "on always fits it, off never (default: the model file's "
                             "compliance.mode, else auto)")
    parser.add_argument("--gravity", type=vector3, metavar="X,Y,Z", default=None,
                        help="the gravity direction in the measurement frame for the compliance "
                             "term (default: the model file's compliance.gravity, else 0,0,-1: "
                             "a levelled tracker)")
    parser.add_argument("--no-scale-check", dest="check_scale", action="store_false",
                        help="do not refuse samples whose scale (units) or frame cannot be the "
                             "model's")


def fit_options(args: argparse.Namespace, model: Model | None = None) -> Options:
    """The fit's options; the compliance mode is the flag's, else the model file's,
    else ``auto``."""
    mode = args.compliance or (model.compliance_mode if model is not None else None) or "auto"
    return Options(method=args.method, weighting=args.weighting,
                   sigma_position=args.sigma_position, sigma_orientation=args.sigma_orientation,
                   noise=args.noise, noise_frame=args.noise_frame,
                   check_scale=args.check_scale, compliance=mode, gravity=args.gravity,
                   prior=args.prior)


def write_json(data: Any, target: str | None) -> None:
    """JSON to a file, or to stdout for ``-``/None."""
    text = json.dumps(data, indent=2)
    if target is None or target == "-":
        print(text)
    else:
        Path(target).write_text(text + "\n")
