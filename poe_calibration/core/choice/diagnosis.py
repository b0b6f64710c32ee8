"""What a finished fit should tell its user: warnings, not refusals.

:mod:`poe_calibration.core.measurement.sanity` refuses samples that cannot be the model's
before a fit. Some mistakes show only after it; they are explained here, one sentence
each with the likely cause and what to try, for stderr, RESULT.yaml
(``calibration.warnings``) and the node's answer:

- the noise estimated from the residuals (``noise="auto"``, core.measurement.noise) far
  above the stated noise, or with fixed noise a χ²/dof far above 1: outliers, a unit or
  frame mistake, or the noise lives in another frame than the fit assumed;
- ``constrained`` asked for when the model declares no relations: that fit is the
  free fit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from poe_calibration.core.fit.problem import stated_noise
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import Relations
from poe_calibration.core.model.model import Model

if TYPE_CHECKING:
    from poe_calibration.core.choice.options import Options
    from poe_calibration.core.fit.spec import Fit

NOISE_FACTOR = 10.0  # estimated noise this many times the stated one is explained
# ... or this many times the default (the paper's laser tracker, 0.02 mm / 0.0002 rad)
# when no noise was stated: instruments range from it to cameras at about 1 mm (50x)
DEFAULT_NOISE_FACTOR = 100.0


def _rms(x: object) -> float:
    return float(np.sqrt(np.mean(np.square(np.asarray(x, dtype=float)))))


def noise_warning(model: Model, samples: Samples, result: Fit,
                  options: Options) -> str | None:
    """A sentence when the fit's noise is far above the stated one (None otherwise):
    NOISE_FACTOR times, or DEFAULT_NOISE_FACTOR times the default where the model,
    the options and the samples state none."""
    est = result.noise
    if est is None:
        return None
    stated = stated_noise(model, samples, options.sigma_position, options.sigma_orientation)
    said = (model.measurement is not None or options.sigma_position is not None
            or options.sigma_orientation is not None or samples.covariance is not None)
    factor = NOISE_FACTOR if said else DEFAULT_NOISE_FACTOR
    unit = model.length_unit
    if est.mode == "auto":
        ratios = {"position": (est.noise.sigma_position / _rms(stated.position),
                               f"{est.noise.sigma_position:.3g} {unit}",
                               f"{_rms(stated.position):.3g} {unit}")}
        if not samples.position_only:
            ratios["orientation"] = (est.noise.sigma_orientation / _rms(stated.orientation),
                                     f"{est.noise.sigma_orientation:.3g} rad",
                                     f"{_rms(stated.orientation):.3g} rad")
        what, (ratio, got, said_value) = max(ratios.items(), key=lambda kv: kv[1][0])
        if not ratio > factor:
            return None
        head = (f"the {what} noise estimated from the residuals ({got} RMS) is {ratio:.3g} "
                f"times the {'stated' if said else 'default'} {said_value}")
    else:
        s2 = est.chi2 / est.dof if est.dof > 0 else float("nan")
        if not s2 > factor ** 2:
            return None
        head = (f"chi-square per degree of freedom is {s2:.3g} with the stated noise: the "
                f"residuals are {np.sqrt(s2):.3g} times what it explains")
    return (f"{head}: outliers (set aside unless outliers is off), samples in other units "
            f"or another frame than the model, or noise in the other frame than {est.noise.frame} "
            "(--noise-frame tool / measurement); if the instrument is that noisy, state "
            "its noise (--sigma-position, --sigma-orientation)")


def constrained_warning(model: Model, options: Options) -> str | None:
    """A sentence when ``constrained`` is asked for a model without relations."""
    if options.method != "constrained" or not Relations.from_model(model).empty:
        return None
    return ("method constrained, but the model declares no relations (its relations "
            "section is empty): this is the free fit; declare the relations the "
            "controller assumes to constrain it")


def fit_warnings(model: Model, samples: Samples, result: Fit,
                 options: Options) -> list[str]:
    """Every warning about a finished fit of ``model`` (the nominal model it started
    from) to ``samples`` with ``options``: for stderr, RESULT.yaml and the node."""
    found = (noise_warning(model, samples, result, options),
             constrained_warning(model, options))
    return [w for w in found if w is not None]
