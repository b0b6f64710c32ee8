"""Sanity of the samples against the model before fitting: units and frames.

Identification linearises at the model (eq. 5), so it needs the samples in the model's
length unit and frame, near its predictions. Two mistakes pass silently otherwise and
give a confident, wrong model:

- a unit mistake (positions in m against a model in mm, or the reverse): the spread of
  the measured positions about their centroid, which does not depend on the frames, is
  then about 1000 (or 0.001) times the spread the model predicts;
- samples far from the model's frame (positions in another datum, or in other units
  where the spreads cannot tell): the model's residual is then far larger than the whole
  workspace (FAR times its diameter). A tracker metres and tens of degrees from the
  robot's base is not refused: identification converges from there, and
  ``core.frames`` gives it a closer start.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.constraints import chain_scale
from poe_calibration.core.errors import SampleError
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import LENGTH_UNITS, Model
from poe_calibration.core.samples import Samples

Array = NDArray[np.float64]
SCALE_LIMIT = 3.0  # spreads differing by more than this factor are refused
# ... when the model predicts a spread of at least this fraction of its own size (a
# handful of samples at nearly one pose spread by their noise, not by the robot)
MIN_SPREAD = 1e-3
FAR = 10.0  # a residual this many workspace diameters is refused
OFF = "if the data are right, turn this check off (check_scale=False, --no-scale-check)"


def predicted_positions(model: Model, samples: Samples) -> Array:
    """Where the model puts what was measured (tool origins or targets), (m, 3)."""
    chain = Chain.from_model(model)
    if samples.position_only:
        return chain.points(samples.theta, samples.target_index)[0]
    return chain.forward(samples.theta)[:, :3, 3]


def _spread(x: Array) -> float:
    """RMS distance of points from their centroid."""
    return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))


def scale_ratio(model: Model, samples: Samples) -> float:
    """Spread of the measured positions over the spread the model predicts (≈ 1), NaN
    when there are fewer than 3 samples or the predicted spread is too small to tell
    (below MIN_SPREAD of the model's size)."""
    if len(samples) < 3:
        return float("nan")
    predicted, measured = _spread(predicted_positions(model, samples)), _spread(
        samples.positions)
    if predicted <= MIN_SPREAD * chain_scale(Chain.from_model(model)) or measured <= 0:
        return float("nan")
    return measured / predicted


def unit_guess(model: Model, ratio: float) -> str:
    """The likely mistake behind a spread ratio, in words."""
    unit = model.length_unit
    for other, per in LENGTH_UNITS.items():
        factor = model.metres_per_unit / per  # measured numbers per model unit if in `other`
        if other != unit and abs(np.log10(ratio / factor)) < 0.3:
            return (f"the samples look like they are in {other} while the model is in "
                    f"{unit}: convert one to the other's unit")
    if abs(np.log10(ratio / 25.4)) < 0.2 or abs(np.log10(ratio * 25.4)) < 0.2:
        return "a factor near 25.4: inches against millimetres?"
    return "the samples and the model are not on the same scale (units, or another robot?)"


def check_scale(model: Model, samples: Samples, *, frames: bool = True) -> None:
    """Raise SampleError when the samples' scale (and, with ``frames``, their frame)
    cannot be the model's; see the module docstring."""
    if len(samples) < 3:
        return
    ratio = scale_ratio(model, samples)
    if np.isfinite(ratio) and not 1 / SCALE_LIMIT < ratio < SCALE_LIMIT:
        raise SampleError(
            f"the measured positions spread {ratio:.4g} times as far as the model "
            f"predicts ({_spread(samples.positions):.4g} vs "
            f"{_spread(predicted_positions(model, samples)):.4g} {model.length_unit} about "
            f"their centroids): {unit_guess(model, ratio)}; {OFF}")
    if not frames:
        return
    predicted = predicted_positions(model, samples)
    residual = float(np.sqrt(np.mean(np.sum((samples.positions - predicted) ** 2, axis=1))))
    size = max(2 * float(np.max(np.linalg.norm(predicted - predicted.mean(axis=0), axis=1))),
               chain_scale(Chain.from_model(model)))
    if residual > FAR * size:
        raise SampleError(
            f"the model's position residual ({residual:.4g} {model.length_unit} RMS) is "
            f"{residual / size:.3g} times the workspace ({size:.4g} {model.length_unit}): "
            "the samples are in another frame than the model (estimate the frames first: "
            "--estimate-frames, core.frames) or in other units; " + OFF)
