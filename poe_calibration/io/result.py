"""RESULT.yaml: the calibrated model plus a ``calibration`` section.

One writer for the CLI, the node and the bag replay, so that a result means the same
wherever it was made. The file loads back as a MODEL.yaml.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from poe_calibration.core.choice.result import Result, compliance_decision
from poe_calibration.core.fit.spec import Fit
from poe_calibration.core.model.model import identifiable_dimension
from poe_calibration.io.model_yaml import save_model

if TYPE_CHECKING:
    from poe_calibration.session.replay import ReplayOutcome


def calibration_section(result: Fit, *, source: str = "",
                        extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``calibration`` mapping: how the model was identified and how well it fits
    (of a calibration's result, or of one fit: ``core.fit.fit``)."""
    if not isinstance(result, Result):
        result = Result.of(result, fitted=result.method, samples_given=result.samples_used)
    unit = result.model.length_unit
    section: dict[str, Any] = {
        "fitted": result.fitted or result.method,
        "method": result.method,
        "weighting": result.weighting,
        "samples_used": result.samples_used,
        "parameters": result.parameters,
        "rank": result.rank,
        "rank_threshold": result.rank_threshold,
        "identifiable_dimension": _dimension(result),
        "iterations": result.iterations,
        "converged": result.converged,
        "stop_reason": result.reason,
        "constraint_violation": result.constraint_violation,
        "noise": _noise(result),
        "residuals": {
            "unit": f"position {unit}, orientation rad",
            "before": _stats(result.before),
            "after": _stats(result.after),
        },
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    if result.prior is not None:
        section["prior"] = {"length": result.prior[0], "angle": result.prior[1],
                            "unit": f"{unit}, rad"}
    section["compliance"] = compliance_decision(result)
    if result.choice is not None and result.choice.compared:
        section["model_choice"] = result.choice.as_dict()
    section |= _set_aside(result)
    if result.frames is not None:
        section["frames"] = {"base": result.frames.base.tolist(),
                             "tool": result.frames.tool.tolist(),
                             "note": "nominal model moved to X g(theta) Y before identifying "
                                     "(base: X, measurement <- base; tool: Y)"}
    section["warnings"] = list(result.warnings)
    if result.check_targets:
        section["check_targets"] = {
            "targets": list(result.check_targets),
            "note": "never measured: moved with the rigid part of the fitted change of the "
                    "measured targets (core.measurement.check_targets); check the calibration "
                    "on them"}
    if source:
        section["samples"] = source
    if extra:
        section |= extra
    return section


def _set_aside(result: Result) -> dict[str, Any]:
    """The samples the fit left out: repeated ones and outliers (sample numbers count
    from 1 in the samples as given)."""
    out: dict[str, Any] = {"samples_given": result.samples_given or result.samples_used}
    out["outliers"] = [{"sample": o.index + 1, "reason": o.reason,
                        "position_error": o.position_error,
                        "orientation_error": _num(o.orientation_error)}
                       for o in result.outliers]
    if result.duplicates:
        out["duplicates"] = [{"sample": d.index + 1, "repeats": d.first + 1}
                             for d in result.duplicates]
    return out


def _noise(result: Result) -> dict[str, Any]:
    """The noise the fit was whitened with: estimated (auto) or as stated (fixed), its
    frame and why, the refits, and the χ² of the final fit."""
    unit = result.model.length_unit
    if result.noise is None:
        return {"sigma_position": _num(result.sigma_position),
                "sigma_orientation": _num(result.sigma_orientation), "unit": f"{unit}, rad"}
    est = result.noise
    if result.position_only:  # the measured targets' sigmas (check targets have none)
        keep = [i for i, t in enumerate(result.model.targets)
                if t.name not in result.check_targets]
        names = tuple(result.model.targets[i].name for i in keep)
        est = replace(est, noise=replace(est.noise, position=np.atleast_2d(
            est.noise.position)[keep]))
        return {"sigma_position_rms": result.sigma_position, **est.to_dict(names, unit)}
    return {"sigma_position_rms": result.sigma_position,
            "sigma_orientation_rms": result.sigma_orientation, **est.to_dict((), unit)}


def _dimension(result: Result) -> int:
    """4r + 2t + 6 (+ ratios, pitches); 4r + 2t + 3K for K measured targets."""
    if not result.position_only:
        return identifiable_dimension(result.model)
    return (identifiable_dimension(result.model, points=True)
            - 3 * len(result.check_targets))


def _num(x: float) -> float | None:
    return None if x != x else float(x)


def _stats(stats: Any) -> dict[str, float | None]:
    """Residual statistics; orientation is None (not measured) for target positions."""
    def num(x: float) -> float | None:
        return None if x != x else float(x)
    return {"rms_position": num(stats.rms_position), "rms_orientation": num(stats.rms_orientation),
            "max_position": num(stats.max_position),
            "max_orientation": num(stats.max_orientation)}


def save_result(path: str | Path, result: Fit, *, source: str = "",
                extra: dict[str, Any] | None = None) -> None:
    """Write RESULT.yaml (a valid MODEL.yaml with a ``calibration`` section)."""
    section = calibration_section(result, source=source, extra=extra)
    save_model(path, result.model, section,
               header=f"Calibrated by poe_calibration ({section['fitted']}, "
                      f"{result.weighting}).")


def replay_section(outcome: ReplayOutcome) -> dict[str, Any]:
    """The ``replay`` entry of RESULT.yaml's calibration section."""
    stats, cfg = outcome.stats, outcome.config
    return {
        "bag": str(outcome.info.path),
        "joint_topic": outcome.joint_topic,
        "pose_topic": outcome.pose_topic,
        "messages": stats.messages,
        "samples_captured": stats.captured,
        "dwells_without_sample": len(stats.missed_dwells),
        "rejected_messages": {k: v for k, v in stats.rejected.items() if v},
        "time_offset": stats.time_offset,
        "time_offset_estimated": stats.time_offset_estimated,
        "session": {name: getattr(cfg, name) for name in cfg.__dataclass_fields__},
    }
