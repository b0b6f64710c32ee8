"""What ``~/identify`` does with the buffered samples, in the node's settings (no ROS).

Calibrate (:func:`poe_calibration.core.choice.identify.identify`, with the options the
node's parameters set and the core's defaults for the rest) and write RESULT.yaml
atomically beside the sample log: the same calibration and the same RESULT.yaml as
``poe-calibrate calibrate`` and the replay.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from poe_calibration.errors import InsufficientDataError, PoeCalibrationError, SampleError

if TYPE_CHECKING:
    from poe_calibration.core.choice.options import Options
    from poe_calibration.core.choice.result import Result
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Model
    from poe_calibration.ros.parameters import Settings


@dataclass(frozen=True)
class Outcome:
    """An identification's answer: ``result`` is set when one was computed (converged
    or not); ``success`` only when it converged and RESULT.yaml was written."""

    success: bool
    message: str
    result: Result | None = None


def options(method: str, settings: Settings, metres_per_unit: float,
            compliance: str = "") -> Options:
    """The calibration's options from the node's parameters (noise in SI to the model's
    unit; ``check_samples`` false turns every check off) and the core's defaults."""
    from poe_calibration.core.choice.options import Options

    return Options.with_set(
        method=method or None, weighting=settings.weighting, noise=settings.noise,
        noise_frame=settings.noise_frame or None,
        sigma_position=settings.sigma_position / metres_per_unit or None,
        sigma_orientation=settings.sigma_orientation or None,
        compliance=compliance or settings.compliance or None,
        estimate_frames=settings.estimate_frames, check_scale=settings.check_samples,
        check_orientation=settings.check_samples,
        allow_few_samples=not settings.check_samples)


def identify_samples(model: Model, samples: Samples, method: str, settings: Settings,
                     result_path: Path, source: str,
                     info: Callable[[str], None], compliance: str = "") -> Outcome:
    """Calibrate ``model`` from ``samples`` and write ``result_path`` on success; the
    compliance mode is ``compliance``, else the node's, else the model file's, else auto."""
    from poe_calibration.core.choice.identify import identify

    opt = options(method, settings, model.metres_per_unit, compliance)
    started = time.monotonic()
    try:
        result = identify(model, samples, opt)
    except InsufficientDataError as exc:
        return Outcome(False, f"{exc} ({max(exc.needed - exc.have, 1)} more samples needed)")
    except PoeCalibrationError as exc:
        prefix = "refused" if isinstance(exc, SampleError) else "identification failed"
        return Outcome(False, f"{prefix}: {exc}"
                       + (" (node: check_samples:=false)" if prefix == "refused" else ""))
    if result.frames is not None:
        scale = model.metres_per_unit
        est = result.frames
        info(f"frames estimated: tracker<-base moved "
             f"{np.linalg.norm(est.base[:3, 3]) * scale:.4g} m; residual RMS "
             f"{est.before.rms_position * scale * 1e3:.4g} -> "
             f"{est.after.rms_position * scale * 1e3:.4g} mm")
    warnings = list(result.warnings)
    text = summary(result, model.metres_per_unit, time.monotonic() - started)
    if result.choice is not None and result.choice.compared:
        info(f"model (auto): {result.choice.reason}")
    from poe_calibration.core.choice.result import compliance_decision

    decision = compliance_decision(result)
    if decision.get("reason") and decision["mode"] == "auto":
        info(f"compliance (auto): {decision['reason']}")
    for note in [*(f"left out: {d.reason}" for d in result.duplicates),
                 *(f"set aside sample {o.index + 1}: {o.reason}" for o in result.outliers)]:
        info(note)
    text += "".join(f"; warning: {w}" for w in warnings)
    if not result.converged:
        return Outcome(False, f"did not converge ({result.reason}): {text}", result)
    try:
        write_result(result_path, result, source, nominal=model)
    except OSError as exc:
        return Outcome(False, f"identified but {result_path} not written: {exc}", result)
    return Outcome(True, f"{text}; written to {result_path}", result)


def summary(result: Result, metres_per_unit: float, seconds: float) -> str:
    """One line: method, samples, rank, iterations, RMS before and after (mm, rad)."""
    mm = metres_per_unit * 1e3
    return (f"{result.fitted or result.method}: {result.samples_used} samples, rank "
            f"{result.rank}/"
            f"{result.parameters}, {result.iterations} iterations, RMS position "
            f"{result.before.rms_position * mm:.4g} -> {result.after.rms_position * mm:.4g} "
            f"mm, orientation {result.before.rms_orientation:.3g} -> "
            f"{result.after.rms_orientation:.3g} rad, {seconds:.2f} s")


def write_result(path: Path, result: Result, source: str,
                 nominal: Model | None = None) -> None:
    """RESULT.yaml, whole or not at all (``io.atomic``: readers never see half, a crash
    leaves the previous one); the result's warnings go into its calibration section, the
    ``nominal`` (base frame) gives its base_alignment."""
    from poe_calibration.io.result import save_result

    save_result(path, result, source=source, nominal=nominal)
