"""The layers import only downwards: core <- session <- io <- cli / ros.

Read from the source (every import statement, inside functions too), so a lazy import
that reaches up a layer fails here as much as a top-level one. The table is the
architecture a newcomer reads in the README's "How the code is laid out".
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "poe_calibration"
SHARED = {"errors", "_exports"}  # small modules any layer above core may use
ALLOWED = {
    "core": {"core", "_exports"},
    "session": {"core", "session"} | SHARED,
    "io": {"core", "session", "io"} | SHARED,
    "cli": {"core", "session", "io", "cli", "<package>"} | SHARED,
    "ros": {"core", "session", "io", "ros", "<package>"} | SHARED,
}
THIRD_PARTY = {  # what each layer may import beyond the standard library
    "core": {"numpy", "scipy", "threadpoolctl"},
    "session": {"numpy", "scipy"},
}


def imports(layer: str) -> dict[str, set[str]]:
    """Module name -> the files of ``layer`` that import it (absolute imports only)."""
    found: dict[str, set[str]] = {}
    for path in (PACKAGE / layer).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name, set()).add(path.name)
    return found


def package_part(module: str) -> str | None:
    """``poe_calibration.io.bags`` -> ``io``; the bare package -> ``<package>``."""
    if module == "poe_calibration":
        return "<package>"
    if module.startswith("poe_calibration."):
        return module.split(".")[1]
    return None


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below_it(layer: str) -> None:
    found = imports(layer)
    parts = {package_part(m): files for m, files in found.items() if package_part(m)}
    wrong = {part: sorted(files) for part, files in parts.items() if part not in ALLOWED[layer]}
    assert not wrong, f"poe_calibration/{layer} imports layers above it: {wrong}"
    assert layer in parts  # the scan saw the layer's own imports


@pytest.mark.parametrize("layer", sorted(THIRD_PARTY))
def test_the_core_and_session_are_pure_numpy_and_scipy(layer: str) -> None:
    modules = {m.split(".")[0] for m in imports(layer)}
    others = modules - set(sys.stdlib_module_names) - {"poe_calibration", "__future__"}
    assert others <= THIRD_PARTY[layer], others - THIRD_PARTY[layer]
    assert "numpy" in others  # the scan read the layer
