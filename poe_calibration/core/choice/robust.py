"""Samples a fit cannot explain, and robust losses.

**Outliers.** Each sample's whitened residual r has d rows (6 for a pose, 3 for a target
position). Fitted on it, the sample pulls the model toward itself: its residual has
covariance I − Hᵢᵢ, with Hᵢᵢ its d × d block of the hat matrix J (JᵀJ)⁻¹ Jᵀ of the
whitened Jacobian at the solution, so the studentized statistic tᵢ = rᵀ(I − Hᵢᵢ)⁻¹r
is χ²(d) under the noise, however much leverage the sample has (a plain |r|² is too
small exactly where few samples determine a parameter). The noise the fit was whitened
with may itself be inflated by outliers (estimated from the residuals), so tᵢ is taken
against a robust scale, the median of t over χ²(d)'s median. An outlier is a sample
whose scaled tᵢ exceeds both the χ²(d) quantile at α/m (Bonferroni over the m samples)
and ``GROSS``² times χ²(d)'s median: its studentized residual is more than GROSS times
the typical one. The second bound is what real data need: a model never fits a real
robot to the noise, and what it misses (a little sag, a gear's error) gives the
residuals tails that a Gaussian quantile alone would cut into, while a sample a fit
cannot explain (a target swapped, a pose mistyped, a reflector knocked) stands out by
far more.

Setting aside more than a few percent of the samples is not cleaning but a symptom,
refused with the likely cause (:func:`likely_cause`): a noise stated far too small,
samples in another frame, or in other units.

**Losses.** Huber or Cauchy, by iteratively reweighted least squares: a loss replaces
ρ² = |r|² by 2·L(ρ), which IRLS realises with weights w = L'(ρ)/ρ: Huber keeps w = 1 up to
``scale`` and w = scale/ρ beyond, Cauchy w = 1/(1 + (ρ/scale)²). The default scale,
√χ²_d(0.99) (4.1 for poses, 3.4 for positions), leaves clean samples untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.problem import linearised, sample_residuals
from poe_calibration.core.fit.spec import Fit, FitSpec
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.measurement.sanity import scale_ratio
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
LEVERAGE_FLOOR = 1e-3  # directions of I − Hᵢᵢ below this carry no test (the sample alone
# determines them)
GROSS = 5.0  # an outlier's studentized residual is more than this times the typical one


def rows_of(samples: Samples) -> int:
    """Rows of a sample's whitened residual: 3 for a target position, 6 for a pose."""
    return 3 if samples.position_only else 6


class _Chi2:
    """The χ² quantiles the tests need, from scipy.special (scipy.stats takes several
    times as long to import, and a plain calibration needs nothing else of it)."""

    @staticmethod
    def ppf(q: Any, df: Any) -> Any:
        from scipy.special import chdtri

        return chdtri(df, 1.0 - np.asarray(q, dtype=float))

    @staticmethod
    def median(df: Any) -> Any:
        return _Chi2.ppf(0.5, df)


def default_scale(rows: int = 6) -> float:
    """√χ²_d(0.99) (4.1 for poses, 3.4 for positions): the loss keeps every clean sample
    at full weight."""
    return float(np.sqrt(_Chi2.ppf(0.99, rows)))


def loss_weights(norms: Array, loss: str, scale: float | None = None) -> Array:
    """IRLS weights w(ρ) of a loss (1 for the linear loss); ``scale`` defaults to
    ``default_scale()``, that of a pose."""
    scale = default_scale() if scale is None else scale
    if loss == "huber":
        return np.minimum(1.0, scale / np.maximum(norms, 1e-300))
    if loss == "cauchy":
        return 1.0 / (1.0 + (norms / scale) ** 2)
    return np.ones_like(norms)


def fit_noise(result: Fit, model: Model, samples: Samples, spec: FitSpec) -> noise_model.Noise:
    """The noise ``result`` was whitened with (the stated one for an unwhitened fit)."""
    if result.noise is not None:
        return result.noise.noise
    from poe_calibration.core.fit.problem import stated_noise

    return stated_noise(model, samples, spec.sigma_position, spec.sigma_orientation)


def robust_fit(model: Model, samples: Samples, spec: FitSpec, loss: str,
               scale: float | None = None, rounds: int = 8) -> Fit:
    """The fit under ``loss`` by IRLS: refit with updated weights until they settle (max
    change < 1e-3) or ``rounds`` fits were made; between rounds an estimated noise is
    rescaled robustly (the median ρ² against χ²_d's median), which outliers would
    inflate."""
    result = fit(model, samples, spec)
    if loss == "linear":
        return result
    rows = rows_of(samples)
    scale = default_scale(rows) if scale is None else scale
    weights = np.ones(len(samples))
    for _ in range(rounds):
        nz = fit_noise(result, model, samples, spec)
        norms = sample_residuals(result.model, samples, spec.weighting, noise=nz)
        if spec.noise == "auto" and norms.size:
            factor = max(1.0, math.sqrt(float(np.median(norms ** 2))
                                        / float(_Chi2.median(rows))))
            norms = norms / factor
            nz = nz.scaled(factor, covariance=samples.covariance is not None)
        new = loss_weights(norms, loss, scale)
        if np.max(np.abs(new - weights)) < 1e-3:
            break
        weights = new
        result = fit(model, samples, spec, weights=weights, noise=nz)
    return result


@dataclass(frozen=True)
class Outlier:
    """A sample the fit does not explain (``index`` into the samples as given)."""

    index: int
    stamp: float
    position_error: float  # model length unit
    orientation_error: float  # rad; NaN for a target position
    ratio: float  # its studentized residual over the typical one (above GROSS)
    rows: int = 6  # 6 rows a pose, 3 a target position
    unit: str = ""  # the model's length unit

    @property
    def reason(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        what = (f"position off by {self.position_error:.4g}{unit}" if self.rows == 3 else
                f"position off by {self.position_error:.4g}{unit}, orientation by "
                f"{self.orientation_error:.3g} rad")
        return (f"studentized residual {self.ratio:.3g} times the typical one (chi-square "
                f"{self.rows}, beyond {GROSS:g} and the quantile at alpha/m): {what}")


def _robust_rows(r: Array, d: int) -> Array:
    """Per row of a sample's residual, the factor that brings each noise component
    (the position rows, and for poses the orientation rows) to its median: an estimate
    of the noise that outliers do not inflate. Estimated from the residuals, the noise
    takes in a few gross position errors; judged with it, their orientation rows, fitted
    well, would water the test down."""
    groups = [slice(0, 3)] if d == 3 else [slice(0, 3), slice(3, 6)]
    out = np.ones(d)
    for g in groups:
        level = float(np.median(np.sum(r[:, g] ** 2, axis=1))) / float(_Chi2.median(3))
        out[g] = 1.0 / np.sqrt(level) if level > 0 else 1.0
    return out


def studentized(model: Model, samples: Samples, noise: noise_model.Noise,
                method: str = "free") -> tuple[Array, NDArray[np.int_]]:
    """tᵢ = rᵀ(I − Hᵢᵢ)⁻¹r of every sample at the fitted ``model`` in ``method``'s basis,
    whitened with ``noise`` rescaled robustly per component (:func:`_robust_rows`), and
    the number of directions it tests (d, less those the sample alone determines)."""
    jac, _ = linearised(model, samples, method, noise=noise)
    d = rows_of(samples)
    r = sample_residual_vectors(model, samples, noise)
    rows = _robust_rows(r, d)
    r = r * rows
    j = jac.reshape(len(samples), d, -1) * rows[None, :, None]
    jac = j.reshape(-1, j.shape[2])
    gram = np.linalg.pinv(jac.T @ jac)
    hat = np.einsum("mdp,pq,meq->mde", j, gram, j)
    lam, vec = np.linalg.eigh(np.eye(d) - hat)
    proj = np.einsum("mdk,md->mk", vec, r)
    keep = lam > LEVERAGE_FLOOR
    t = np.sum(np.where(keep, proj ** 2 / np.where(keep, lam, 1.0), 0.0), axis=1)
    return t, keep.sum(axis=1)


def predicted(model: Model, fitted: Samples, others: Samples, noise: noise_model.Noise,
              method: str = "free") -> Array:
    """The statistic rᵀ(I + J C Jᵀ)⁻¹r of each of ``others`` (samples the fit of
    ``model`` to ``fitted`` left out), with C = (JᵀJ)⁻¹ of the fitted samples: χ²(d) for
    a sample the model explains, whose prediction carries the fit's own uncertainty."""
    d = rows_of(others)
    rows = _robust_rows(sample_residual_vectors(model, fitted, noise), d)
    jac, _ = linearised(model, fitted, method, noise=noise)
    jac = (jac.reshape(len(fitted), d, -1) * rows[None, :, None]).reshape(jac.shape)
    out, _ = linearised(model, others, method, noise=noise)
    j = out.reshape(len(others), d, -1) * rows[None, :, None]
    cov = np.eye(d) + np.einsum("mdp,pq,meq->mde", j, np.linalg.pinv(jac.T @ jac), j)
    r = sample_residual_vectors(model, others, noise) * rows
    return np.einsum("md,md->m", r, np.linalg.solve(cov, r[..., None])[..., 0])


def robust_scale(model: Model, samples: Samples, noise: noise_model.Noise,
                 method: str = "free") -> float:
    """The median studentized statistic over χ²(d)'s median: 1 where the noise is right."""
    t, df = studentized(model, samples, noise, method)
    tested = df > 0
    if not tested.any():
        return 1.0
    return float(np.median(t[tested] / _Chi2.median(df[tested]))) or 1.0


def explained(model: Model, fitted: Samples, others: Samples, noise: noise_model.Noise,
              method: str = "free", alpha: float = 0.01, total: int = 0) -> NDArray[np.bool_]:
    """Which of ``others``, set aside from the fit of ``model`` to ``fitted``, it
    explains after all: their predicted statistic over the robust scale of the fitted
    samples is within the outlier bound (module doc; α over ``total`` samples, default
    all)."""
    if not len(others):
        return np.zeros(0, dtype=bool)
    t = predicted(model, fitted, others, noise, method)
    scale = robust_scale(model, fitted, noise, method)
    m, d, chi2 = total or len(fitted) + len(others), rows_of(others), _Chi2
    return t / scale <= max(chi2.ppf(1 - alpha / m, d), GROSS ** 2 * chi2.median(d))


def sample_residual_vectors(model: Model, samples: Samples, noise: noise_model.Noise) -> Array:
    """The whitened residual (m, d) of every sample at ``model``."""
    from poe_calibration.core.fit.problem import problem_for

    problem = problem_for(model, samples, "free", "whiten", noise=noise)
    return problem.evaluate(Chain.from_model(model)).residual.reshape(len(samples), -1)


def find_outliers(model: Model, samples: Samples, noise: noise_model.Noise,
                  method: str = "free", alpha: float = 0.01) -> list[Outlier]:
    """The samples that ``model``, fitted to them in ``method`` with ``noise``, does not
    explain (module doc)."""
    if len(samples) < 3:
        return []
    t, df = studentized(model, samples, noise, method)
    chi2 = _Chi2
    tested = df > 0
    if not tested.any():
        return []
    scale = float(np.median(t[tested] / chi2.median(df[tested]))) or 1.0
    typical = chi2.median(np.maximum(df, 1))
    threshold = np.maximum(chi2.ppf(1 - alpha / len(samples), np.maximum(df, 1)),
                           GROSS ** 2 * typical)
    stat = t / scale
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
                    float(np.sqrt(stat[i] / typical[i])), rows_of(samples), model.length_unit)
            for i in np.flatnonzero(tested & (stat > threshold))]


def likely_cause(model: Model, samples: Samples, result: Fit) -> str:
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


def reindexed(found: list[Outlier], kept: NDArray[np.int_]) -> list[Outlier]:
    """Outliers found among ``samples.subset(kept)`` with indices of the full set."""
    return [replace(o, index=int(kept[o.index])) for o in found]
