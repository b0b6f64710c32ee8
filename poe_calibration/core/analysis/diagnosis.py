"""What a finished fit or an export should tell its user: warnings, not refusals.

:mod:`poe_calibration.core.measurement.sanity` refuses samples that cannot be the model's before a
fit. Some mistakes show only after it, or concern what is done with its result; they
are explained here, one sentence each with the likely cause and what to try, for
stderr, RESULT.yaml (``calibration.warnings``) and the node's answer:

- the noise estimated from the residuals (``noise="auto"``, core.measurement.noise) far above the
  stated noise, or with fixed noise a χ²/dof far above 1: outliers, a unit or frame
  mistake, or the noise lives in another frame than the fit assumed;
- ``constrained`` asked for when the model declares no relations: that fit is the
  free fit;
- a DH/MDH table of the model that is numerically useless: consecutive axes nearly
  parallel put the common normal (DH d, a) far beyond the robot's reach, where a
  tiny change of the axes moves it by metres (the reason the paper keeps POE).
"""

from __future__ import annotations

import numpy as np

from poe_calibration.core.fit.identify import Options, Result, stated_noise
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import Relations, chain_scale
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

NOISE_FACTOR = 10.0  # estimated noise this many times the stated one is explained
# ... or this many times the default (the paper's laser tracker, 0.02 mm / 0.0002 rad)
# when no noise was stated: instruments range from it to cameras at about 1 mm (50x)
DEFAULT_NOISE_FACTOR = 100.0
DH_FACTOR = 10.0  # a DH length this many times the robot's reach is explained


def _rms(x: object) -> float:
    return float(np.sqrt(np.mean(np.square(np.asarray(x, dtype=float)))))


def noise_warning(model: Model, samples: Samples, result: Result,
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
    return (f"{head}: outliers (try --reject-outliers), samples in other units or another "
            f"frame than the model, or noise in the other frame than {est.noise.frame} "
            "(--noise-frame tool / measurement); if the instrument is that noisy, state "
            "its noise (--sigma-position, --sigma-orientation)")


def constrained_warning(model: Model, options: Options) -> str | None:
    """A sentence when ``constrained`` is asked for a model without relations."""
    if options.method != "constrained" or not Relations.from_model(model).empty:
        return None
    return ("method constrained, but the model declares no relations (its relations "
            "section is empty): this is the free fit; declare the relations the "
            "controller assumes to constrain it")


def fit_warnings(model: Model, samples: Samples, result: Result,
                 options: Options) -> list[str]:
    """Every warning about a finished fit of ``model`` (the nominal model it started
    from) to ``samples`` with ``options``: for stderr, RESULT.yaml and the node."""
    found = (noise_warning(model, samples, result, options),
             constrained_warning(model, options))
    return [w for w in found if w is not None]


def dh_warnings(model: Model, rows: np.ndarray, convention: str) -> list[str]:
    """Warnings about a DH/MDH table ``rows`` (n, 4: d, θ, a, α) of ``model``: a
    length beyond DH_FACTOR times the reach, with the nearly parallel axes behind it."""
    chain = Chain.from_model(model)
    reach = chain_scale(chain)
    axes = np.asarray(chain.twists, dtype=float)[:, 3:]
    out = []
    for i, (d, _, a, _) in enumerate(np.asarray(rows, dtype=float)):
        worst = max(abs(d), abs(a))
        if not worst > DH_FACTOR * reach:
            continue
        names = model.joint_names
        pair = ""
        for k in (i - 1, i, i + 1):  # the axes this row's common normal joins
            if 0 <= k < model.n - 1:
                u, v = axes[k], axes[k + 1]
                sin = float(np.linalg.norm(np.cross(u, v)) /
                            max(np.linalg.norm(u) * np.linalg.norm(v), 1e-300))
                if sin < 0.05:
                    pair = (f"; the axes of {names[k]} and {names[k + 1]} are nearly "
                            f"parallel ({np.degrees(np.arcsin(min(sin, 1.0))):.3g} deg apart)")
                    break
        fix = ("write the modified table (--to mdh) or keep the POE model"
               if convention == "dh" else "keep the POE model (MODEL.yaml)")
        out.append(f"{convention.upper()} row {i + 1} ({names[i]}) has a length of "
                   f"{worst:.4g} {model.length_unit}, {worst / reach:.3g} times the robot's "
                   f"size{pair}: the table is exact but numerically useless (a tiny change "
                   f"moves these lengths far); {fix}")
    return out
