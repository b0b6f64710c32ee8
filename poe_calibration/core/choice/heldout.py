"""The one model-choice procedure: a nested test, then held-out error, over one table.

Every candidate (``core.choice.candidates``) is fitted on every sample with one noise,
the table's (the reference fit's estimate), so that all rows are whitened alike. Then

- the nested test: a candidate that contains smaller ones (offsets contain the frames,
  the free fit everything, a fit with compliance terms the same fit without) is
  *supported* only when an F-test rejects each of them at ``LEVEL``:
  F = ((χ²₀ − χ²₁)/(p₁ − p₀)) / (χ²₁/(N − p₁)) for N whitened rows and p the fits'
  numerical ranks (scipy's F tail). Beside held-out error alone, this keeps a larger
  model from winning on the noise of the folds (on purely geometric data the
  compliance term is kept at a rate well below ``LEVEL``: benchmarks/COMPLIANCE.md);
- the held-out check: each supported candidate is refitted on ``FOLDS`` folds of a
  fixed permutation (from its fit on every sample: the same minimum of each fold's
  cost in a few steps) and scored by the mean whitened χ² a row, and the mean
  position error, of the samples each refit never saw.

The chosen candidate is the supported one with the lowest held-out χ² a row. A
candidate that cannot be fitted on the folds is listed, with why, and never chosen.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.choice.result import Row
from poe_calibration.core.errors import PoeCalibrationError
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.problem import sample_residuals
from poe_calibration.core.fit.spec import Fit, FitSpec
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
LEVEL = 0.01  # the nested test's significance level
FOLDS = 5
SEED = 0  # of the fold permutation: the same samples always give the same folds
# a fold's refit stops when a step gains less than this of the cost: the candidates'
# held-out errors differ far more than that, and a refit from the fit on every sample
# is that close after a step or two
FOLD_FTOL = 1e-8


@dataclass(frozen=True)
class Candidate:
    """One model the data might support: the nominal ``model`` (with the compliance
    terms to fit, or none), the fit ``spec``, and the labels of the candidates nested in
    it (which it must beat by the nested test)."""

    label: str
    model: Model
    spec: FitSpec
    nested: tuple[str, ...] = ()


def f_test(chi_small: float, chi_big: float, extra: int, dof: int) -> tuple[float, float]:
    """(F, p) of the nested test of a fit with ``extra`` more parameters and ``dof``
    residual degrees of freedom; F is 0 (p = 1) when the larger fit explains the
    samples no better."""
    if extra <= 0 or dof <= 0 or not chi_big > 0:
        return math.nan, math.nan
    stat = max(0.0, ((chi_small - chi_big) / extra) / (chi_big / dof))
    from scipy.special import fdtrc

    return stat, float(fdtrc(extra, dof, stat)) if stat > 0 else 1.0


def chi2(model: Model, samples: Samples, noise: noise_model.Noise) -> Array:
    """Each sample's whitened squared error under ``noise``."""
    return sample_residuals(model, samples, noise=noise) ** 2


def position_errors(model: Model, samples: Samples) -> Array:
    """|δp| per sample (model units): of the tool, or of the target seen."""
    chain = Chain.from_model(model)
    if samples.position_only:
        x = chain.points(samples.theta, samples.target_index)[0]
    else:
        x = chain.forward(samples.theta)[:, :3, 3]
    return np.linalg.norm(samples.positions - x, axis=1)


def nested_rows(candidates: Sequence[Candidate], fits: Sequence[Fit | None],
                samples: Samples, noise: noise_model.Noise) -> list[Row]:
    """Each candidate's row with its χ² on every sample and the nested test against the
    smaller candidates inside it (the one it beats least is reported)."""
    rows_per = 3 if samples.position_only else 6
    n_rows = rows_per * len(samples)
    chis = [math.inf if f is None else float(np.sum(chi2(f.model, samples, noise)))
            for f in fits]
    index = {c.label: i for i, c in enumerate(candidates)}
    out = []
    for c, f, chi in zip(candidates, fits, chis, strict=True):
        if f is None:
            out.append(Row(c.label, 0, math.inf, supported=False,
                           note="cannot be fitted on these samples"))
            continue
        row = Row(c.label, f.rank, chi)
        for small in c.nested:
            j = index.get(small)
            if j is None or fits[j] is None:
                continue
            small_fit = fits[j]
            assert small_fit is not None
            stat, p = f_test(chis[j], chi, f.rank - small_fit.rank, n_rows - f.rank)
            if math.isnan(p):
                continue
            if not row.against or p > row.p_value:
                row = replace(row, statistic=stat, p_value=p, against=small)
        if row.against and not row.p_value < LEVEL:
            row = replace(row, supported=False, note=(
                f"not supported: the nested test does not reject {row.against} "
                f"(F = {row.statistic:.4g}, p = {row.p_value:.3g} >= {LEVEL:g})"))
        out.append(row)
    return out


def held_out(candidates: Sequence[Candidate], fits: Sequence[Fit | None], rows: list[Row],
             samples: Samples, noise: noise_model.Noise, folds: int = FOLDS,
             progress: Callable[[], None] | None = None) -> list[Row]:
    """``rows`` with the held-out errors of every supported candidate over ``folds``
    folds, each refitted with ``noise`` fixed from its fit on every sample.

    The candidates are checked from the best fit on every sample down. Held-out errors
    are not below a fit's own (a sample predicted without it is predicted worse than
    fitted with it: for least squares the left-out residual is rᵢ/(1 − hᵢᵢ)), so a
    candidate whose χ² a row on every sample already exceeds the lowest held-out error
    found cannot win and is not refitted (noted in its row)."""
    order = np.random.default_rng(SEED).permutation(len(samples))
    rows_per = 3 if samples.position_only else 6
    out = list(rows)
    lowest = math.inf
    for k in sorted(range(len(out)), key=lambda i: out[i].chi2):
        c, f = candidates[k], fits[k]
        if f is None or not out[k].supported:
            continue
        own = out[k].chi2 / (rows_per * len(samples))
        if own > lowest:
            out[k] = replace(out[k], note=(
                f"not checked: its own chi-square a row ({own:.4g}) is above the lowest "
                f"held-out one ({lowest:.4g}), which no held-out error is below"))
            continue
        spec = replace(c.spec, noise="fixed", check_scale=False, warm_start=True,
                       ftol=FOLD_FTOL)
        chi, pos = np.zeros(folds), np.zeros(folds)
        try:
            for i in range(folds):
                test = order[i::folds]
                refit = fit(c.model, samples.subset(np.setdiff1d(order, test)), spec,
                            start=f.model, noise=noise)
                held = samples.subset(test)
                chi[i] = float(np.mean(chi2(refit.model, held, noise))) / rows_per
                pos[i] = float(np.mean(position_errors(refit.model, held)))
                if progress is not None:
                    progress()
        except PoeCalibrationError as err:
            out[k] = replace(out[k], supported=False,
                             note=f"cannot be checked on {folds} folds: {err}")
            continue
        out[k] = replace(out[k], held_out_chi2=float(chi.mean()),
                         held_out_position=float(pos.mean()))
        lowest = min(lowest, float(chi.mean()))
    return out


def best(rows: Sequence[Row]) -> int | None:
    """The supported row with the lowest held-out χ² a row (None if none was checked)."""
    scored = [(r.held_out_chi2, i) for i, r in enumerate(rows)
              if r.supported and math.isfinite(r.held_out_chi2)]
    return min(scored)[1] if scored else None
