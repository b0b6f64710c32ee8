"""The package as ROS tools see it: declared dependencies, installed files, parameters file.

- every exec_depend of package.xml is imported by the package (or its launch files) and
  every third-party import of theirs is declared (threadpoolctl: optional, documented);
- with rosdep installed, every key of both package.xml files resolves for Jazzy on
  ubuntu:noble against the rosdep database of the ros2 tools (../shared/ros2-tools, or
  $POE_ROS2_TOOLS: make test sets it to ROS2_TOOLS; an offline copy);
- config/calibration.params.yaml lists exactly the node's parameters, with the defaults;
- setup.py installs the launch files and the params file where ``ros2 launch`` looks.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from poe_calibration.ros.parameters import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
MSG_PKG = ROOT / "msg_defs" / "poe_calibration_msgs"
# the ros2 tools make setup installed from (make test passes ROS2_TOOLS), else ../shared's
ROSDISTRO = Path(os.environ.get("POE_ROS2_TOOLS", ROOT.parent / "shared" / "ros2-tools")) / \
    "src" / "rosdistro"
# rosdep key -> the module it provides
KEY_MODULES = {
    "python3-numpy": "numpy", "python3-scipy": "scipy", "python3-yaml": "yaml",
    "python3-matplotlib": "matplotlib", "python3-rosbags-pip": "rosbags",
    "python3-pytest": "pytest", "mcap-ros2-support": "mcap_ros2", "rosgraph_msgs": "rosgraph_msgs",
    "xacro": "xacro",
}
OPTIONAL = {"threadpoolctl"}  # no rosdep key: an accelerator the core uses when present


def depends(package_xml: Path, *tags: str) -> set[str]:
    root = ET.parse(package_xml).getroot()
    return {e.text.strip() for tag in tags for e in root.iter(tag) if e.text}


def imported_modules(*folders: Path) -> set[str]:
    """Top-level modules imported anywhere in the .py files of ``folders``."""
    found: set[str] = set()
    for folder in folders:
        for path in folder.rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    found |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"poe_calibration", "__future__"}


def test_exec_depends_are_exactly_what_the_package_imports() -> None:
    declared = {KEY_MODULES.get(k, k) for k in depends(ROOT / "package.xml", "exec_depend",
                                                       "depend")}
    used = imported_modules(ROOT / "poe_calibration", ROOT / "launch")
    assert used - declared == OPTIONAL, "imported but not declared in package.xml"
    assert declared - used == set(), "declared in package.xml but never imported"


def test_test_depends_are_used_by_the_tests() -> None:
    keys = depends(ROOT / "package.xml", "test_depend")
    used = imported_modules(ROOT / "test")
    for key in keys:
        if key.startswith("ros2"):  # the ros2 command's verbs, run as processes
            assert (ROOT / "test" / "test_ros2_cli.py").is_file()
        else:
            assert KEY_MODULES[key] in used, key


def test_params_file_lists_every_parameter_with_its_default() -> None:
    text = yaml.safe_load((ROOT / "config" / "calibration.params.yaml").read_text())
    values = text["/**/poe_calibration"]["ros__parameters"]  # any namespace
    assert list(values) == list(PARAMETERS)  # the same names, in the table's order
    for name, spec in PARAMETERS.items():
        assert values[name] == spec.default and type(values[name]) is type(spec.default), name


def test_setup_installs_launch_files_and_the_params_file(monkeypatch) -> None:
    """What setup.py hands setuptools (read by running it with setup() recording)."""
    import runpy

    import setuptools

    given: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: given.update(kw))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / "setup.py"))
    files = dict(given["data_files"])
    assert sorted(files["share/poe_calibration/launch"]) == [
        "launch/calibration.launch.py", "launch/demo.launch.py", "launch/session.launch.py"]
    assert "config/calibration.params.yaml" in files["share/poe_calibration/config"]
    scripts = given["entry_points"]["console_scripts"]
    assert {s.split(" = ")[0] for s in scripts} == {"poe-calibrate", "calibration_node",
                                                    "sim_robot"}
    assert "pytest" in given["extras_require"]["test"]  # colcon test runs pytest


@pytest.mark.skipif(shutil.which("rosdep") is None and not
                    (Path(sys.executable).parent / "rosdep").exists(),
                    reason="rosdep is not installed (pip install rosdep)")
@pytest.mark.skipif(not ROSDISTRO.is_dir(), reason=f"no rosdep database at {ROSDISTRO}")
def test_every_key_resolves_for_jazzy_on_noble(tmp_path: Path) -> None:
    tool = shutil.which("rosdep") or str(Path(sys.executable).parent / "rosdep")
    sources = tmp_path / "sources"
    sources.mkdir()
    (sources / "20-local.list").write_text(
        f"yaml file://{ROSDISTRO}/rosdep/base.yaml\nyaml file://{ROSDISTRO}/rosdep/python.yaml\n")
    shutil.copytree(ROSDISTRO / "jazzy", tmp_path / "jazzy")
    (tmp_path / "index.yaml").write_text(yaml.safe_dump({
        "type": "index", "version": 4, "distributions": {"jazzy": {
            "distribution": ["jazzy/distribution.yaml"], "distribution_status": "active",
            "distribution_type": "ros2", "python_version": 3}}}))
    env = dict(os.environ, ROSDEP_SOURCE_PATH=str(sources), ROS_HOME=str(tmp_path / "home"),
               ROSDISTRO_INDEX_URL=f"file://{tmp_path / 'index.yaml'}", ROS_PYTHON_VERSION="3")
    for name in ("AMENT_PREFIX_PATH", "ROS_PACKAGE_PATH", "COLCON_PREFIX_PATH"):
        env.pop(name, None)  # what this machine has installed must not matter

    def rosdep(*args: str) -> str:
        run = subprocess.run([tool, *args], env=env, capture_output=True, text=True,
                             timeout=300)
        assert run.returncode == 0, f"rosdep {' '.join(args)}:\n{run.stdout}{run.stderr}"
        return run.stdout + run.stderr

    rosdep("update", "--rosdistro", "jazzy")
    where = ("--from-paths", str(ROOT), str(MSG_PKG), "--ignore-src")
    keys = rosdep("keys", *where).split()
    declared = (depends(ROOT / "package.xml", "exec_depend", "depend", "test_depend")
                | depends(MSG_PKG / "package.xml", "depend", "exec_depend", "buildtool_depend"))
    assert set(keys) == declared - {"poe_calibration_msgs"}  # a package of the workspace
    resolved = rosdep("resolve", *keys, "--rosdistro", "jazzy", "--os", "ubuntu:noble")
    assert "ERROR" not in resolved and "rosbags" in resolved, resolved
    out = rosdep("install", "--simulate", *where, "--rosdistro", "jazzy", "--os",
                 "ubuntu:noble", "-y")
    assert "ERROR" not in out and "Cannot locate" not in out, out


def test_the_node_names_the_core_methods_weightings_and_noise() -> None:
    """The node's parameters take the core's choices and defaults, one definition."""
    from poe_calibration.core.choice import options
    from poe_calibration.core.fit import spec
    from poe_calibration.core.measurement import noise
    from poe_calibration.ros import parameters

    assert parameters.METHODS == options.METHOD_CHOICES
    assert parameters.WEIGHTINGS == spec.WEIGHTINGS
    assert parameters.NOISE_MODES == noise.NOISE_MODES
    assert parameters.NOISE_FRAMES == spec.NOISE_FRAME_CHOICES
    for name in ("method", "weighting", "noise"):
        assert parameters.PARAMETERS[name].default == getattr(options.DEFAULTS, name), name
