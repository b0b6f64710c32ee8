"""Every option of every `poe-calibrate` command has help, and states its default
exactly once (one mechanism: "(default ...)" in the help text, no
ArgumentDefaultsHelpFormatter)."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from poe_calibration.cli.main import COMMANDS, build_parser

# the console script of this interpreter's install, not whatever PATH holds
EXE = shutil.which("poe-calibrate", path=str(Path(sys.executable).parent)) or "poe-calibrate"

def subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if not isinstance(a, argparse._HelpAction)]


def has_default(action: argparse.Action) -> bool:
    """A default worth stating: not a flag's, not a required or positional one."""
    return (bool(action.option_strings) and not action.required
            and action.default not in (None, False, True, argparse.SUPPRESS))


def test_every_command_is_walked() -> None:
    assert set(subparsers()) == set(COMMANDS)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_has_help_and_one_default(command: str) -> None:
    parser = subparsers()[command]
    assert parser.formatter_class is argparse.HelpFormatter, command
    assert parser.description, command
    for action in options(parser):
        name = "/".join(action.option_strings) or action.dest
        text = action.help or ""
        assert text.strip() and text is not argparse.SUPPRESS, f"{command} {name}: no help"
        count = text.lower().count("default")
        assert count <= 1, f"{command} {name}: default stated {count} times: {text}"
        if has_default(action):
            assert count == 1, f"{command} {name}: default {action.default!r} not stated"


@pytest.mark.parametrize("command", list(COMMANDS))
def test_help_output_states_each_default_once(command: str) -> None:
    """The rendered --help, as the user sees it, of the console script."""
    proc = subprocess.run([EXE, command, "--help"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    blocks, current = [], ""
    for line in proc.stdout.splitlines():  # one block per option
        if line.startswith("  -") and current:
            blocks.append(current)
            current = line
        else:
            current += " " + line.strip()
    blocks.append(current)
    for block in blocks:
        assert block.lower().count("(default") <= 1, block
