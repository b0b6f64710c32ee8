"""RESULT.yaml: the calibrated model plus a ``calibration`` section.

One writer for the CLI, the node and the bag replay, so that a result means the same
wherever it was made. The file loads back as a MODEL.yaml.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

from poe_calibration.core.identify import Result
from poe_calibration.core.model import identifiable_dimension
from poe_calibration.io.model_yaml import save_model


def calibration_section(result: Result, *, source: str = "",
                        extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``calibration`` mapping: how the model was identified and how well it fits."""
    unit = result.model.length_unit
    section: dict[str, Any] = {
        "method": result.method,
        "weighting": result.weighting,
        "samples_used": result.samples_used,
        "parameters": result.parameters,
        "rank": result.rank,
        "identifiable_dimension": identifiable_dimension(result.model),
        "iterations": result.iterations,
        "converged": result.converged,
        "stop_reason": result.reason,
        "constraint_violation": result.constraint_violation,
        "noise": {"sigma_position": result.sigma_position,
                  "sigma_orientation": result.sigma_orientation,
                  "unit": f"{unit}, rad"},
        "residuals": {
            "unit": f"position {unit}, orientation rad",
            "before": _stats(result.before),
            "after": _stats(result.after),
        },
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    if source:
        section["samples"] = source
    if extra:
        section |= extra
    return section


def _stats(stats: Any) -> dict[str, float | None]:
    """Residual statistics; orientation is None (not measured) for target positions."""
    def num(x: float) -> float | None:
        return None if x != x else float(x)
    return {"rms_position": num(stats.rms_position), "rms_orientation": num(stats.rms_orientation),
            "max_position": num(stats.max_position),
            "max_orientation": num(stats.max_orientation)}


def save_result(path: str | Path, result: Result, *, source: str = "",
                extra: dict[str, Any] | None = None) -> None:
    """Write RESULT.yaml (a valid MODEL.yaml with a ``calibration`` section)."""
    save_model(path, result.model, calibration_section(result, source=source, extra=extra),
               header=f"Calibrated by poe_calibration ({result.method}, {result.weighting}).")
