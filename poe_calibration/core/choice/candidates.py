"""The models a calibration chooses among (``method: auto``), from the smallest up.

- ``frames``: the measurement and tool frames alone, a registration of the nominal;
- ``offsets``: the frames and a zero offset of each inner joint;
- the MAP fit toward the nominal (``core.fit.prior``) at ``PRIOR_SCALES`` times the
  stated tolerances (default 1 mm and 1 mrad), where the samples give fewer than
  ``PRIOR_REDUNDANCY`` equations a free parameter (or a prior was asked for): beyond
  that they determine each parameter far more finely than any tolerance, and the prior
  fit is the free one;
- ``constrained``: the declared relations, else those the nominal satisfies
  (``core.model.detect``, listed as detected);
- ``free``: every identifiable parameter, 4r + 2t + 6 (section II);

and, with compliance ``auto``, the free and constrained fits with the compliance terms
the data support (``core.choice.terms``). Each lists the candidates nested in it, which
it must beat by the nested test of ``core.choice.heldout``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from poe_calibration.core.choice.heldout import Candidate
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import COMPLIANCE
from poe_calibration.core.fit.prior import DEFAULT_TOLERANCE_M, DEFAULT_TOLERANCE_RAD
from poe_calibration.core.fit.spec import Method
from poe_calibration.core.model.detect import detect_relations
from poe_calibration.core.model.model import Model

PRIOR_SCALES = (0.3, 1.0, 3.0)
PRIOR_REDUNDANCY = 10  # equations a free parameter from which the prior is not offered
NESTED: dict[str, tuple[str, ...]] = {  # the smaller methods inside each (section II)
    "frames": (), "offsets": ("frames",), "constrained": ("frames",),
    "free": ("frames", "offsets", "constrained"), "projection": ()}


def _constrained(model: Model) -> tuple[str, Model] | None:
    """The constrained candidate's label and model: the declared relations, else the
    detected ones, else none."""
    if model.constraints:
        return "constrained (declared relations)", model
    found = detect_relations(model)
    if not found:
        return None
    listed = "; ".join(f"{c.kind} {','.join(c.joints)}" for c in found)
    return f"constrained (detected: {listed})", replace(model, constraints=found)


def geometric(model: Model, opt: Options, redundancy: float) -> list[Candidate]:
    """The geometric candidates of ``opt`` for ``model``: the one method asked for, or
    (auto) the family of the module doc; ``redundancy``: equations a free parameter."""
    if opt.method != "auto":
        label = opt.method if opt.prior is None else _prior_label(model, *opt.prior)
        return [Candidate(label, model, opt.spec(opt.method, opt.prior))]
    # offsets need an inner joint: the first's is a measurement-frame change, the last's
    # a tool change
    small: tuple[Method, ...] = ("frames", "offsets") if model.n > 2 else ("frames",)
    out = [Candidate(m, model, opt.spec(m), NESTED[m]) for m in small]
    if opt.prior is not None or redundancy < PRIOR_REDUNDANCY:
        length, angle = opt.prior or (DEFAULT_TOLERANCE_M / model.metres_per_unit,
                                      DEFAULT_TOLERANCE_RAD)
        out += [Candidate(_prior_label(model, k * length, k * angle), model,
                          opt.spec("free", (k * length, k * angle))) for k in PRIOR_SCALES]
    relations = _constrained(model)
    if relations is not None:
        out.append(Candidate(relations[0], relations[1], opt.spec("constrained"),
                             NESTED["constrained"]))
    nested = tuple(c.label for c in out if c.spec.prior is None)
    out.append(Candidate("free", model, opt.spec("free"), nested))
    return out


def _prior_label(model: Model, length: float, angle: float) -> str:
    """The prior's tolerances as a person states them: mm and mrad."""
    return f"prior {length * model.metres_per_unit * 1e3:.3g} mm, {angle * 1e3:.3g} mrad"


def with_terms(candidates: list[Candidate], terms: Model, mode: str) -> list[Candidate]:
    """The table with compliance terms: ``on`` puts ``terms``' term (the nominal's
    compliance) on every candidate; ``auto`` adds, beside the geometric free and
    constrained candidates, the same fits with it, each nested on its geometric twin
    (and the free one on the constrained one with it)."""
    assert terms.compliance is not None
    comp = terms.compliance.with_coefficients(np.zeros(terms.compliance.size))  # the centre

    def carrying(c: Candidate, nested: tuple[str, ...]) -> Candidate:
        return Candidate(c.label + COMPLIANCE, replace(c.model, compliance=comp), c.spec,
                         nested)

    if mode == "on":
        return [carrying(c, tuple(n + COMPLIANCE for n in c.nested)) for c in candidates]
    out = list(candidates)
    complete = [c for c in candidates if c.spec.prior is None
                and c.spec.method in ("free", "constrained", "projection")]
    for c in sorted(complete, key=lambda c: c.spec.method != "constrained"):
        nested = (c.label, *(n + COMPLIANCE for n in c.nested
                             if any(o.label == n for o in complete)))
        out.append(carrying(c, nested))
    return out
