"""Start-up: each command imports only what it uses (no timing: module lists).

Each check runs the command in a fresh interpreter and lists the modules it loaded, so
that a heavy import creeping back into a command's path (scipy.stats, matplotlib,
rosbags, scipy.optimize, scipy.signal, ...) fails here, whatever the machine's speed.
The benchmark with the times is benchmarks/startup.py.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG, ROOT, paper
from scipy.spatial.transform import Rotation

from poe_calibration.cli.main import COMMANDS, build_parser
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.core.spatial import se3
from poe_calibration.io.samples_csv import write_samples_csv

HEAVY = ("scipy.stats", "scipy.optimize", "scipy.signal", "scipy.spatial", "scipy.ndimage",
         "matplotlib", "rosbags", "mcap", "rclpy")
NOMINAL = str(CONFIG / "paper_6dof" / "nominal.yaml")
BAG = str(ROOT / "bags" / "paper_6dof_session")


def loaded_by(*args: str) -> tuple[set[str], str]:
    """The modules a ``poe-calibrate`` command line loads, and what it printed."""
    code = ("import json, sys\n"
            "from poe_calibration.cli.main import main\n"
            "try:\n"
            f"    code = main({list(args)!r})\n"
            "except SystemExit as exc:\n"
            "    code = exc.code\n"
            "sys.stdout.flush()\n"
            "print('\\nMODULES', json.dumps([code, sorted(sys.modules)]))\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=os.environ | {"PYTHONWARNINGS": "ignore"}, timeout=300)
    out, _, tail = run.stdout.rpartition("\nMODULES ")
    assert tail, run.stderr
    code, modules = json.loads(tail)
    assert code in (0, None), run.stderr
    return set(modules), out


def heavy_in(modules: set[str], names: tuple[str, ...] = HEAVY) -> list[str]:
    return sorted(m for m in modules if any(m == n or m.startswith(n + ".") for n in names))


def test_help_lists_every_command_and_loads_no_numpy() -> None:
    modules, out = loaded_by("--help")
    for name, summary in COMMANDS.items():
        assert name in out and summary in out
    assert "argparse" in modules and "poe_calibration.cli.main" in modules
    # not even numpy: the command modules are not imported to list them
    assert heavy_in(modules, (*HEAVY, "numpy", "scipy", "yaml")) == []
    assert not any(m.startswith("poe_calibration.cli.") and m != "poe_calibration.cli.main"
                   for m in modules)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_command_help_imports_that_command_only(command: str) -> None:
    modules, out = loaded_by(command, "--help")
    assert f"poe-calibrate {command}" in out
    others = {f"poe_calibration.cli.{name}" for name in COMMANDS} - {
        f"poe_calibration.cli.{command}"}
    assert f"poe_calibration.cli.{command}" in modules and not modules & others
    assert heavy_in(modules, (*HEAVY, "scipy")) == []


# the calibration's nested test and outlier bound take scipy's F and chi-square tails
@functools.cache
def special_closure() -> frozenset[str]:
    """The modules ``import scipy.special`` loads by itself in a fresh interpreter: what
    it pulls in differs between scipy versions (1.11 imports scipy.sparse, newer ones
    scipy.linalg only)."""
    run = subprocess.run([sys.executable, "-c", "import json, sys, scipy.special; "
                          "print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, timeout=300)
    return frozenset(json.loads(run.stdout))


def scipy_beyond_special(modules: set[str]) -> list[str]:
    """The scipy modules loaded beyond scipy.special and what it imports."""
    return sorted(set(heavy_in(modules, ("scipy",))) - special_closure())


def test_calibrate_loads_only_scipy_special(tmp_path: Path) -> None:
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, strict), np.random.default_rng(3))
    write_samples_csv(tmp_path / "s.csv", samples, "mm")
    modules, out = loaded_by("calibrate", NOMINAL, str(tmp_path / "s.csv"), "--output",
                             str(tmp_path / "r.yaml"))
    # the defaults (method and compliance auto) on geometric data of a robot with its
    # relations declared: the constrained basis, 21 parameters
    assert "rank 21 of 21" in out and "model (auto)" in out and (tmp_path / "r.yaml").exists()
    assert {"numpy", "yaml", "threadpoolctl", "scipy.special"} <= modules  # what it uses
    assert heavy_in(modules) == [] and scipy_beyond_special(modules) == []
    # the options that need more load it then, and only then
    modules, _ = loaded_by("calibrate", NOMINAL, str(tmp_path / "s.csv"), "--output",
                           str(tmp_path / "r2.yaml"), "--estimate-frames")
    assert "scipy.optimize" in modules


def test_replay_loads_only_scipy_special_and_no_plotting() -> None:
    """The stillness tolerances and the mean orientation of a capture are numpy's
    (test_session, test_se3 compare them with scipy's), the fit too; the calibration's
    tests take scipy.special's tails."""
    modules, out = loaded_by("replay", BAG, NOMINAL)
    assert "samples from" in out
    assert {"rosbags.highlevel", "numpy", "yaml"} <= modules  # what it does use
    assert heavy_in(modules, ("matplotlib", "mcap.writer", "rclpy")) == []
    assert scipy_beyond_special(modules) == []


def test_the_full_parser_still_builds_every_command() -> None:
    """For documentation and tests: every sub-parser, with its summary."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(COMMANDS)
    listed = {a.dest: a.help for a in sub._choices_actions}
    assert listed == COMMANDS
    assert parser.parse_args(["plan", NOMINAL, "--count", "3"]).count == 3


def test_quaternions_agree_with_scipy_to_the_last_bit() -> None:
    """se3's conversions (used to read and write models and samples without importing
    scipy.spatial) are scipy's formulas: the same numbers, canonical sign included."""
    rng = np.random.default_rng(5)
    q = rng.normal(size=(2000, 4))
    q[:4] = [[0, 0, 0, 1], [0, 0, 1, 0], [0, 0, 0, -1], [1e-300, 0, 0, 1]]
    np.testing.assert_array_equal(se3.rotation_from_quaternion(q),
                                  Rotation.from_quat(q).as_matrix())
    rot = Rotation.random(2000, random_state=6).as_matrix()
    rot[:4] = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]),
               np.diag([-1.0, -1, 1])]
    for canonical in (False, True):
        np.testing.assert_array_equal(se3.quaternion_from_rotation(rot, canonical),
                                      Rotation.from_matrix(rot).as_quat(canonical=canonical))
    assert (se3.quaternion_from_rotation(rot)[:, 3] >= 0).all()
    # off SO(3): scipy's own handling (orthogonalised, or refused)
    skewed = rot[4] * 1.001
    np.testing.assert_array_equal(se3.quaternion_from_rotation(skewed),
                                  Rotation.from_matrix(skewed).as_quat(canonical=True))
    with pytest.raises(ValueError, match="determinant"):
        se3.quaternion_from_rotation(np.diag([1.0, 1, -1]))
    with pytest.raises(ValueError, match="zero norm"):
        se3.rotation_from_quaternion(np.zeros(4))
