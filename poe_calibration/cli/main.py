"""`poe-calibrate`: simulation, identifiability, file-based calibration and bag replay.

Each command lives in its own module of this package with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``. Errors this package raises on
purpose (bad files, bad samples, too little data) end the program with exit code 2 and
one clear line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from poe_calibration import __version__
from poe_calibration.errors import PoeCalibrationError

COMMANDS: tuple[str, ...] = ("identifiability", "simulate", "calibrate", "evaluate", "replay",
                             "plan", "convert")


class _Parser(argparse.ArgumentParser):
    """argparse exits 2 on bad usage already; keep its message, drop nothing."""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="poe-calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"poe_calibration.cli.{name}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except PoeCalibrationError as exc:
        print(f"poe-calibrate {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):  # e.g. piped into `head`
            sys.stdout = open(os.devnull, "w")
            return 0
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"poe-calibrate {args.command}: error: {where}{exc.strerror or exc}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"poe-calibrate {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
