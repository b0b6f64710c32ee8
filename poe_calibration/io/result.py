"""RESULT.yaml: the calibrated model plus a ``calibration`` section.

One writer for the CLI, the node and the bag replay, so that a result means the same
wherever it was made. The file loads back as a MODEL.yaml.

A result is in the measurement frame (the tracker's), the nominal in the robot's base
frame. Given the nominal, the writer records how the two frames relate
(``calibration.base_alignment``: the rigid X, Y that best map the nominal's forward
kinematics onto the calibrated one, :func:`~poe_calibration.core.measurement.frames.align_models`),
beside ``calibration.frames`` (the measurement ← base transform estimated before the
fit, ``--estimate-frames``). :func:`in_base_frame` reads both back for the exports: a
result is re-expressed in the base frame with ``frames.base``, written as it is when
its frame is the nominal's base frame to within BASE_SHIFT_LIMIT_M and
BASE_TURN_LIMIT_RAD, and refused otherwise (a tracker-frame result written as
base_link puts the robot where the tracker stands).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from poe_calibration.core.choice.result import Result, compliance_decision
from poe_calibration.core.fit.spec import Fit
from poe_calibration.core.model.model import Model, identifiable_dimension
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ConfigError, ModelError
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
                extra: dict[str, Any] | None = None, nominal: Model | None = None) -> None:
    """Write RESULT.yaml (a valid MODEL.yaml with a ``calibration`` section); with the
    ``nominal`` (in the robot's base frame, as read) also ``base_alignment``."""
    section = calibration_section(result, source=source, extra=extra)
    if nominal is not None:
        section["base_alignment"] = base_alignment_section(nominal, result.model)
    save_model(path, result.model, section,
               header=f"Calibrated by poe_calibration ({section['fitted']}, "
                      f"{result.weighting}).")


def base_alignment_section(nominal: Model, model: Model) -> dict[str, Any]:
    """``calibration.base_alignment``: where the nominal's base frame lies in the
    result's frame (``base``, 4x4, model unit), the tool-side frame of the same fit, how
    far that base is, and what no rigid change of frames explains."""
    from poe_calibration.core.measurement.frames import align_models

    fit = align_models(nominal, model)
    shift, turn = fit.offset()
    unit = model.length_unit
    return {"base": fit.base.tolist(), "tool": fit.tool.tolist(),
            "base_shift": shift, "base_turn_deg": float(np.degrees(turn)),
            "residual_rms_position": fit.residual, "poses": fit.poses, "unit": unit,
            "note": "g_result(theta) ~ base * g_nominal(theta) * tool over seeded poses "
                    "within the joint limits: base is the nominal's base frame in the "
                    "result's (measurement) frame; convert checks it before writing a "
                    "result as base_link"}


def in_base_frame(model: Model, source: str, *, as_is: bool = False,
                  force_option: str = "--measurement-is-base"
                  ) -> tuple[Model, np.ndarray | None, list[str]]:
    """``model`` in the robot's base frame, the measurement ← base transform taken out
    (None: none was), and notes for the user.

    A model without a ``calibration`` section (a nominal, a URDF, a DH table) is in its
    base frame already. A RESULT.yaml with ``calibration.frames.base`` is re-expressed
    with it. Without one it is written as it is when ``base_alignment`` puts the
    nominal's base within BASE_SHIFT_LIMIT_M and BASE_TURN_LIMIT_RAD of its frame, or
    when ``as_is`` (the user's word that the measurement frame is the base frame).

    Raises:
        ConfigError: a result whose frame is not the base frame (or that does not say),
            with no estimated frame, naming ``force_option``.
        ModelError: a malformed ``frames`` or ``base_alignment`` field.
    """
    from poe_calibration.core.measurement.frames import (
        BASE_SHIFT_LIMIT_M,
        BASE_TURN_LIMIT_RAD,
        express_in,
    )

    cal = model.extra.get("calibration")
    if not isinstance(cal, dict):
        return model, None, []
    frames, aligned = cal.get("frames"), cal.get("base_alignment")
    if frames is not None and not isinstance(frames, dict):
        raise ModelError("field calibration.frames: expected a mapping {base, tool}",
                         source=source)
    if aligned is not None and not isinstance(aligned, dict):
        raise ModelError("field calibration.base_alignment: expected a mapping", source=source)
    limit_m, unit = BASE_SHIFT_LIMIT_M / model.metres_per_unit, model.length_unit
    limits = f"{limit_m:g} {unit} or {np.degrees(BASE_TURN_LIMIT_RAD):g} deg"
    if frames is not None and frames.get("base") is not None:
        base = se3.checked_rigid(frames["base"], "field calibration.frames.base", source)
        notes = []
        if aligned is not None and aligned.get("base") is not None:
            rest = se3.inverse(base) @ se3.checked_rigid(aligned["base"],
                                               "calibration.base_alignment.base", source)
            shift = float(np.linalg.norm(rest[:3, 3]))
            turn = float(se3.rotation_angle(rest[:3, :3]))
            if shift > limit_m or turn > BASE_TURN_LIMIT_RAD:
                notes.append(f"{source}: in the base frame of its estimated transform, the "
                             f"calibrated base still lies {shift:.4g} {unit} and "
                             f"{np.degrees(turn):.3g} deg from the nominal's (more than "
                             f"{limits}): the fit moved the whole robot; check the result")
        return express_in(model, base), base, notes
    if as_is:
        return model, None, [f"{source}: written in its measurement frame as the robot's "
                                    f"base frame ({force_option})"]
    fix = (f"calibrate with --estimate-frames (the result then carries the measurement<-base "
           f"transform, calibration.frames.base, and every export is re-expressed in the "
           f"base frame with it), or pass {force_option} if the measurement frame is the "
           "robot's base frame")
    if aligned is None or aligned.get("base") is None:
        raise ConfigError(
            "this result does not say where the robot's base frame is: it has no estimated "
            "measurement<-base transform (calibration.frames.base) and no "
            "calibration.base_alignment to check its frame against the nominal's (an older "
            f"RESULT.yaml?); written as it is, base_link would be the measurement frame: "
            f"{fix}", source=source)
    x = se3.checked_rigid(aligned["base"], "field calibration.base_alignment.base", source)
    shift = float(np.linalg.norm(x[:3, 3]))
    turn = float(np.degrees(se3.rotation_angle(x[:3, :3])))
    if shift * model.metres_per_unit > BASE_SHIFT_LIMIT_M or np.radians(
            turn) > BASE_TURN_LIMIT_RAD:
        raise ConfigError(
            f"this result is in its measurement frame, where the nominal's base frame lies "
            f"{shift:.4g} {unit} and {turn:.3g} deg away (calibration.base_alignment; more "
            f"than {limits}), and it has no estimated measurement<-base transform "
            f"(calibration.frames.base): written as it is, base_link would be the "
            f"measurement frame's origin: {fix}", source=source)
    return model, None, []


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
