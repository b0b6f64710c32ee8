"""The compliance term chosen by the data: kept only when it is worth its coefficients.

``compliance: auto`` fits the geometric model and the model with the joint-compliance
term (``core.model.compliance``) on the same samples, then keeps the term only when both

- a nested F-test of the geometric against the compliant fit, on residuals whitened
  with the same noise (the geometric fit's), rejects "no compliance" at ``LEVEL``:
  F = ((χ²₀ − χ²₁)/c) / (χ²₁/(N − p − c)) for c coefficients, N whitened rows and p
  geometric parameters; and
- a k-fold held-out comparison (``FOLDS`` folds of a fixed permutation, both models
  refitted on each training part with that noise) gives the compliant model the lower
  mean squared whitened error on the samples it never saw.

On purely geometric data the test alone would keep the term at a rate ``LEVEL``; the
held-out check must agree as well (``benchmarks/COMPLIANCE.md`` measures the rate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import ConfigError, InsufficientDataError
from poe_calibration.core.fit.identify import Options, Result, identify, with_compliance
from poe_calibration.core.fit.problem import sample_residuals
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
LEVEL = 0.01  # the nested test's significance level
FOLDS = 5
SEED = 0  # of the fold permutation: the same samples always give the same folds


@dataclass(frozen=True)
class Selection:
    """What ``auto`` decided about the compliance term, and why."""

    kept: bool
    reason: str
    terms: tuple[str, ...] = ()  # the candidate coefficients (joint<-masses)
    statistic: float = float("nan")  # F
    p_value: float = float("nan")
    dof: tuple[int, int] = (0, 0)
    level: float = LEVEL
    folds: int = 0
    held_out: tuple[float, float] = (float("nan"), float("nan"))  # mean χ² a row: geo, comp
    held_out_position: tuple[float, float] = (float("nan"), float("nan"))  # mean |δp|
    # the noise the held-out errors are whitened with (the geometric fit's): a later
    # comparison on the same folds with it can take the chosen fit's row from here
    held_out_noise: noise_model.Noise | None = field(default=None, compare=False, repr=False)

    def as_dict(self) -> dict[str, object]:
        """Plain values for RESULT.yaml and --json (NaN as None)."""
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        return {"mode": "auto", "kept": self.kept, "reason": self.reason,
                "candidate_terms": list(self.terms),
                "test": {"kind": "F", "statistic": num(self.statistic),
                         "p_value": num(self.p_value), "dof": list(self.dof),
                         "level": self.level},
                "k_fold": {"folds": self.folds,
                           "held_out_chi2_per_row": {"geometric": num(self.held_out[0]),
                                                     "compliant": num(self.held_out[1])},
                           "held_out_mean_position_error": {
                               "geometric": num(self.held_out_position[0]),
                               "compliant": num(self.held_out_position[1])}}}


def f_test_p(statistic: float, d1: int, d2: int) -> float:
    """P(F(d1, d2) > statistic) = I_x(d2/2, d1/2) at x = d2/(d2 + d1 F), the regularised
    incomplete beta function. Computed here rather than by scipy.special.betainc: a
    plain ``calibrate`` loads no scipy (benchmarks/STARTUP.md); the tests compare the
    two."""
    if not statistic > 0:
        return 1.0
    return regularised_beta(d2 / (d2 + d1 * statistic), d2 / 2, d1 / 2)


def regularised_beta(x: float, a: float, b: float) -> float:
    """I_x(a, b) by its continued fraction (modified Lentz), taken on the side where
    it converges fast (x below (a + 1)/(a + b + 2)), else by I_x(a, b) = 1 − I_{1−x}(b, a)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    if x > (a + 1) / (a + b + 2):
        return 1.0 - regularised_beta(1.0 - x, b, a)
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x)
                 + b * math.log1p(-x))
    return math.exp(log_front) / a * _beta_fraction(x, a, b)


def _beta_fraction(x: float, a: float, b: float, tiny: float = 1e-300) -> float:
    """1/(1 + d₁/(1 + d₂/(1 + …))) with d₂ₖ₊₁ = −(a+k)(a+b+k)x/((a+2k)(a+2k+1)) and
    d₂ₖ = k(b−k)x/((a+2k−1)(a+2k)), evaluated by the modified Lentz method."""
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    out = d
    for k in range(1, 10_000):
        for num in (k * (b - k) * x / ((a + 2 * k - 1) * (a + 2 * k)),
                    -(a + k) * (a + b + k) * x / ((a + 2 * k) * (a + 2 * k + 1))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            out *= c * d
        if abs(c * d - 1.0) < 1e-15:
            break
    return out


def _chi2(model: Model, samples: Samples, noise: noise_model.Noise,
          weights: Array | None) -> Array:
    rho2 = sample_residuals(model, samples, noise=noise) ** 2
    return rho2 if weights is None else rho2 * weights


def _position_errors(model: Model, samples: Samples) -> Array:
    """|δp| per sample (model units): of the tool (``metrics.sample_errors``) or of the
    target seen."""
    if not samples.position_only:
        from poe_calibration.core.analysis.metrics import sample_errors

        return sample_errors(model, samples)[0]
    from poe_calibration.core.model.kinematics import Chain

    x = Chain.from_model(model).points(samples.theta, samples.target_index)[0]
    return np.linalg.norm(samples.positions - x, axis=1)


def fit_noise(result: Result, model: Model, samples: Samples, opt: Options
              ) -> noise_model.Noise:
    """The noise ``result`` whitened with, or for an unwhitened fit the stated one: the
    comparisons of held-out fits need a noise to weigh the rows with."""
    if result.noise is not None:
        return result.noise.noise
    from poe_calibration.core.fit.problem import stated_noise

    return stated_noise(model, samples, opt.sigma_position, opt.sigma_orientation)


def k_fold(fits: list[tuple[Model, Options]], samples: Samples, noise: noise_model.Noise,
           folds: int = FOLDS) -> tuple[Array, Array]:
    """Held-out (mean χ² a row, mean position error) of each (model, options) refitted
    on the other folds with ``noise`` fixed, one entry a fit."""
    order = np.random.default_rng(SEED).permutation(len(samples))
    chi = np.zeros((len(fits), folds))
    pos = np.zeros((len(fits), folds))
    rows = 3 if samples.position_only else 6
    for f in range(folds):
        test, train = order[f::folds], np.setdiff1d(order, order[f::folds])
        held = samples.subset(test)
        for k, (model, opt) in enumerate(fits):
            # the samples' scale was checked on the whole set already
            fit = identify(model, samples.subset(train),
                           replace(opt, noise="fixed", check_scale=False), noise=noise)
            chi[k, f] = float(np.mean(_chi2(fit.model, held, noise, None))) / rows
            pos[k, f] = float(np.mean(_position_errors(fit.model, held)))
    return chi.mean(axis=1), pos.mean(axis=1)


def choose_compliance(model: Model, samples: Samples, opt: Options,
                      weights: Array | None = None,
                      noise: noise_model.Noise | None = None) -> Result:
    """The geometric fit, or the compliant one where the data favour it (module doc);
    the result's ``compliance`` says which and why.

    For the projection method the choice is made on the free fits: its fit is a free
    solution projected onto the relations, not a least-squares minimum, so the nested
    test would credit the term with what a stalled projection leaves over."""
    if opt.method == "projection":
        return _by_free_fits(model, samples, opt, weights, noise)
    geo = identify(model, samples, replace(opt, compliance="off"), weights, noise=noise)
    try:
        candidate = with_compliance(model, samples, "on", opt.gravity)
    except ConfigError as err:
        return replace(geo, compliance=Selection(False, f"no candidate term: {err}"))
    comp_terms = candidate.compliance
    assert comp_terms is not None
    labels = tuple(comp_terms.labels(model.joint_names))
    nz = geo.noise.noise if geo.noise is not None else None  # None: unwhitened fits
    try:
        comp = identify(candidate, samples, replace(opt, compliance="on", check_scale=False),
                        weights, noise=nz)  # the geometric fit checked the samples' scale
    except InsufficientDataError as err:
        return replace(geo, compliance=Selection(False, f"not kept: too few samples to fit "
                                                        f"the term beside the geometry ({err})",
                                                 labels))
    nz = fit_noise(geo, model, samples, opt)
    c = comp_terms.size
    rows = (3 if samples.position_only else 6) * len(samples)
    d2 = rows - comp.parameters
    chi0 = float(np.sum(_chi2(geo.model, samples, nz, weights)))
    chi1 = float(np.sum(_chi2(comp.model, samples, nz, weights)))
    stat = ((chi0 - chi1) / c) / (chi1 / d2) if d2 > 0 and chi1 > 0 else float("nan")
    p = f_test_p(stat, c, d2) if math.isfinite(stat) else 1.0
    base = Selection(False, "", labels, stat, p, (c, d2))
    if not p < LEVEL:
        return replace(geo, compliance=replace(base, reason=(
            f"not kept: the nested F-test does not favour the term (F = {stat:.4g}, "
            f"p = {p:.3g} >= {LEVEL:g})")))
    try:
        # each fold refit starts from its fit on every sample: the same minimum of the
        # fold's cost (the held-out errors compare predictions, not parameters) in
        # a few steps instead of the steps from the nominal
        held, held_pos = k_fold([(geo.model, replace(opt, compliance="off")),
                                 (comp.model, replace(opt, compliance="on"))], samples, nz)
    except InsufficientDataError as err:
        return replace(geo, compliance=replace(base, reason=(
            f"not kept: too few samples for the {FOLDS}-fold held-out check ({err})")))
    chosen = replace(base, folds=FOLDS, held_out=(float(held[0]), float(held[1])),
                     held_out_position=(float(held_pos[0]), float(held_pos[1])),
                     held_out_noise=nz)
    if not held[1] < held[0]:
        return replace(geo, compliance=replace(chosen, reason=(
            f"not kept: F = {stat:.4g}, p = {p:.3g}, but the held-out error is not lower "
            f"with it (chi-square a row {held[1]:.4g} vs {held[0]:.4g})")))
    return replace(comp, compliance=replace(chosen, kept=True, reason=(
        f"kept: F = {stat:.4g}, p = {p:.3g} < {LEVEL:g}, and the held-out chi-square a "
        f"row falls from {held[0]:.4g} to {held[1]:.4g} ({FOLDS}-fold)")))


def _by_free_fits(model: Model, samples: Samples, opt: Options, weights: Array | None,
                  noise: noise_model.Noise | None) -> Result:
    """``opt``'s fit with the compliance decision of the free fits."""
    decided = choose_compliance(model, samples, replace(opt, method="free"), weights, noise)
    sel = decided.compliance
    assert sel is not None
    result = identify(model, samples, replace(opt, compliance="on" if sel.kept else "off"),
                      weights, noise=noise)
    return replace(result, compliance=replace(
        sel, reason=f"{sel.reason} (decided on the free fits)"))
