"""Arguments and output shared by the commands."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from poe_calibration.core.choice.options import (
    DEFAULTS,
    LOSSES,
    METHOD_CHOICES,
    OPTION_NAMES,
    OUTLIER_MODES,
    Options,
)
from poe_calibration.core.fit.spec import NOISE_FRAME_CHOICES, WEIGHTINGS
from poe_calibration.core.measurement.duplicates import MODES as DUPLICATE_MODES
from poe_calibration.core.measurement.noise import NOISE_MODES
from poe_calibration.core.model.compliance import MODES as COMPLIANCE_MODES

if TYPE_CHECKING:
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Model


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
    """The calibration's options (``core.choice.options.Options``): every default is
    that of the Python call and the node, printed from there; an option not given is
    left to it."""
    d = DEFAULTS
    parser.add_argument("--method", choices=METHOD_CHOICES, default=None,
                        help=f"auto (default {d.method}): the frames alone, the frames and "
                             "joint offsets, the prior (where samples are few), constrained "
                             "with the declared (else the detected) relations and free, "
                             "the one with the lowest 5-fold held-out error among those a "
                             "nested F-test supports, with the table it chose from; or one "
                             "of them by name (projection: the paper's section III)")
    parser.add_argument("--prior", type=prior_tolerances, metavar="LENGTH,ANGLE",
                        default=None,
                        help="a prior on the errors (regularised fit toward the nominal): "
                             "how far the robot may be from it, model length unit and rad; "
                             "with --method auto the scale is chosen by held-out error "
                             "(default 1 mm, 0.001 rad), else the prior is applied as given")
    parser.add_argument("--compliance", choices=COMPLIANCE_MODES, default=None,
                        help="joint compliance under gravity: auto offers the terms that are "
                             "positive and significant to the same choice; on always fits "
                             "every term, off never (default: the model file's "
                             f"compliance.mode, else {d.compliance_mode(None)})")
    parser.add_argument("--gravity", type=vector3, metavar="X,Y,Z", default=None,
                        help="the gravity direction in the measurement frame for the compliance "
                             "term (default: the model file's compliance.gravity, else 0,0,-1: "
                             "a levelled tracker)")
    parser.add_argument("--estimate-frames", action="store_const", const=True, default=None,
                        help="first estimate the instrument<-base and tool transforms in "
                             "closed form (AX = YB; target positions: point-set registration), "
                             "for a nominal model given in the robot's base frame")
    parser.add_argument("--outliers", choices=OUTLIER_MODES, default=None,
                        help=f"{d.outliers} (default): set aside the samples the fit cannot "
                             "explain (a studentized chi-square test, Bonferroni over the "
                             "samples), listed in the result; off: keep every sample")
    parser.add_argument("--reject-outliers", dest="outliers", action="store_const",
                        const="auto", help="the same as --outliers auto (the default)")
    parser.add_argument("--alpha", type=float, default=None,
                        help=f"false-alarm rate of the outlier test over all samples "
                             f"(default {d.alpha:g})")
    parser.add_argument("--max-rejected", type=float, default=None, metavar="FRACTION",
                        help="fail instead of setting aside more than this fraction of the "
                             f"samples as outliers (default {d.max_rejected:g})")
    parser.add_argument("--loss", choices=LOSSES, default=None,
                        help=f"robust loss on each sample's whitened residual (default "
                             f"{d.loss})")
    parser.add_argument("--duplicates", choices=DUPLICATE_MODES, default=None,
                        help=f"samples repeated exactly: drop fits each measurement once "
                             f"and lists the repeats, refuse stops (default {d.duplicates})")
    parser.add_argument("--weighting", choices=WEIGHTINGS, default=None,
                        help=f"whiten each sample by its measurement noise (default "
                             f"{d.weighting}) or none")
    parser.add_argument("--noise", choices=NOISE_MODES, default=None,
                        help=f"auto (default {d.noise}): estimate the position and orientation "
                             "noise (per target for points) from the residuals and refit "
                             "until it settles, starting from the sigmas; fixed: whiten with "
                             "the sigmas")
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
    parser.add_argument("--no-scale-check", dest="check_scale", action="store_const",
                        const=False, default=None,
                        help="do not refuse samples whose scale (units), frame or joint "
                             "values (degrees for rad) cannot be the model's")
    parser.add_argument("--no-orientation-check", dest="check_orientation",
                        action="store_const", const=False, default=None,
                        help="do not refuse orientations whose quaternion order is evidently "
                             "swapped (w,x,y,z under an x,y,z,w header)")
    parser.add_argument("--allow-few-samples", action="store_const", const=True, default=None,
                        help="with a method named, fit fewer samples than give twice as many "
                             "equations as parameters (and 2 per joint): the fit cannot check "
                             "itself (method auto needs no override: it fits what the samples "
                             "support)")


def fit_options(args: argparse.Namespace) -> Options:
    """The calibration's options: the defaults with what the command line set."""
    return Options.with_set(**{name: getattr(args, name, None) for name in OPTION_NAMES})


def load_model_argument(path: str | Path) -> Model:
    """The MODEL.yaml (or RESULT.yaml) a command was given; a DH.yaml table (the
    format of ``io.dh``, with ``convention: dh|mdh``) is read as its POE model. A URDF
    names no chain of its own (it needs a base and a tip link): ModelError saying to
    convert it first."""
    import yaml

    from poe_calibration.core.errors import ModelError
    from poe_calibration.io.dh import dh_from_dict
    from poe_calibration.io.model_yaml import load_model

    path = Path(path)
    if path.suffix.lower() in (".urdf", ".xacro", ".xml"):
        raise ModelError("a URDF is not a model file here: run `poe-calibrate convert "
                         f"{path} MODEL.yaml --base-link BASE --tip-link TIP` first and "
                         "give MODEL.yaml", source=str(path))
    model = None
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        raw = None  # load_model says what is wrong with the file
    if isinstance(raw, dict) and "convention" in raw:
        model = dh_from_dict(raw, str(path)).to_model()
    return model if model is not None else load_model(path)


def check_samples(args: argparse.Namespace, model: Model, samples: Samples, *,
                  count: bool = True, frames: bool = True) -> None:
    """The checks of ``core.measurement.sanity.check_samples`` with the command line's
    switches (``count``: the sample count too; ``frames``: the frame check, off when the
    frames are estimated next), for commands that do not calibrate (a calibration runs
    them itself)."""
    from poe_calibration.core.measurement import sanity

    sanity.check_samples(model, samples, sigma_orientation=getattr(args, "sigma_orientation",
                                                                   None),
                         scale=getattr(args, "check_scale", None) is not False, frames=frames,
                         orientation=getattr(args, "check_orientation", None) is not False,
                         count=count and not getattr(args, "allow_few_samples", None))


def report_warnings(warnings: list[str], command: str) -> None:
    """Each warning on stderr, one line, prefixed as the errors are."""
    for text in warnings:
        print(f"poe-calibrate {command}: warning: {text}", file=sys.stderr)


def write_json(data: Any, target: str | None) -> None:
    """JSON to a file, or to stdout for ``-``/None."""
    text = json.dumps(_null_nan(data), indent=2, allow_nan=False)
    if target is None or target == "-":
        print(text)
    else:
        from poe_calibration.io.atomic import write_atomic

        write_atomic(target, text + "\n")


def _null_nan(data: Any) -> Any:
    """``data`` with NaN and infinities as None: JSON has no NaN (``null`` instead)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: _null_nan(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_null_nan(v) for v in data]
    return data
