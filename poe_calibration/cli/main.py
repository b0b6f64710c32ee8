"""`poe-calibrate`: simulation, identifiability, file-based calibration and bag replay.

Each command lives in its own module of this package with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``. Only the module of the command
given is imported (``COMMANDS`` holds the one-line summaries ``--help`` lists), and
each imports what it needs, so that a command does not wait for the imports of the
others. Errors this package raises on purpose (bad files, bad samples, too little
data) end the program with exit code 2 and one clear line on stderr, never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Collection, Sequence

from poe_calibration.errors import PoeCalibrationError

# command → the summary ``poe-calibrate --help`` lists; its module is cli.<command>
COMMANDS: dict[str, str] = {
    "identifiability": "rank of the calibration Jacobian vs 4r+2t+6",
    "simulate": "Monte Carlo calibration against a known true robot",
    "calibrate": "identify a model from a samples CSV",
    "evaluate": "errors of a model on held-out samples",
    "replay": "calibrate from a recorded rosbag2 (MCAP) bag",
    "plan": "choose calibration poses by an observability criterion",
    "convert": "MODEL.yaml <-> URDF <-> DH / modified-DH",
}


class _Parser(argparse.ArgumentParser):
    """argparse exits 2 on bad usage already; keep its message, drop nothing."""


class _Version(argparse.Action):
    """``--version``: the package's version, looked up only when asked for."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        from poe_calibration import __version__

        print(f"{parser.prog} {__version__}")  # on stdout, as argparse's own
        parser.exit()


def command_of(argv: Sequence[str]) -> str | None:
    """The command named on a command line: its first word that is not an option (the
    program itself has only --help and --version)."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def build_parser(full: Collection[str] = tuple(COMMANDS)) -> argparse.ArgumentParser:
    """The parser; the commands in ``full`` get their sub-parsers (their modules are
    imported), the others are listed by name and summary only."""
    parser = _Parser(prog="poe-calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="show the program's version number and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, summary in COMMANDS.items():
        if name in full:
            importlib.import_module(f"poe_calibration.cli.{name}").add_parser(sub)
        else:
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = command_of(argv)
    args = build_parser([command] if command in COMMANDS else []).parse_args(argv)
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
