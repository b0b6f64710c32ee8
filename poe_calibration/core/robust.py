"""Robust fits: Huber or Cauchy losses by iteratively reweighted least squares, and
outlier detection with a refit without them.

Each sample's whitened residual e (6 rows) has norm ρ = |e|; under the stated noise
ρ² follows χ²(6). A loss replaces ρ² by 2·L(ρ), which IRLS realises with weights
w = L'(ρ)/ρ: Huber keeps w = 1 up to ``scale`` and w = scale/ρ beyond, Cauchy
w = 1/(1 + (ρ/scale)²). The default scale, √χ²₆(0.99) ≈ 4.1, leaves clean samples
untouched. An outlier is a sample whose ρ² exceeds the χ²(6) quantile at α/m
(Bonferroni over the m samples) after the (robust) fit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from poe_calibration.core.compat import rotation_from_matrix
from poe_calibration.core.identify import Options, Result, identify, sample_residuals
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import Model
from poe_calibration.core.samples import Samples
from poe_calibration.errors import InsufficientDataError

Array = NDArray[np.float64]
LOSSES: tuple[str, ...] = ("linear", "huber", "cauchy")
DEFAULT_SCALE = float(np.sqrt(chi2.ppf(0.99, 6)))


def loss_weights(norms: Array, loss: str, scale: float = DEFAULT_SCALE) -> Array:
    """IRLS weights w(ρ) of a loss (1 for the linear loss)."""
    if loss == "huber":
        return np.minimum(1.0, scale / np.maximum(norms, 1e-300))
    if loss == "cauchy":
        return 1.0 / (1.0 + (norms / scale) ** 2)
    return np.ones_like(norms)


def _sigmas(opt: Options) -> dict[str, float | None]:
    return {"sigma_position": opt.sigma_position, "sigma_orientation": opt.sigma_orientation}


def robust_identify(model: Model, samples: Samples, options: Options | None = None,
                    loss: str = "huber", scale: float = DEFAULT_SCALE,
                    rounds: int = 8) -> Result:
    """Identification under ``loss`` by IRLS: refit with updated weights until they
    settle (max change < 1e-3) or ``rounds`` fits were made."""
    opt = options or Options()
    result = identify(model, samples, opt)
    if loss == "linear":
        return result
    weights = np.ones(len(samples))
    for _ in range(rounds):
        norms = sample_residuals(result.model, samples, opt.weighting, **_sigmas(opt))
        new = loss_weights(norms, loss, scale)
        if np.max(np.abs(new - weights)) < 1e-3:
            break
        weights = new
        result = identify(model, samples, opt, weights=weights)
    return result


@dataclass(frozen=True)
class Outlier:
    """A sample the fit does not explain."""

    index: int
    stamp: float
    position_error: float  # model length unit
    orientation_error: float  # rad
    whitened_norm: float
    threshold: float

    @property
    def reason(self) -> str:
        return (f"whitened residual {self.whitened_norm:.3g} above {self.threshold:.3g} "
                f"(chi-square 6 at alpha/m): position off by {self.position_error:.4g}, "
                f"orientation by {self.orientation_error:.3g} rad")


def find_outliers(model: Model, samples: Samples, options: Options | None = None,
                  alpha: float = 0.01) -> list[Outlier]:
    """Samples of ``samples`` that ``model`` (a fitted model) does not explain."""
    opt = options or Options()
    norms = sample_residuals(model, samples, opt.weighting, **_sigmas(opt))
    threshold = float(np.sqrt(chi2.ppf(1 - alpha / max(len(samples), 1), 6)))
    g = Chain.from_model(model).forward(samples.theta)
    dp = np.linalg.norm(samples.poses[:, :3, 3] - g[:, :3, 3], axis=1)
    rel = np.einsum("mji,mjk->mik", g[:, :3, :3], samples.poses[:, :3, :3])
    angle = rotation_from_matrix(rel).magnitude()
    return [Outlier(int(i), float(samples.stamps[i]), float(dp[i]), float(angle[i]),
                    float(norms[i]), threshold) for i in np.flatnonzero(norms > threshold)]


def fit_without_outliers(model: Model, samples: Samples, options: Options | None = None,
                         loss: str = "huber", alpha: float = 0.01,
                         rounds: int = 3) -> tuple[Result, list[Outlier]]:
    """Robust fit, drop the outliers it reveals, refit on the rest; repeat until none
    is left or ``rounds`` passes. Returns the final fit and every sample dropped
    (indices into ``samples``)."""
    opt = options or Options()
    keep = np.arange(len(samples))
    dropped: list[Outlier] = []
    result = robust_identify(model, samples, opt, loss)
    for _ in range(rounds):
        found = find_outliers(result.model, samples.subset(keep), opt, alpha)
        if not found:
            break
        dropped += [replace(o, index=int(keep[o.index])) for o in found]
        keep = np.delete(keep, [o.index for o in found])
        if 6 * len(keep) < result.parameters:
            raise InsufficientDataError(
                f"{len(dropped)} of {len(samples)} samples are outliers; too few remain",
                needed=-(-result.parameters // 6), have=len(keep))
        result = robust_identify(model, samples.subset(keep), opt, loss)
    return result, sorted(dropped, key=lambda o: o.index)
