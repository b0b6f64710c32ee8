"""Robust fits: Huber or Cauchy losses by iteratively reweighted least squares, and
outlier detection with a refit without them.

Each sample's whitened residual e has d rows, 6 for a pose and 3 for a target position,
and norm ρ = |e|; under the noise the fit was whitened with, ρ² follows χ²(d). A loss
replaces ρ² by 2·L(ρ), which IRLS realises with weights w = L'(ρ)/ρ: Huber keeps w = 1
up to ``scale`` and w = scale/ρ beyond, Cauchy w = 1/(1 + (ρ/scale)²). The default
scale, √χ²_d(0.99) (4.1 for poses, 3.4 for positions), leaves clean samples untouched.
With noise estimated from the residuals (``noise="auto"``) outliers would inflate it, so
between IRLS rounds the noise is rescaled robustly (the median ρ² against χ²_d's
median) before the weights are taken. An outlier is a sample whose ρ² exceeds the
χ²(d) quantile at α/m (Bonferroni over the m samples) after the (robust) fit.

Dropping more than ``max_fraction`` of the samples (default 20 %) is not cleaning but a
symptom, and is refused with the likely cause: a stated noise far too small, samples in
another frame, or in other units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import InsufficientDataError
from poe_calibration.core.fit.identify import (
    Options,
    Result,
    identify,
    needed_samples,
    sample_residuals,
    stated_noise,
)
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.measurement.sanity import scale_ratio
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
LOSSES: tuple[str, ...] = ("linear", "huber", "cauchy")
MAX_FRACTION = 0.2  # the most outliers dropped before it is an error


def rows_of(samples: Samples) -> int:
    """Rows of a sample's whitened residual: 3 for a target position, 6 for a pose."""
    return 3 if samples.position_only else 6


def _chi2() -> Any:
    """``scipy.stats.chi2``, imported here: scipy.stats is slow to import, and only
    robust fits and outlier tests need it."""
    from scipy.stats import chi2

    return chi2


def default_scale(rows: int = 6) -> float:
    """√χ²_d(0.99) (4.1 for poses, 3.4 for positions): the loss keeps every clean sample
    at full weight."""
    return float(np.sqrt(_chi2().ppf(0.99, rows)))


def loss_weights(norms: Array, loss: str, scale: float | None = None) -> Array:
    """IRLS weights w(ρ) of a loss (1 for the linear loss); ``scale`` defaults to
    ``default_scale()``, that of a pose."""
    scale = default_scale() if scale is None else scale
    if loss == "huber":
        return np.minimum(1.0, scale / np.maximum(norms, 1e-300))
    if loss == "cauchy":
        return 1.0 / (1.0 + (norms / scale) ** 2)
    return np.ones_like(norms)


def _noise(result: Result, model: Model, samples: Samples, opt: Options) -> noise_model.Noise:
    """The noise ``result`` was whitened with (the stated one if it has none)."""
    if result.noise is not None:
        return result.noise.noise
    return stated_noise(model, samples, opt.sigma_position, opt.sigma_orientation)


def _norms(result: Result, model: Model, samples: Samples, opt: Options) -> Array:
    return sample_residuals(result.model, samples, opt.weighting,
                            noise=_noise(result, model, samples, opt))


def _robust_rescale(norms: Array, rows: int) -> float:
    """Factor on the noise that brings the median ρ² to χ²_d's median (≥ 1: only an
    inflated estimate is corrected)."""
    if norms.size == 0:
        return 1.0
    return max(1.0, math.sqrt(float(np.median(norms ** 2)) / float(_chi2().median(rows))))


def robust_identify(model: Model, samples: Samples, options: Options | None = None,
                    loss: str = "huber", scale: float | None = None,
                    rounds: int = 8) -> Result:
    """Identification under ``loss`` by IRLS: refit with updated weights until they
    settle (max change < 1e-3) or ``rounds`` fits were made. ``scale`` defaults to
    √χ²_d(0.99) for d rows a sample."""
    opt = options or Options()
    result = identify(model, samples, opt)
    if loss == "linear":  # no scipy.stats for a plain fit
        return result
    rows = rows_of(samples)
    scale = default_scale(rows) if scale is None else scale
    weights = np.ones(len(samples))
    for _ in range(rounds):
        nz = _noise(result, model, samples, opt)
        norms = _norms(result, model, samples, opt)
        if opt.noise == "auto":
            factor = _robust_rescale(norms, rows)
            norms = norms / factor
            nz = nz.scaled(factor, covariance=samples.covariance is not None)
        new = loss_weights(norms, loss, scale)
        if np.max(np.abs(new - weights)) < 1e-3:
            break
        weights = new
        result = identify(model, samples, opt, weights=weights, noise=nz)
    return result


@dataclass(frozen=True)
class Outlier:
    """A sample the fit does not explain."""

    index: int
    stamp: float
    position_error: float  # model length unit
    orientation_error: float  # rad; NaN for a target position
    whitened_norm: float
    threshold: float
    rows: int = 6  # degrees of freedom of the test: 6 a pose, 3 a target position
    unit: str = ""  # the model's length unit

    @property
    def reason(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        what = (f"position off by {self.position_error:.4g}{unit}" if self.rows == 3 else
                f"position off by {self.position_error:.4g}{unit}, orientation by "
                f"{self.orientation_error:.3g} rad")
        return (f"whitened residual {self.whitened_norm:.3g} above {self.threshold:.3g} "
                f"(chi-square {self.rows} at alpha/m): {what}")


def find_outliers(model: Model, samples: Samples, options: Options | None = None,
                  alpha: float = 0.01, noise: noise_model.Noise | None = None) -> list[Outlier]:
    """Samples of ``samples`` that ``model`` (a fitted model) does not explain, tested
    with the noise the fit was whitened with (``noise``, e.g. ``result.noise.noise``;
    default the stated one)."""
    opt = options or Options()
    rows = rows_of(samples)
    norms = sample_residuals(model, samples, opt.weighting, opt.sigma_position,
                             opt.sigma_orientation, noise=noise)
    threshold = float(np.sqrt(_chi2().ppf(1 - alpha / max(len(samples), 1), rows)))
    chain = Chain.from_model(model)
    if samples.position_only:
        x = chain.points(samples.theta, samples.target_index)[0]
        dp, angle = np.linalg.norm(samples.positions - x, axis=1), np.full(len(samples),
                                                                          np.nan)
    else:
        g = chain.forward(samples.theta)
        dp = np.linalg.norm(samples.positions - g[:, :3, 3], axis=1)
        rel = np.einsum("mji,mjk->mik", g[:, :3, :3], samples.poses[:, :3, :3])
        angle = se3.rotation_angle(rel)
    return [Outlier(int(i), float(samples.stamps[i]), float(dp[i]), float(angle[i]),
                    float(norms[i]), threshold, rows, model.length_unit)
            for i in np.flatnonzero(norms > threshold)]


def likely_cause(model: Model, samples: Samples, result: Result) -> str:
    """Why a fit leaves many samples unexplained, the evidence first."""
    causes = []
    ratio = scale_ratio(model, samples)
    if np.isfinite(ratio) and not 0.5 < ratio < 2.0:
        causes.append(f"wrong units? the measured positions spread {ratio:.3g} times as far "
                      "as the model predicts")
    est = result.noise
    if est is not None and est.dof > 0 and est.mode == "fixed" and est.chi2 > 4.0 * est.dof:
        causes.append(f"sigma too small? the residuals are {math.sqrt(est.chi2 / est.dof):.3g} "
                      f"times the stated noise ({result.sigma_position:.3g} "
                      f"{model.length_unit}" + ("" if samples.position_only else
                                                f", {result.sigma_orientation:.3g} rad")
                      + "): estimate it (noise auto) or state a larger one")
    spread = float(np.sqrt(np.mean(np.var(samples.positions, axis=0)) * 3))
    if result.before.rms_position > 0.1 * spread:
        causes.append(f"wrong frame? the model was {result.before.rms_position:.4g} "
                      f"{model.length_unit} RMS from the samples before the fit, against a "
                      f"workspace of {spread:.4g}: estimate the frames first")
    causes.append("or the data are not from this robot and instrument setup (mixed files, "
                  "joint order, a moved instrument)")
    return "; ".join(causes)


def fit_without_outliers(model: Model, samples: Samples, options: Options | None = None,
                         loss: str = "huber", alpha: float = 0.01, rounds: int = 3,
                         max_fraction: float = MAX_FRACTION) -> tuple[Result, list[Outlier]]:
    """Robust fit, drop the outliers it reveals, refit on the rest; repeat until none
    is left or ``rounds`` passes. Returns the final fit and every sample dropped
    (indices into ``samples``). More than ``max_fraction`` of the samples dropped, or
    too few left for the parameters, is an InsufficientDataError naming the likely
    cause."""
    opt = options or Options()
    rows = rows_of(samples)
    keep = np.arange(len(samples))
    dropped: list[Outlier] = []
    result = robust_identify(model, samples, opt, loss)
    for _ in range(rounds):
        found = find_outliers(result.model, samples.subset(keep), opt, alpha,
                              noise=_noise(result, model, samples.subset(keep), opt))
        if not found:
            break
        dropped += [replace(o, index=int(keep[o.index])) for o in found]
        keep = np.delete(keep, [o.index for o in found])
        if len(dropped) > max_fraction * len(samples) or rows * len(keep) < result.parameters:
            raise InsufficientDataError(
                f"{len(dropped)} of {len(samples)} samples are outliers (more than "
                f"{max_fraction:.0%} may not be dropped): the fit does not explain the data; "
                + likely_cause(model, samples, result),
                needed=needed_samples(result.parameters, rows), have=len(keep))
        result = robust_identify(model, samples.subset(keep), opt, loss)
    return result, sorted(dropped, key=lambda o: o.index)
