"""Lazy re-exports for the layers' ``__init__`` modules (PEP 562), written once.

A layer's public names are its ``if TYPE_CHECKING:`` block of ``from ... import`` lines:
type checkers read those imports, and at run time :func:`lazy_exports` reads the same
block from the ``__init__``'s source, so ``__all__`` and the table of which submodule
holds which name come from that one list. Each name loads its submodule on first use, so
``import poe_calibration.core`` (which every submodule import runs) costs no numpy or
scipy until a name is asked for, and ``poe-calibrate --help`` stays light.
"""

from __future__ import annotations

import ast
import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


def declared_exports(init: Path) -> dict[str, str]:
    """name → submodule of the ``from M import N`` lines in the ``if TYPE_CHECKING:``
    block of ``init`` (an ``__init__.py``), in the order written."""
    tree = ast.parse(init.read_text(encoding="utf-8"), filename=str(init))
    blocks = [node for node in tree.body if isinstance(node, ast.If)
              and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"]
    if len(blocks) != 1:
        raise ImportError(f"{init}: expected one 'if TYPE_CHECKING:' block of exports, "
                          f"found {len(blocks)}")
    return {alias.asname or alias.name: node.module for node in blocks[0].body
            if isinstance(node, ast.ImportFrom) and node.module for alias in node.names}


def lazy_exports(package: str) -> tuple[Callable[[str], Any], Callable[[], list[str]],
                                        list[str]]:
    """The ``__getattr__``, ``__dir__`` and ``__all__`` of ``package``: every name its
    ``__init__`` imports under ``if TYPE_CHECKING:``, loaded from its submodule when
    first asked for."""
    module = sys.modules[package]
    where = declared_exports(Path(str(module.__file__)))

    def __getattr__(name: str) -> Any:
        source = where.get(name)
        if source is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(source), name)
        setattr(module, name, value)  # found directly from now on
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(module), *where})

    return __getattr__, __dir__, sorted(where)
