"""Shared fixtures: the paper's robots, random chains with every joint type, the
``poe-calibrate`` command run in this process; and the ``dds`` mark on every test of a
module that talks to nodes over DDS (it imports the rig or rclpy), which ``make
test-quick`` leaves out."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from poe_calibration.cli.main import main
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Joint, Model
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
DATASETS = ROOT.parent / "shared" / "datasets"
_DDS = re.compile(r"^\s*(from|import) (ros_rig|rclpy)\b", re.M)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "dds: talks to nodes over Fast DDS (make test-quick "
                                       "leaves it out)")




def run_cli(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``poe-calibrate ARGS`` run in this process (``cli.main.main``, what the console
    script calls): its exit code (argparse's ``SystemExit`` included) and what it printed.
    An exception escaping ``main`` (a traceback for a user) fails the calling test. The
    console script itself is run as a subprocess in test_cli.py and test_replay.py."""
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help, --version, bad usage
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    return subprocess.CompletedProcess(["poe-calibrate", *argv], code, out.getvalue(),
                                       err.getvalue())


def paper(robot: str, variant: str) -> Model:
    """config/paper_<robot>/<variant>.yaml."""
    return load_model(CONFIG / f"paper_{robot}" / f"{variant}.yaml")


def tracker_samples(seed: int, m: int = 108,
                    sigma: float = 0.02) -> tuple[Model, Model, Samples]:
    """A laser tracker following 3 reflectors in turn on the paper's 6-DoF robot, one
    reflector a pose, 108 samples by default (36 sightings of each): the nominal and
    the true robot with the reflectors, and the samples."""
    from dataclasses import replace

    from poe_calibration.core.model.model import Target, random_theta
    from poe_calibration.core.planning.simulate import measure_points

    targets = tuple(Target(f"T{i}", np.array([40.0 * i, -25.0 + 15 * i, 50.0 + 10 * i]))
                    for i in range(3))
    nominal = replace(paper("6dof", "nominal"), targets=targets)
    truth = replace(paper("6dof", "strict"), targets=targets)
    rng = np.random.default_rng(seed)
    theta = random_theta(truth, m, rng)
    x, markers = measure_points(truth, theta, sigma, rng)
    return nominal, truth, Samples.of_points(truth.joint_names, theta, x, markers)


@pytest.fixture(scope="session")
def mb() -> ModuleType:
    """test/session_bags.py, the simulated-session bag writer (the bundled bags' too)."""
    import session_bags

    return session_bags


@pytest.fixture(scope="session")
def six_dof() -> dict[str, Model]:
    return {v: paper("6dof", v) for v in ("nominal", "strict", "relax")}


@pytest.fixture(scope="session")
def scara() -> dict[str, Model]:
    return {v: paper("scara", v) for v in ("nominal", "strict", "relax")}


def random_chain(types: str, seed: int, *, screw: bool = False,
                 ratios: bool = False) -> Model:
    """A random chain: ``types`` a string of r (revolute), p (prismatic), h (helical).
    With ``screw``, each helical joint takes the preceding prismatic joint as its
    screw axis, aligned with it (eq. 46)."""
    rng = np.random.default_rng(seed)
    joints: list[Joint] = []
    for i, t in enumerate(types):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        q = rng.uniform(-0.5, 0.5, 3)
        name = f"j{i}"
        if t == "p":
            twist = np.r_[d, 0, 0, 0]
            joints.append(Joint(name, "prismatic", twist, limits=(-0.3, 0.3)))
            continue
        axis_from = joints[-1] if screw and t == "h" and joints and \
            joints[-1].type == "prismatic" else None
        if axis_from is not None:
            d = axis_from.twist[:3]
        twist = np.r_[np.cross(q, d), d]
        if t == "h":
            twist[:3] += rng.uniform(0.01, 0.05) * d
        joints.append(Joint(name, "helical" if t == "h" else "revolute", twist,
                            ratio=float(rng.uniform(0.5, 2.0)) if ratios else 1.0,
                            limits=(-2.5, 2.5),
                            screw_axis=axis_from.name if axis_from is not None else None))
    tool = se3.exp(np.r_[rng.uniform(-0.3, 0.3, 3), rng.normal(0, 0.5, 3)])
    return Model(name=f"random_{types}", joints=tuple(joints), tool=tool, length_unit="m",
                 calibrate_ratios=frozenset(j.name for j in joints) if ratios else frozenset())


SHARED = {"rig", "clone", "arm"}  # module fixtures that take seconds to set up


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``--dist loadgroup``), the tests of a module that share its
    costly module-scoped fixture (:data:`SHARED`: a node, a Quick start run, a simulated
    arm) run on one worker: one set-up per module, not one per worker; every other test
    goes to whichever worker is free. The tests of a module that imports the node rig or
    rclpy are marked ``dds``."""
    dds: dict[Path, bool] = {}
    for item in items:
        if SHARED & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.xdist_group(item.path.name))
        if item.path not in dds:
            dds[item.path] = bool(_DDS.search(item.path.read_text()))
        if dds[item.path]:
            item.add_marker(pytest.mark.dds)
