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


# The core's subpackages from the ground up: each may import those before it (and the
# loose modules beside them), never one after it: the README's "How the code is laid out".
CORE_ORDER = ("spatial", "model", "measurement", "fit", "choice", "analysis", "planning")
CORE_LOOSE = {"errors", "blas", "compat"}  # beside the subpackages, used by all
MAX_LINES = 500


def core_imports() -> list[tuple[str, str, bool]]:
    """(importing module, imported module, at the module's top level outside
    ``if TYPE_CHECKING:``) for every import of a core module by a core module."""
    out = []
    for path in (PACKAGE / "core").rglob("*.py"):
        name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        tree = ast.parse(path.read_text(), str(path))
        top = {id(n) for n in tree.body if isinstance(n, ast.ImportFrom | ast.Import)}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for target in targets:
                if target.startswith("poe_calibration.core.") and (
                        PACKAGE.parent / (target.replace(".", "/") + ".py")).is_file():
                    out.append((name, target, id(node) in top))
    return out


def _part(module: str) -> str:
    """``poe_calibration.core.fit.solver`` -> ``fit``; a loose module -> its name."""
    return module.split(".")[2]


def test_core_subpackages_import_only_those_below_them() -> None:
    rank = {part: i for i, part in enumerate(CORE_ORDER)}
    wrong = sorted({(a, b) for a, b, _ in core_imports()
                    if _part(b) not in CORE_LOOSE and _part(a) in rank
                    and rank[_part(b)] > rank[_part(a)]})
    assert not wrong, f"core subpackages importing one above them: {wrong}"
    loose = sorted({(a, b) for a, b, _ in core_imports()
                    if _part(a) in CORE_LOOSE and _part(b) not in CORE_LOOSE})
    assert not loose, f"errors, blas and compat import the subpackages: {loose}"
    found = {p.name for p in (PACKAGE / "core").iterdir() if p.is_dir()
             and (p / "__init__.py").is_file()}
    assert found == set(CORE_ORDER)  # every subpackage has its place in the order


def test_no_import_cycle_inside_core() -> None:
    """The modules' top-level imports (what runs when a module loads) form no cycle."""
    graph: dict[str, set[str]] = {}
    for a, b, top in core_imports():
        if top and a != b:
            graph.setdefault(a, set()).add(b)
    done: set[str] = set()

    def visit(node: str, path: tuple[str, ...]) -> None:
        assert node not in path, f"import cycle: {' -> '.join((*path, node))}"
        if node in done:
            return
        for nxt in graph.get(node, ()):
            visit(nxt, (*path, node))
        done.add(node)

    for node in list(graph):
        visit(node, ())
    assert len(done) > 30  # the scan saw the core


def test_no_module_is_over_five_hundred_lines() -> None:
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long
