"""``method: auto``: the model's size chosen by held-out data.

Few samples overfit a complete model; many make the relations and priors irrelevant.
``auto`` fits, on the same samples and with the same compliance decision
(``core.choice.selection``, taken first on the free fit), each of

- the free method;
- the constrained method with the declared relations, else with the relations the
  nominal satisfies (``core.model.detect``, listed in the table as detected);
- the free method with the prior of ``core.fit.prior`` at 0.3, 1 and 3 times the stated
  tolerances (default 1 mm and 1 mrad), where the samples give fewer than
  ``PRIOR_REDUNDANCY`` equations a parameter (or a prior was asked for): beyond that
  they determine each parameter far more finely than any tolerance a prior states, and
  the prior fits are the free one;

and keeps the one with the lowest mean squared whitened error on held-out folds
(``selection.k_fold``), then gives its fit on every sample. The rows are whitened with
one noise: the geometric fit's where the compliance choice ran its folds (its row of
the free fit is then taken from there: the same folds, the same fits), else the free
fit's. The table it chose from is in the result (``method_choice``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.choice.selection import FOLDS, fit_noise, k_fold
from poe_calibration.core.errors import InsufficientDataError
from poe_calibration.core.fit.identify import Options, Result, identify
from poe_calibration.core.fit.prior import DEFAULT_TOLERANCE_M, DEFAULT_TOLERANCE_RAD
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.detect import detect_relations
from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
PRIOR_SCALES = (0.3, 1.0, 3.0)
PRIOR_REDUNDANCY = 10  # equations a parameter from which the prior is not compared


@dataclass(frozen=True)
class MethodChoice:
    """What ``auto`` compared and chose: (label, held-out χ² a row, held-out mean
    position error in the model unit) a candidate."""

    chosen: str
    table: tuple[tuple[str, float, float], ...]
    reason: str

    def as_dict(self) -> dict[str, object]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"chosen": self.chosen, "reason": self.reason, "folds": FOLDS,
                "candidates": [{"fit": label, "held_out_chi2_per_row": num(chi),
                                "held_out_mean_position_error": num(pos)}
                               for label, chi, pos in self.table]}


def candidates(model: Model, opt: Options,
               redundancy: float = 0.0) -> list[tuple[str, Model, Options]]:
    """The fits ``auto`` compares (module doc), each as (label, model, options);
    ``redundancy``: equations a parameter of the free fit."""
    free = replace(opt, method="free", prior=None)
    out = [("free", model, free)]
    if model.constraints:
        out.append(("constrained (declared relations)", model,
                    replace(free, method="constrained")))
    else:
        found = detect_relations(model)
        if found:
            listed = "; ".join(f"{c.kind} {','.join(c.joints)}" for c in found)
            out.append((f"constrained (detected: {listed})", replace(model, constraints=found),
                        replace(free, method="constrained")))
    if opt.prior is None and redundancy >= PRIOR_REDUNDANCY:
        return out
    length, angle = opt.prior or (DEFAULT_TOLERANCE_M / model.metres_per_unit,
                                  DEFAULT_TOLERANCE_RAD)
    unit = model.length_unit
    for k in PRIOR_SCALES:
        out.append((f"prior {k * length:.3g} {unit}, {k * angle * 1e3:.3g} mrad", model,
                    replace(free, prior=(k * length, k * angle))))
    return out


def _full_fit(model: Model, opt: Options, base: Result, samples: Samples,
              weights: Array | None, noise: noise_model.Noise) -> Result | None:
    """The candidate fitted on every sample where that is cheap from the free fit
    ``base`` (the free candidate is ``base``; a constrained one starts from it, as its
    warm start would); None for a prior fit, which starts from the nominal. The samples'
    scale was checked by ``base``."""
    if opt.prior is not None:
        return None
    if opt.method == "free":
        return base
    return identify(model, samples, replace(opt, check_scale=False), weights,
                    start=base.model, noise=noise)


def choose_method(model: Model, samples: Samples, opt: Options,
                  weights: Array | None = None,
                  noise: noise_model.Noise | None = None) -> Result:
    """The candidate with the lowest held-out error, refitted on every sample."""
    base = identify(model, samples, replace(opt, method="free", prior=None), weights,
                    noise=noise)
    mode = "on" if base.model.compliance is not None else "off"
    # the compliance choice ran the same folds for the free fit it returned: with its
    # noise, that row is already known
    known = base.compliance
    if known is None or known.held_out_noise is None:
        known = None
        nz = noise if base.noise is None and noise is not None else fit_noise(
            base, model, samples, opt)
    else:
        nz = known.held_out_noise
    rows = (3 if samples.position_only else 6) * len(samples)
    fits = [(label, m, replace(o, compliance=mode))
            for label, m, o in candidates(model, opt, rows / max(base.parameters, 1))]
    # every fit on all samples first: the fold refits start from it (the same minimum
    # of each fold's cost in a few steps, see choose_compliance), a constrained one
    # already on its relations; a prior fit keeps the nominal, the centre of its prior
    try:
        full = [_full_fit(m, o, base, samples, weights, nz) for _, m, o in fits]
        starts = [(m, o) if f is None else (f.model, replace(o, warm_start=False))
                  for (_, m, o), f in zip(fits, full, strict=True)]
        chi, pos = k_fold(starts[0 if known is None else 1:], samples, nz)
    except InsufficientDataError as err:
        return replace(base, method_choice=MethodChoice(
            "free", (), f"free: the other candidates cannot be fitted and compared on "
                        f"{FOLDS} folds of these samples ({err})"))
    if known is not None:
        chi = np.concatenate([[known.held_out[int(known.kept)]], chi])
        pos = np.concatenate([[known.held_out_position[int(known.kept)]], pos])
    table = tuple((label, float(c), float(p)) for (label, _, _), c, p in
                  zip(fits, chi, pos, strict=True))
    best = int(np.argmin(chi))
    label, chosen_model, chosen = fits[best]
    result = full[best] or identify(chosen_model, samples, replace(chosen, check_scale=False),
                                    weights, noise=nz)
    reason = (f"{label}: the lowest held-out chi-square a row ({chi[best]:.4g}; free "
              f"{chi[0]:.4g}) over {FOLDS} folds")
    return replace(result, method_choice=MethodChoice(label, table, reason),
                   compliance=base.compliance if result.compliance is None else
                   result.compliance)
