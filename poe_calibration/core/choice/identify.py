"""The calibration: every automatic choice around the fits of ``core.fit``, in one place.

:func:`identify` is what ``poe-calibrate calibrate``, the bag replay and the node's
``~/identify`` all run, with the same defaults (``core.choice.options``):

1. samples repeated exactly are fitted once (``core.measurement.duplicates``);
2. the samples are checked against the model (``core.measurement.sanity``), and the
   measurement and tool frames estimated in closed form where asked;
3. a reference fit, the largest candidate the samples can fit (free where they can),
   estimates the noise, and the samples it cannot explain are set aside, a few
   percent at most (``core.choice.robust``);
4. the compliance terms are fitted and those not significant or unphysical dropped
   (``core.choice.terms``);
5. every candidate (``core.choice.candidates``) is fitted with the reference noise and
   the one the data support best is chosen by the nested test and held-out error
   (``core.choice.heldout``), then refitted with its own noise estimate and checked
   for outliers once more;
6. what the user should hear about the fit (``core.choice.diagnosis``).

A fully specified request (one method, compliance off, no loss) is one fit of
``core.fit`` with the checks around it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.choice import candidates as family
from poe_calibration.core.choice import heldout, robust, terms
from poe_calibration.core.choice.diagnosis import fit_warnings
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import Choice, Result, TermNote
from poe_calibration.core.errors import (
    ConfigError,
    InsufficientDataError,
    ModelError,
    PoeCalibrationError,
)
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.solver import needed_samples
from poe_calibration.core.fit.spec import REDUCED_METHODS, Fit
from poe_calibration.core.measurement import duplicates, sanity
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model import compliance as compliance_model
from poe_calibration.core.model.model import Model, identifiable_dimension

if TYPE_CHECKING:
    from poe_calibration.core.measurement.frames import FramesEstimate

Index = NDArray[np.int_]
ROUNDS = 3  # passes of the outlier test before the choice


@single_blas_thread
def identify(model: Model, samples: Samples, options: Options | None = None) -> Result:
    """Calibrate ``model`` from ``samples`` (joint names must be the model's) with
    ``options`` (default: :class:`Options`, the defaults of every front end)."""
    opt = options or Options()
    opt.check()
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    mode = opt.compliance_mode(model.compliance_mode)
    if opt.method == "projection" and mode == "auto":
        return _projection(model, samples, opt)
    given = len(samples)
    pool, repeated, kept = duplicates.distinct(samples, opt.duplicates)
    model, frames = _checked(model, pool, opt)
    if frames is not None and opt.gravity is None and model.compliance is None:
        from poe_calibration.core.measurement.frames import gravity_in_measurement_frame

        opt = replace(opt, gravity=gravity_in_measurement_frame(frames))
    nominal = replace(model, compliance=None)
    rows = robust.rows_of(pool) * len(pool)
    table = family.geometric(nominal, opt, rows / max(_free_size(nominal, pool), 1))
    ref_candidate, ref = _reference(table, pool, opt)
    ref, local, outliers = _screened(ref_candidate, ref, pool, kept, opt, given)
    samples = pool.subset(local)
    noise = robust.fit_noise(ref, nominal, samples, ref_candidate.spec)
    known = {ref_candidate.label: ref}
    table, dropped, noise = _with_compliance(table, model, samples, mode, opt, ref, noise,
                                             known)
    chosen, full, choice = _choose(table, samples, noise, ref_candidate, ref, known)
    final = full if full is ref else _final(chosen, full, samples, opt, noise)
    if opt.outliers == "auto":
        final, local, outliers = _post_screen(chosen, final, pool, local, kept, opt,
                                              outliers, given)
    choice = replace(choice, compliance_mode=mode, dropped_terms=tuple(dropped),
                     free_play=tuple(terms.free_play(final.model)))
    result = Result.of(final, fitted=chosen.label, choice=choice,
                       outliers=tuple(sorted(outliers, key=lambda o: o.index)),
                       duplicates=tuple(repeated), frames=frames, samples_given=given)
    return replace(result, warnings=tuple(fit_warnings(model, pool.subset(local), result,
                                                       opt)))


def _projection(model: Model, samples: Samples, opt: Options) -> Result:
    """The projection method with the compliance decision of the free fits: a projected
    fit is not a least-squares minimum, so the nested test would credit the terms with
    what a stalled projection leaves over."""
    free = identify(model, samples, replace(opt, method="free"))
    comp = free.model.compliance
    if comp is not None and free.frames is not None:  # back into the nominal's frame
        from poe_calibration.core.spatial import se3

        comp = comp.moved(se3.inverse(free.frames.base))
    kept = model if comp is None else replace(model, compliance=comp.with_coefficients(
        np.zeros(comp.size)))
    out = identify(kept, samples, replace(opt, method="projection",
                                          compliance="off" if comp is None else "on"))
    choice = replace(out.choice or Choice("projection", ""), compliance_mode="auto",
                     dropped_terms=free.choice.dropped_terms if free.choice else (),
                     reason="projection, with the compliance terms the free fits support")
    return replace(out, choice=choice)


def _checked(model: Model, samples: Samples, opt: Options
             ) -> tuple[Model, FramesEstimate | None]:
    """The checks before any fit, and the model moved onto estimated frames if asked."""
    sanity.check_samples(model, samples, sigma_orientation=opt.sigma_orientation,
                         scale=opt.check_scale, frames=not opt.estimate_frames,
                         orientation=opt.check_orientation,
                         count=opt.method != "auto" and not opt.allow_few_samples,
                         parameters=_forced_size(model, samples, opt),
                         per_joint=opt.method not in REDUCED_METHODS)
    if not opt.estimate_frames:
        return model, None
    from poe_calibration.core.measurement.frames import apply_frames, estimate_frames

    frames = estimate_frames(model, samples, sigma_position=opt.sigma_position,
                             sigma_orientation=opt.sigma_orientation,
                             check_scale=opt.check_scale)
    return apply_frames(model, frames), frames


def _free_size(model: Model, samples: Samples) -> int:
    return identifiable_dimension(model, points=samples.position_only)


def _forced_size(model: Model, samples: Samples, opt: Options) -> int | None:
    """The parameters of a fit asked for by name, for the count check (None: free)."""
    return _reduced_size(model, samples, opt.method) if opt.method in REDUCED_METHODS else None


def _reduced_size(model: Model, samples: Samples, method: str) -> int:
    """The columns of the frames (6 and the tool's 6, or 3 a target) and offsets."""
    frames = 6 + (3 * len(model.targets) if samples.position_only else 6)
    return frames + (max(model.n - 2, 0) if method == "offsets" else 0)


def _reference(table: list[heldout.Candidate], samples: Samples, opt: Options
               ) -> tuple[heldout.Candidate, Fit]:
    """The largest geometric candidate the samples can fit with its own noise estimate:
    the method asked for, else free, offsets or frames, the first that fits."""
    by_label = {c.label: c for c in table}
    order = [table[0]] if opt.method != "auto" else [
        by_label[k] for k in ("free", "offsets", "frames") if k in by_label]
    last: PoeCalibrationError | None = None
    for cand in order:
        try:
            return cand, robust.robust_fit(cand.model, samples, cand.spec, opt.loss)
        except InsufficientDataError as err:
            last = err
    assert last is not None
    raise last


def _cap(opt: Options, given: int) -> int:
    """The most samples that may be set aside: ``max_rejected`` of them, at least one
    where any may go."""
    return max(1, int(opt.max_rejected * given)) if opt.max_rejected > 0 else 0


def _too_many(found: int, given: int, opt: Options, model: Model, samples: Samples,
              result: Fit) -> InsufficientDataError:
    return InsufficientDataError(
        f"{found} of {given} samples are outliers (more than {opt.max_rejected:.0%} may not "
        "be set aside): the fit does not explain the data; "
        + robust.likely_cause(model, samples, result)
        + " (to keep every sample: outliers off, --outliers off)",
        needed=given, have=given - found)


def _screened(cand: heldout.Candidate, ref: Fit, samples: Samples, kept: Index,
              opt: Options, given: int) -> tuple[Fit, Index, list[robust.Outlier]]:
    """The reference fit without the samples it cannot explain (module doc, step 3), the
    positions in ``samples`` of those kept, and the outliers (indices as given: ``kept``
    maps ``samples`` to them). The reference may lack what explains some (a compliance
    term, say): the chosen fit judges every sample again."""
    outliers: list[robust.Outlier] = []
    local = np.arange(len(samples))
    if opt.outliers != "auto":
        return ref, local, outliers
    for _ in range(ROUNDS):
        sub = samples.subset(local)
        found = robust.find_outliers(ref.model, sub,
                                     robust.fit_noise(ref, cand.model, sub, cand.spec),
                                     cand.spec.method, opt.alpha)
        if not found:
            break
        outliers += robust.reindexed(found, kept[local])
        if len(outliers) > _cap(opt, given):
            raise _too_many(len(outliers), given, opt, cand.model, samples, ref)
        local = np.delete(local, [o.index for o in found])
        ref = robust.robust_fit(cand.model, samples.subset(local), cand.spec, opt.loss)
    return ref, local, outliers


def _with_compliance(table: list[heldout.Candidate], model: Model, samples: Samples,
                     mode: str, opt: Options, ref: Fit, noise: noise_model.Noise,
                     known: dict[str, Fit]
                     ) -> tuple[list[heldout.Candidate], list[TermNote], noise_model.Noise]:
    """The table with the compliance terms (module doc, step 4), the terms dropped, and
    the noise the table is whitened with.

    The largest candidate is fitted with every term and its own noise estimate first:
    the geometric reference takes the sag the terms explain for noise, and judged with
    that noise no term would look significant. The terms go on only where the nested
    F-test of all of them against the geometric fit, both whitened with that noise,
    rejects "no compliance" at ``heldout.LEVEL`` (tested after a selection by
    significance, the survivors would pass it by construction); then the insignificant
    and unphysical ones are dropped. That noise whitens the table; the fits of the
    largest candidate with and without the terms go into ``known``."""
    if mode == "off":
        return table, [], noise
    try:
        with_term = compliance_model.candidate(model, samples.theta, opt.gravity)
    except ConfigError as err:
        if mode == "on":
            raise
        return table, [_note(f"no candidate term: {err}")], noise
    if mode == "on":
        return family.with_terms(table, with_term, "on"), [], noise
    largest = table[-1]
    spec = replace(largest.spec, check_scale=False)
    try:  # every term, with its own noise: the table's from here on
        every = fit(replace(largest.model, compliance=with_term.compliance), samples, spec,
                    start=replace(ref.model, compliance=with_term.compliance), noise=noise)
    except InsufficientDataError as err:
        return table, [_note(f"too few samples to fit the terms beside the geometry "
                             f"({err})")], noise
    term_noise = robust.fit_noise(every, largest.model, samples, largest.spec)
    fixed = replace(spec, noise="fixed")
    geometric = fit(largest.model, samples, fixed, start=ref.model, noise=term_noise)
    rows = robust.rows_of(samples) * len(samples)
    stat, p = heldout.f_test(float(np.sum(heldout.chi2(geometric.model, samples, term_noise))),
                             float(np.sum(heldout.chi2(every.model, samples, term_noise))),
                             every.rank - geometric.rank, rows - every.rank)
    if not p < heldout.LEVEL:
        return table, [_note(f"the nested F-test of every candidate term against the "
                             f"geometric fit does not favour them (F = {stat:.4g}, p = "
                             f"{p:.3g} >= {heldout.LEVEL:g})")], noise

    def fit_terms(m: Model, start: Model | None) -> Fit:
        if start is None:
            return every
        return fit(replace(largest.model, compliance=m.compliance), samples, fixed,
                   start=start, noise=term_noise)

    term_fit, dropped = terms.significant_terms(fit_terms, with_term)
    if term_fit is None:
        return table, dropped, noise
    known.clear()  # the reference was whitened with its own noise, not the table's
    known[largest.label] = geometric
    known[largest.label + family.COMPLIANCE] = term_fit
    kept_terms = replace(with_term, compliance=term_fit.model.compliance)
    return family.with_terms(table, kept_terms, "auto"), dropped, term_noise


def _note(why: str) -> TermNote:
    """Why no compliance term was offered at all."""
    return TermNote("", float("nan"), float("nan"), why)


def _choose(table: list[heldout.Candidate], samples: Samples, noise: noise_model.Noise,
            ref_candidate: heldout.Candidate, ref: Fit, known: dict[str, Fit]
            ) -> tuple[heldout.Candidate, Fit, Choice]:
    """The candidate the data support best, its fit with the table's noise, and the
    table (module doc, step 5); a table of one is that fit."""
    fits = [known.get(c.label) or _full_fit(c, samples, noise, ref_candidate, ref)
            for c in table]
    if len(table) == 1:
        only = fits[0]
        if only is None:  # the fit asked for, for the error it raises
            only = fit(table[0].model, samples, table[0].spec)
        return table[0], only, Choice(table[0].label, "the one fit asked for")
    rows = heldout.nested_rows(table, fits, samples, noise)
    folds = min(heldout.FOLDS, len(samples))
    rows = heldout.held_out(table, fits, rows, samples, noise, folds)
    k = heldout.best(rows)
    if k is None:
        smallest = min(table, key=lambda c: _needs(c, samples))
        need = _needs(smallest, samples)
        raise InsufficientDataError(
            f"{len(samples)} samples: no candidate model can be fitted and checked on "
            f"{folds} held-out folds ({'; '.join(f'{r.label}: {r.note}' for r in rows)}); "
            f"the smallest, {smallest.label}, needs about {need}",
            needed=need, have=len(samples))
    best_fit = fits[k]
    assert best_fit is not None
    r = rows[k]
    reason = (f"{r.label}: the lowest held-out chi-square a row ({r.held_out_chi2:.4g}) over "
              f"{folds} folds among the candidates the nested test supports")
    return table[k], best_fit, Choice(r.label, reason, tuple(rows), folds, heldout.LEVEL)


def _needs(c: heldout.Candidate, samples: Samples) -> int:
    """Samples a candidate needs for its folds: its parameters' equations (and one more)
    on the training part, with a fold held out."""
    reduced = c.spec.method in REDUCED_METHODS
    p = _reduced_size(c.model, samples, c.spec.method) if reduced else _free_size(c.model,
                                                                                   samples)
    return _with_folds(needed_samples(p + 1, robust.rows_of(samples)))


def _with_folds(per_fold: int) -> int:
    return -(-per_fold * heldout.FOLDS // (heldout.FOLDS - 1))


def fewest_samples(model: Model, targets: int = 0) -> int:
    """The fewest samples method auto can fit and check a model from: the smallest
    candidate's, the frames alone, on its folds (full poses; ``targets``: position-only
    samples of that many measured targets). Fewer are refused; from there on the
    calibration fits what the samples support."""
    p = 6 + (3 * targets if targets else 6)
    return _with_folds(needed_samples(p + 1, 3 if targets else 6))


def _full_fit(c: heldout.Candidate, samples: Samples, noise: noise_model.Noise,
              ref_candidate: heldout.Candidate, ref: Fit) -> Fit | None:
    """A candidate fitted on every sample with the table's noise; None where it cannot
    be. A constrained fit starts from the free reference; one with compliance terms from
    the reference's geometry."""
    start = ref.model if c.label == ref_candidate.label else None
    if c.spec.prior is None and ref_candidate.spec.method == "free":
        if c.spec.method in ("constrained", "projection"):
            start = ref.model if c.model.compliance is None else replace(
                ref.model, compliance=c.model.compliance)
        elif c.model.compliance is not None and c.spec.method == "free":
            start = replace(ref.model, compliance=c.model.compliance)
    try:
        return fit(c.model, samples, replace(c.spec, noise="fixed", check_scale=False),
                   start=start, noise=noise)
    except PoeCalibrationError:
        return None


def _final(chosen: heldout.Candidate, full: Fit, samples: Samples, opt: Options,
           noise: noise_model.Noise) -> Fit:
    """The chosen candidate with its own noise estimate (the table's fixed it)."""
    if opt.loss != "linear":
        return robust.robust_fit(chosen.model, samples, chosen.spec, opt.loss)
    if opt.noise == "fixed" or opt.weighting != "whiten":
        return full
    return fit(chosen.model, samples, replace(chosen.spec, check_scale=False),
               start=full.model, noise=noise)


def _post_screen(chosen: heldout.Candidate, final: Fit, pool: Samples, local: Index,
                 kept: Index, opt: Options, outliers: list[robust.Outlier], given: int
                 ) -> tuple[Fit, Index, list[robust.Outlier]]:
    """The chosen fit judges the samples again: those set aside that it explains come
    back (the reference fit may have lacked what explains them, a compliance term say),
    those it cannot explain go; refitted where either changed anything. ``local``: the
    positions in ``pool`` fitted; ``kept`` maps ``pool`` to the samples as given."""
    if chosen.spec.prior is not None:  # a MAP fit's residuals are not least-squares ones
        return final, local, outliers
    spec, method = replace(chosen.spec, check_scale=False), chosen.spec.method
    noise = robust.fit_noise(final, chosen.model, pool, chosen.spec)
    aside = np.setdiff1d(np.arange(len(pool)), local)
    if aside.size:
        back = aside[robust.explained(final.model, pool.subset(local), pool.subset(aside),
                                      noise, method, opt.alpha, given)]
        if back.size:
            returned = set(kept[back].tolist())
            outliers = [o for o in outliers if o.index not in returned]
            local = np.sort(np.concatenate([local, back]))
            final = fit(chosen.model, pool.subset(local), spec, start=final.model)
            noise = robust.fit_noise(final, chosen.model, pool, chosen.spec)
    found = robust.find_outliers(final.model, pool.subset(local), noise, method, opt.alpha)
    if not found:
        return final, local, outliers
    outliers = outliers + robust.reindexed(found, kept[local])
    if len(outliers) > _cap(opt, given):
        raise _too_many(len(outliers), given, opt, chosen.model, pool, final)
    local = np.delete(local, [o.index for o in found])
    return fit(chosen.model, pool.subset(local), spec, start=final.model), local, outliers
