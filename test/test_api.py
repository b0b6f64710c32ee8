"""The declared API: __all__ of core, io and session, lazily loaded; py.typed; one
version; the README's "Python API" block runs as written."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import json
import os
import pkgutil
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import ROOT

import poe_calibration
from poe_calibration.core.analysis.metrics import evaluate
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv

PACKAGE = ROOT / "poe_calibration"
LAYERS = ("poe_calibration.core", "poe_calibration.io", "poe_calibration.session")


def run_python(code: str, cwd: Path | None = None) -> str:
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=cwd, env=os.environ | {"PYTHONWARNINGS": "ignore"}, timeout=300)
    assert run.returncode == 0, run.stderr
    return run.stdout


def type_checking_imports(init: Path) -> dict[str, str]:
    """name → module of the ``if TYPE_CHECKING:`` imports of an ``__init__``."""
    tree = ast.parse(init.read_text())
    block = next(node for node in tree.body if isinstance(node, ast.If)
                 and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
    return {alias.asname or alias.name: node.module for node in block.body
            if isinstance(node, ast.ImportFrom) and node.module for alias in node.names}


@pytest.mark.parametrize("layer", LAYERS)
def test_all_names_what_the_layer_exports_and_each_name_loads(layer: str) -> None:
    module = importlib.import_module(layer)
    names = module.__all__
    assert len(names) == len(set(names)) and names
    # one list: the imports the type checkers see are __all__ and what loads lazily
    table = type_checking_imports(Path(module.__file__))
    assert names == sorted(table), layer
    submodules = {m.name for m in pkgutil.iter_modules(module.__path__)}
    # a name that is also a submodule's would be shadowed once the submodule is imported
    assert not set(names) & submodules
    for name in names:
        value = getattr(module, name)
        assert getattr(importlib.import_module(table[name]), name) is value
        assert name in dir(module)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        module.nothing_here  # noqa: B018


def test_importing_the_layers_loads_no_numpy() -> None:
    out = run_python("import sys, json\n"
                     "import poe_calibration.core, poe_calibration.io, poe_calibration.session\n"
                     "print(json.dumps(sorted(sys.modules)))")
    modules = set(json.loads(out))
    assert not {m for m in modules if m.split(".")[0] in ("numpy", "scipy", "yaml",
                                                          "rosbags", "rclpy")}
    assert not {m for m in modules if m.startswith("poe_calibration.")} - {
        *LAYERS, "poe_calibration._exports"}


def test_the_package_is_typed_and_ships_the_marker() -> None:
    assert (PACKAGE / "py.typed").is_file()
    setup = ast.parse((ROOT / "setup.py").read_text())
    call = next(node for node in ast.walk(setup) if isinstance(node, ast.Call)
                and getattr(node.func, "id", "") == "setup")
    keywords = {k.arg: k.value for k in call.keywords}
    package_data = ast.literal_eval(ast.unparse(keywords["package_data"]).replace(
        "PACKAGE_NAME", "'poe_calibration'"))
    assert package_data == {"poe_calibration": ["py.typed"]}
    assert ast.literal_eval(keywords["zip_safe"]) is False  # PEP 561


def test_every_type_ignore_names_its_code_and_why() -> None:
    pragma = re.compile(r"#\s*type:\s*ignore(\[[a-z-]+(, *[a-z-]+)*\])?")
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = path.read_text().splitlines()
        for number, line in enumerate(lines, start=1):
            found = pragma.search(line)
            if not found:
                continue
            where = f"{path.relative_to(ROOT)}:{number}"
            assert found.group(1), f"{where}: a type: ignore without its error code"
            before = lines[number - 2].strip() if number > 1 else ""
            assert before.startswith("#"), f"{where}: say why in a comment above"


def test_one_version_package_xml() -> None:
    xml_version = ET.parse(ROOT / "package.xml").findtext("version").strip()
    assert re.fullmatch(r"\d+\.\d+\.\d+", xml_version)
    assert importlib.metadata.version("poe_calibration") == xml_version
    assert poe_calibration.__version__ == xml_version
    setup = subprocess.run([sys.executable, "setup.py", "--version"], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
    assert setup.stdout.strip().splitlines()[-1] == xml_version, setup.stderr
    cli = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "--version"],
                         capture_output=True, text=True, timeout=120)
    assert (cli.returncode, cli.stdout) == (0, f"poe-calibrate {xml_version}\n")


def readme_api_block() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("\n## Python API\n"):]
    section = section[:section.index("\n## ", 1)]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_readme_python_api_block_runs(tmp_path: Path) -> None:
    (tmp_path / "config").symlink_to(ROOT / "config")
    out = run_python(readme_api_block(), cwd=tmp_path)
    # the defaults choose the constrained fit on the strict robot (its relations hold)
    found = re.search(r"held-out max error ([\d.]+) -> ([\d.]+) mm \(constrained \(declared "
                      r"relations\), rank (\d+), converged: True\)", out)
    assert found, out
    before, after, rank = float(found[1]), float(found[2]), int(found[3])
    # the paper's 6-DoF robot: 4r + 2t + 6 = 30 minus the relations kept; the strict
    # truth is metres-scale off in places (hundreds of mm), the fit to tracker noise
    assert before > 100 and after < 0.3 and 0 < rank <= 30
    # RESULT.yaml is a model file: read back, it gives the printed held-out error
    nominal = load_model(ROOT / "config" / "paper_6dof" / "nominal.yaml")
    calibrated = load_model(tmp_path / "RESULT.yaml")
    assert calibrated.joint_names == nominal.joint_names
    held_out = read_samples_csv(tmp_path / "held_out.csv", nominal.joint_names,
                                length_unit="mm")
    assert len(held_out) == 200
    assert evaluate(calibrated, held_out).max_error == pytest.approx(after, abs=1e-4)
