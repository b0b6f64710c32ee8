"""Lazy re-exports for the layers' ``__init__`` modules (PEP 562).

A layer names what users may import in ``__all__``; each name loads its module on first
use, so ``import poe_calibration.core`` (which every submodule import runs) costs no
numpy or scipy until a name is asked for, and ``poe-calibrate --help`` stays light. Type
checkers see the same names through the ``__init__``'s ``if TYPE_CHECKING:`` imports.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, tuple[str, ...]]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` that load each name of
    ``exports`` (submodule → names) from its submodule when first asked for."""
    where = {name: f"{package}.{module}" for module, names in exports.items()
             for name in names}

    def __getattr__(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # found directly from now on
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *where})

    return __getattr__, __dir__
