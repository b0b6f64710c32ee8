"""One fit of one fully specified model: Levenberg–Marquardt on the spatial error of
eq. (5).

Each iteration linearises y = vee(log(g_meas g⁻¹)) ≈ A B x with the Jacobian A of
eqs. (3)/(8)/(36) and an error basis B, solves the whitened, column-scaled
least-squares step, and updates the model exactly: ξₖ ← Ad_{exp(δηₖ)} ξₖ,
Γ ← exp(δη_Γ) Γ, r ← r + δr, h ← h + δh. B is the method's basis (``core.fit.spec``);
the constrained method steps in its restriction to the tangent space of the relations
at the current model (``bases.Tangent``, one small SVD) and restores them after each
step (``retraction``); the projection method steps freely and projects (III).

The residuals are whitened with the measurement noise (``core.measurement.noise``):
stated (``noise="fixed"``) or estimated from the residuals by variance components and
refitted until they settle (``noise="auto"``), in the frame where the noise lives.

:func:`fit` decides nothing: the compliance term is fitted when the model carries one,
and every automatic choice is made above it (``core.choice``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.errors import ModelError
from poe_calibration.core.fit import bases
from poe_calibration.core.fit.prior import Prior
from poe_calibration.core.fit.problem import (
    Linearisation,
    Point,
    Problem,
    ratio_pitch_masks,
    stated_noise,
)
from poe_calibration.core.fit.solver import levenberg_marquardt, numerical_rank, warm_start
from poe_calibration.core.fit.spec import RELATION_METHODS, Fit, FitSpec, check_spec
from poe_calibration.core.measurement import check_targets, sanity
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.residuals import residual_stats
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model import compliance as compliance_model
from poe_calibration.core.model.constraints import Relations, check_nominal, project, violation
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]


def _check_targets(model: Model, samples: Samples) -> None:
    """Position-only samples need targets in the model, and markers among them (targets
    no sample sees are check targets, carried through: ``core.measurement.check_targets``)."""
    if samples.markers is None:
        return
    k = len(model.targets)
    if k == 0:
        raise ModelError("the samples are target positions but the model has no targets "
                         "section (the tool-frame positions of the reflectors)")
    bad = samples.markers[(samples.markers < 0) | (samples.markers >= k)]
    if bad.size:
        raise ModelError(f"marker {int(bad[0])} is not a target of the model (it has {k})")


@single_blas_thread
def fit(model: Model, samples: Samples, spec: FitSpec | None = None,
        weights: Array | None = None, start: Model | None = None, *,
        noise: noise_model.Noise | None = None) -> Fit:
    """Fit ``model`` (with its compliance term, if it carries one) to ``samples``
    (joint names must be the model's) as ``spec`` says.

    ``weights`` (m,) scale each sample's whitened residual squared (robust fits).
    ``start``: a fit of the same samples to start from: for the constrained method a
    free fit (computed here when not given), for the others a solution of this very
    problem, e.g. on other samples (a fold of a held-out check).
    ``noise``: the noise to start the estimation from (``noise="auto"``) or to whiten
    with (``"fixed"``) instead of the stated one, e.g. an earlier fit's estimate.

    The constrained method starts from the free solution moved onto the relations
    (``warm_start``) in the metric of the free Jacobian. The free problem is nearly
    linear and its solution makes the cost's gradient vanish, so that move is the
    constrained Gauss–Newton step from it: one or two constrained iterations finish.
    With ``noise="auto"`` each refit starts from the previous solution. Targets of the
    model that no sample sees are carried through as check targets
    (``core.measurement.check_targets``).
    """
    spec = spec or FitSpec()
    check_spec(spec)
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    if model.compliance is not None and not model.compliance.size:
        model = replace(model, compliance=None)
    _check_targets(model, samples)
    if samples.position_only and np.unique(samples.target_index).size < len(model.targets):
        return _with_check_targets(model, samples, spec, weights, start, noise)
    if spec.check_scale:
        sanity.check_scale(model, samples)
    iterations = [0]
    last: list[Point] = []  # where the latest fit ended

    def run(nz: noise_model.Noise, warm: Point | None) -> tuple[Fit, Array, Array, Point]:
        # the redundancy numbers take the fit's last Jacobian: at its final point or one
        # converged step before it, which changes them by nothing that matters
        result, point, jac = _fit(model, samples, spec, nz, weights, start,
                                  None if warm is None else warm.chain)
        iterations[0] += result.iterations
        last[:] = [point]
        return result, point.residual.reshape(len(samples), -1), jac, point

    if spec.weighting != "whiten":
        result = _fit(model, samples, spec, noise or stated_noise(model, samples), weights,
                      start, None)[0]
        return replace(result, sigma_position=float("nan"), sigma_orientation=float("nan"))
    frames, choice = _noise_frames(model, samples, spec, noise)
    nz = (replace(noise, frame=frames[0]) if noise is not None else
          stated_noise(model, samples, spec.sigma_position, spec.sigma_orientation, frames[0]))
    if spec.noise == "fixed":
        result, est = noise_model.fixed(run, nz, samples, choice)
    else:
        result, est = noise_model.estimate(run, nz, samples, choice)
    if len(frames) > 1:
        result, est = _other_frame(run, samples, result, est, last[0])
    return replace(result, noise=est, sigma_position=est.noise.sigma_position,
                   sigma_orientation=est.noise.sigma_orientation, iterations=iterations[0])


def _with_sigma(comp: compliance_model.Compliance,
                state: Linearisation) -> compliance_model.Compliance:
    """The coefficients with their standard deviations: the last c diagonal entries of
    (JᵀJ)⁻¹ of the whitened Jacobian at the solution (the noise is the estimated one,
    so no variance factor is applied)."""
    jtj = state.normal_equations()[0]
    cov = np.linalg.pinv(jtj)[-comp.size:, -comp.size:]
    return comp.with_coefficients(comp.coefficients, np.sqrt(np.clip(np.diag(cov), 0, None)))


def _other_frame(run: noise_model.Fit[Fit], samples: Samples, result: Fit,
                 est: noise_model.Estimate, point: Point) -> tuple[Fit, noise_model.Estimate]:
    """The measurement-frame estimate, or the tool frame's where it explains the
    residuals better (a higher likelihood).

    The tool frame is fitted only when the residuals of the measurement-frame solution,
    with each frame's variance components at their maximum for them, do not already
    favour the measurement frame by more than twice the parameter count, the most a
    refit in the other frame's weighting could gain on −2 log L."""
    here, _ = noise_model.profile(est.noise, samples, point.error, est.noise.frame)
    there, start = noise_model.profile(est.noise, samples, point.error, "tool")
    if there - here > 2 * result.parameters:
        return result, replace(est, frame_choice=(
            f"likelihood: the residuals favour {est.noise.frame} over tool "
            f"(-2 log L lower by {there - here:.4g} at the same solution)"))
    if est.mode == "fixed":
        other, other_est = noise_model.fixed(run, replace(est.noise, frame="tool"), samples,
                                             "")
    else:
        other, other_est = noise_model.estimate(run, start, samples, "", warm=point)
    better = other_est.neg2_log_likelihood < est.neg2_log_likelihood
    win, lose = (other_est, est) if better else (est, other_est)
    sentence = (f"likelihood: {win.noise.frame} over {lose.noise.frame} (-2 log L "
                f"{win.neg2_log_likelihood:.6g} vs {lose.neg2_log_likelihood:.6g})")
    return (other, replace(other_est, frame_choice=sentence)) if better else (
        result, replace(est, frame_choice=sentence))


def _noise_frames(model: Model, samples: Samples, spec: FitSpec,
                  noise: noise_model.Noise | None) -> tuple[tuple[str, ...], str]:
    """The noise frames to try, and why: given, the model's, or (auto) both."""
    if noise is not None and spec.noise_frame in (None, noise.frame):
        return (noise.frame,), "as the noise given"
    if spec.noise_frame in noise_model.NOISE_FRAMES:
        return (str(spec.noise_frame),), "given"
    stated = model.measurement.noise_frame if model.measurement is not None else None
    if spec.noise_frame is None and stated is not None:
        return (stated,), "the model's measurement.noise_frame"
    if samples.position_only:
        return ("measurement",), "target positions: the measurement frame"
    if samples.covariance is not None:
        return ("measurement",), "default for per-sample covariances"
    if spec.noise_frame == "auto" or spec.noise == "auto":
        return noise_model.NOISE_FRAMES, "likelihood"
    return ("measurement",), "default"


def _with_check_targets(model: Model, samples: Samples, spec: FitSpec, weights: Array | None,
                        start: Model | None, noise: noise_model.Noise | None) -> Fit:
    """Fit the measured targets only, then carry the others (``core.measurement.check_targets``)."""
    sub, measured, seen = check_targets.measured_only(model, samples)
    sub_start = None if start is None else check_targets.measured_only(start, samples)[0]
    sub_noise = None if noise is None else replace(
        noise, position=np.atleast_2d(noise.position)[seen]
        if np.atleast_2d(noise.position).shape[0] == len(model.targets) else noise.position)
    result = fit(sub, measured, spec, weights, sub_start, noise=sub_noise)
    carried = tuple(t.name for i, t in enumerate(model.targets) if i not in set(seen.tolist()))
    est = result.noise
    if est is not None:  # a check target's σ: the measured targets' (RMS), never estimated
        pos = np.full((len(model.targets), 3), est.noise.sigma_position)
        pos[seen] = np.atleast_2d(est.noise.position)
        est = replace(est, noise=replace(est.noise, position=pos))
    return replace(result, model=check_targets.carry(model, result.model, seen),
                   check_targets=carried, noise=est)


def _fit(model: Model, samples: Samples, spec: FitSpec, noise: noise_model.Noise,
         weights: Array | None, start: Model | None,
         warm: Chain | None) -> tuple[Fit, Point, Array]:
    """One fit with a given noise; ``warm``: a solution to start from (a refit with other
    noise), else ``start`` (constrained: a free solution to move onto the relations),
    else the nominal model (constrained: its free solution)."""
    unprojected = chain = Chain.from_model(model)
    uses_relations = spec.method in RELATION_METHODS
    rel = Relations.from_model(model) if uses_relations else Relations.NONE
    if uses_relations:
        check_nominal(model, chain, rel)
        chain = project(chain, rel)  # the very chain when it satisfies them already
    nominal = chain  # the residuals "before" are the nominal model's (on the relations)
    iterations = 0
    prior = None if spec.prior is None else Prior.of(nominal, *spec.prior)
    problem = Problem(samples, spec.weighting, noise, spec.method, rel,
                      ratio_pitch_masks(model), weights, prior)
    first = None  # the first point evaluated
    constrained = spec.method == "constrained" and not rel.empty
    if constrained:
        problem.relation_rank = bases.relation_count(nominal, rel)
    if warm is not None:
        chain = warm
    elif constrained and spec.warm_start:
        chain, iterations, first = warm_start(problem, unprojected, spec, samples, model, start)
    elif start is not None:
        chain = Chain.from_model(start)
    run = levenberg_marquardt(problem, chain, spec, samples, model)
    first = first or run.start
    # the residuals before: of the first point when the fit started from the nominal model
    before = (problem.stats(first) if first is not None and first.chain is nominal
              else residual_stats(nominal, samples))
    chain, basis, sv = run.point.chain, run.basis, run.singular_values
    assert run.state is not None, "the Levenberg-Marquardt loop linearises at least once"
    point, jac = run.point, run.state.basis_jacobian()
    if spec.method == "projection":
        chain = project(chain, rel)
        point = problem.evaluate(chain)
        after = residual_stats(chain, samples)
    else:
        after = problem.stats(run.point)
    rank, threshold = numerical_rank(sv)
    if chain.compliance is not None and chain.compliance.size:
        chain = replace(chain, compliance=_with_sigma(chain.compliance, run.state))
    return Fit(
        model=model.with_chain(chain), method=spec.method, weighting=spec.weighting,
        samples_used=len(samples), parameters=run.state.size,
        rank=rank, iterations=iterations + run.iterations,
        converged=run.converged, reason=run.reason, before=before, after=after,
        singular_values=sv,
        constraint_violation=violation(chain, rel) if uses_relations else 0.0,
        basis_composed=basis.composed, cost_history=run.history,
        sigma_position=noise.sigma_position, sigma_orientation=noise.sigma_orientation,
        rank_threshold=threshold, position_only=samples.position_only,
        prior=spec.prior), point, jac
