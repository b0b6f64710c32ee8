"""Arguments and output shared by the commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from poe_calibration.core.identify import METHODS, WEIGHTINGS, Options


def add_fit_arguments(parser: argparse.ArgumentParser) -> None:
    """--method, --weighting and the measurement noise used for whitening."""
    parser.add_argument("--method", choices=METHODS, default="free",
                        help="free (default), constrained or projection (section III)")
    parser.add_argument("--weighting", choices=WEIGHTINGS, default="whiten",
                        help="whiten each sample by its measurement noise (default) or none")
    parser.add_argument("--sigma-position", type=float, metavar="S",
                        help="position noise, model length unit (default: the model file's "
                             "measurement section, else 0.02 mm)")
    parser.add_argument("--sigma-orientation", type=float, metavar="S",
                        help="orientation noise, rad (default: the model file's, else 0.0002)")


def fit_options(args: argparse.Namespace) -> Options:
    return Options(method=args.method, weighting=args.weighting,
                   sigma_position=args.sigma_position, sigma_orientation=args.sigma_orientation)


def write_json(data: Any, target: str | None) -> None:
    """JSON to a file, or to stdout for ``-``/None."""
    text = json.dumps(data, indent=2)
    if target in (None, "-"):
        print(text)
    else:
        Path(target).write_text(text + "\n")
