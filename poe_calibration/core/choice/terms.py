"""The compliance terms the data support, and what a too soft joint means.

A joint's compliance coefficient β (``core.model.compliance``) is the deflection per unit
gravity torque: 1/K for a stiffness K when the masses are known, a mass over a
stiffness when they are placed from the geometry. Either way a real joint deflects
with the torque, so β > 0. A coefficient below zero is unphysical (it imitates some
other error), and one within ``SIGNIFICANCE`` standard deviations of zero is not
distinguishable from it: such a term is dropped, the worst first, and the fit redone
until every kept term is positive and significant (:func:`significant_terms`).

A stiffness of a few N·m/rad is far softer than any gear train's elastic stiffness
(thousands of N·m/rad even on small harmonic drives): the deflection is free play
(backlash) taken up by gravity, which moves the joint to one side of its play or the
other with the sign of the torque. :func:`free_play` names such joints.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from poe_calibration.core.choice.result import TermNote
from poe_calibration.core.fit.spec import Fit
from poe_calibration.core.model import compliance as compliance_model
from poe_calibration.core.model.model import Model

SIGNIFICANCE = 2.0  # |β|/σ below this: not distinguishable from zero (about 95 %)
FREE_PLAY_STIFFNESS = 100.0  # N·m/rad: softer than this is play, not elasticity


def _worst(beta: np.ndarray, sigma: np.ndarray) -> tuple[int, str] | None:
    """The term to drop first and why: the most negative, else the least significant
    below SIGNIFICANCE; None when every term is positive and significant."""
    z = beta / np.maximum(sigma, 1e-300)
    if (beta < 0).any():
        k = int(np.argmin(z))
        return k, ("negative: a joint deflects with the gravity torque, never against it (or "
                   "the gravity direction is wrong: --gravity, compliance.gravity)")
    if (np.abs(z) < SIGNIFICANCE).any():
        k = int(np.argmin(np.abs(z)))
        return k, (f"not distinguishable from zero (|coefficient| < {SIGNIFICANCE:g} "
                   "standard deviations)")
    return None


def significant_terms(fit_model: Callable[[Model, Model | None], Fit], model: Model
                      ) -> tuple[Fit | None, list[TermNote]]:
    """Fit ``model`` (carrying every candidate term) with ``fit_model(model, start)``,
    then drop the worst term and refit from the last solution until every term left is
    positive and significant. Returns that fit (None when no term is left) and the
    terms dropped, each with its coefficient, σ and why."""
    dropped: list[TermNote] = []
    fitted, start = fit_model(model, None), None
    while True:
        comp = fitted.model.compliance
        assert comp is not None
        sigma = comp.sigma if comp.sigma is not None else np.full(comp.size, np.inf)
        worst = _worst(comp.coefficients, sigma)
        if worst is None:
            return fitted, dropped
        k, why = worst
        label = comp.labels(model.joint_names)[k]
        dropped.append(TermNote(label, float(comp.coefficients[k]), float(sigma[k]), why))
        keep = [i for i in range(comp.size) if i != k]
        if not keep:
            return None, dropped
        model = replace(model, compliance=compliance_model.subset(comp, keep).with_coefficients(
            np.zeros(len(keep))))
        start = replace(fitted.model, compliance=compliance_model.subset(comp, keep))
        fitted = fit_model(model, start)


def free_play(model: Model) -> list[TermNote]:
    """The joints of a fitted term from known masses whose stiffness 1/β is below
    FREE_PLAY_STIFFNESS: free play taken up by gravity (module doc)."""
    comp = model.compliance
    if comp is None or comp.source != "masses" or not comp.size:
        return []
    sigma = comp.sigma if comp.sigma is not None else np.full(comp.size, np.nan)
    out = []
    for label, beta, s in zip(comp.labels(model.joint_names), comp.coefficients, sigma,
                              strict=True):
        if beta > 1.0 / FREE_PLAY_STIFFNESS:
            out.append(TermNote(label, float(beta), float(s), (
                f"stiffness {1.0 / beta:.3g} N m/rad, far below any gear's elastic "
                f"stiffness (under {FREE_PLAY_STIFFNESS:g}): free play (backlash) taken up "
                "by gravity; preload the joint, or approach every pose from one side")))
    return out
