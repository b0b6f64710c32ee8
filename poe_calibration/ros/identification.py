"""What ``~/identify`` does with the buffered samples, in the node's settings (no ROS).

Move the nominal model onto closed-form estimated frames when asked (AX = YB,
:mod:`poe_calibration.core.measurement.frames`), identify
(:func:`poe_calibration.core.fit.identify.identify` with the node's method, weighting and
noise), and write RESULT.yaml atomically beside the sample log: the same core fit and
the same RESULT.yaml as ``poe-calibrate calibrate`` and the replay.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from poe_calibration.errors import InsufficientDataError, PoeCalibrationError

if TYPE_CHECKING:
    from poe_calibration.core.fit.identify import Method, Options, Result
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


def options(method: str, settings: Settings, metres_per_unit: float) -> Options:
    """The fit's options from the node's parameters (noise in SI to the model's unit;
    ``check_samples`` false turns the fit's own scale check off too)."""
    from poe_calibration.core.fit.identify import Options

    # the node checks a method against METHODS before asking (Options checks it again)
    return Options(method=cast("Method", method), weighting=settings.weighting,
                   noise=settings.noise, noise_frame=settings.noise_frame or None,
                   sigma_position=settings.sigma_position / metres_per_unit or None,
                   sigma_orientation=settings.sigma_orientation or None,
                   check_scale=settings.check_samples)


def start_model(model: Model, samples: Samples, opt: Options, estimate: bool,
                info: Callable[[str], None]) -> Model:
    """The nominal model, moved onto the estimated frames when ``estimate`` is set (full
    poses: AX = YB; target positions: point-set registration, ``core.measurement.frames``)."""
    if not estimate:
        return model
    from poe_calibration.core.measurement.frames import apply_frames, estimate_frames

    est = estimate_frames(model, samples, sigma_position=opt.sigma_position,
                          sigma_orientation=opt.sigma_orientation)
    scale = model.metres_per_unit
    info(f"frames estimated: tracker<-base moved {np.linalg.norm(est.base[:3, 3]) * scale:.4g}"
         f" m; residual RMS {est.before.rms_position * scale * 1e3:.4g} -> "
         f"{est.after.rms_position * scale * 1e3:.4g} mm")
    return apply_frames(model, est)


def identify_samples(model: Model, samples: Samples, method: str, settings: Settings,
                     result_path: Path, source: str,
                     info: Callable[[str], None], compliance: str = "") -> Outcome:
    """Identify ``model`` from ``samples`` and write ``result_path`` on success; the
    compliance mode is ``compliance``, else the node's, else the model file's, else auto."""
    from dataclasses import replace

    from poe_calibration.core.analysis.diagnosis import fit_warnings
    from poe_calibration.core.fit.identify import identify
    from poe_calibration.core.measurement import sanity

    opt = replace(options(method, settings, model.metres_per_unit),
                  compliance=compliance or settings.compliance or model.compliance_mode
                  or "auto")
    started = time.monotonic()
    if settings.check_samples:  # the count is the node's own (min_samples, checked first)
        try:
            sanity.check_samples(model, samples, sigma_orientation=opt.sigma_orientation,
                                 count=False, frames=not settings.estimate_frames)
        except PoeCalibrationError as exc:
            return Outcome(False, f"refused: {exc} (node: check_samples:=false)")
    try:
        result = identify(start_model(model, samples, opt, settings.estimate_frames, info),
                          samples, opt)
    except InsufficientDataError as exc:
        return Outcome(False, f"{exc} ({max(exc.needed - exc.have, 1)} more samples needed)")
    except PoeCalibrationError as exc:
        return Outcome(False, f"identification failed: {exc}")
    warnings = fit_warnings(model, samples, result, opt)
    text = summary(result, model.metres_per_unit, time.monotonic() - started)
    if result.method_choice is not None:
        info(f"method (auto): {result.method_choice.reason}")
    if result.compliance is not None:
        info(f"compliance (auto): {result.compliance.reason}")
    text += "".join(f"; warning: {w}" for w in warnings)
    if not result.converged:
        return Outcome(False, f"did not converge ({result.reason}): {text}", result)
    try:
        write_result(result_path, result, source, warnings)
    except OSError as exc:
        return Outcome(False, f"identified but {result_path} not written: {exc}", result)
    return Outcome(True, f"{text}; written to {result_path}", result)


def summary(result: Result, metres_per_unit: float, seconds: float) -> str:
    """One line: method, samples, rank, iterations, RMS before and after (mm, rad)."""
    mm = metres_per_unit * 1e3
    return (f"{result.method}: {result.samples_used} samples, rank {result.rank}/"
            f"{result.parameters}, {result.iterations} iterations, RMS position "
            f"{result.before.rms_position * mm:.4g} -> {result.after.rms_position * mm:.4g} "
            f"mm, orientation {result.before.rms_orientation:.3g} -> "
            f"{result.after.rms_orientation:.3g} rad, {seconds:.2f} s")


def write_result(path: Path, result: Result, source: str,
                 warnings: list[str] | None = None) -> None:
    """RESULT.yaml, whole or not at all (``io.atomic``: readers never see half, a crash
    leaves the previous one); ``warnings`` (core.analysis.diagnosis) go into its
    calibration section."""
    from poe_calibration.io.result import save_result

    save_result(path, result, source=source, extra={"warnings": list(warnings or [])})
