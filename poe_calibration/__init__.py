"""poe_calibration: kinematic calibration of serial robots by the POE Adjoint-error method.

Layers (see README, "Architecture" and "Python API"): ``core`` (pure numpy/scipy maths),
``session`` (streams to samples), ``io`` (files, bags, reports), ``ros`` (nodes),
``cli``; the errors of every layer: :mod:`poe_calibration.errors`.

``__version__`` comes from the one version source, package.xml: the installed
distribution's metadata (setup.py reads package.xml), else package.xml beside the
package in a source tree. It is looked up on first use, so that importing the package
costs nothing.
"""

from __future__ import annotations

from typing import Any

__all__ = ["__version__"]


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(__name__)
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        import xml.etree.ElementTree as ET
        from pathlib import Path

        manifest = Path(__file__).resolve().parents[1] / "package.xml"
        return ET.parse(manifest).findtext("version", default="0+unknown").strip()


def __getattr__(name: str) -> Any:
    if name == "__version__":
        value = _version()
        globals()["__version__"] = value  # computed once
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
