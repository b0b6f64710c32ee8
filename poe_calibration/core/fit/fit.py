"""Identification: Levenberg–Marquardt on the spatial error of eq. (5).

Each iteration linearises y = vee(log(g_meas g⁻¹)) ≈ A B x with the Jacobian A of
eqs. (3)/(8)/(36) and an error basis B, solves the whitened, column-scaled
least-squares step, and updates the model exactly: ξₖ ← Ad_{exp(δηₖ)} ξₖ,
Γ ← exp(δη_Γ) Γ, r ← r + δr, h ← h + δh. B is the free basis; the constrained method
steps in its restriction to the tangent space of the relations at the current model
(``bases.Tangent``, one small SVD) and restores them after each step
(``retraction``); the projection method steps freely and projects (III).

The residuals are whitened with the measurement noise (``core.measurement.noise``): stated
(``noise="fixed"``) or estimated from the residuals by variance components and refitted
until they settle (``noise="auto"``, the default), in the frame where the noise lives.

Convergence: the scaled step is below ``xtol``, an accepted step lowers the cost by
less than ``ftol`` of itself, the next step is predicted to, or (free method) the
decrease still to come, extrapolated from the last two, is below ``ftol`` of the cost;
else at ``max_iter`` the result says it did not converge. A trial point is evaluated
by its residual alone; the Jacobian is formed only when the fit goes on from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.errors import ConfigError, ModelError
from poe_calibration.core.fit import bases
from poe_calibration.core.fit.prior import Prior
from poe_calibration.core.fit.problem import (
    Linearisation,
    Point,
    Problem,
    Sigma,
    linearised,
    ratio_pitch_masks,
    sample_residuals,
    stated_noise,
)
from poe_calibration.core.measurement import check_targets, sanity
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.residuals import ResidualStats, residual_stats
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model import compliance as compliance_model
from poe_calibration.core.model.constraints import Relations, check_nominal, project, violation
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

if TYPE_CHECKING:
    from poe_calibration.core.choice.method_choice import MethodChoice
    from poe_calibration.core.choice.selection import Selection
from poe_calibration.core.fit.solver import (
    METHOD_FTOL,
    RANK_TOLERANCE,
    levenberg_marquardt,
    needed_samples,
    numerical_rank,
    poorly_excited,
    warm_start,
)

__all__ = ["METHODS", "METHOD_FTOL", "NOISE_FRAME_CHOICES", "RANK_TOLERANCE", "WEIGHTINGS",
           "Method", "Options", "ResidualStats", "Result", "Weighting", "identify",
           "linearised", "needed_samples", "numerical_rank", "poorly_excited",
           "ratio_pitch_masks", "residual_stats", "sample_residuals", "stated_noise"]

Array = NDArray[np.float64]
Method = Literal["free", "constrained", "projection", "auto"]
Weighting = Literal["whiten", "none"]
METHODS: tuple[str, ...] = ("free", "constrained", "projection")
METHOD_CHOICES: tuple[str, ...] = (*METHODS, "auto")  # auto: core.choice.method_choice
WEIGHTINGS: tuple[str, ...] = ("whiten", "none")
NOISE_FRAME_CHOICES: tuple[str, ...] = (*noise_model.NOISE_FRAMES, "auto")


@dataclass(frozen=True)
class Options:
    """Identification settings, plain values a node or a command line passes through.

    ``sigma_*``: the noise to whiten with, one number or three per axis (default: the
    model's measurement section). ``noise``: ``auto`` estimates the noise from the
    residuals (starting from those sigmas), ``fixed`` keeps them. ``noise_frame``:
    ``measurement`` or ``tool`` (``core.measurement.noise``); None takes the model's
    ``measurement.noise_frame``, and where that is not stated either ``auto`` picks
    the more likely of the two for full poses (``measurement`` otherwise); ``auto``
    asks for that choice explicitly. ``check_scale``: refuse samples whose units or
    frame cannot be the model's (``core.measurement.sanity``). ``compliance``: the joint-compliance
    term under gravity (``core.model.compliance``): ``off`` fits the geometry alone, ``on``
    adds the term (the model's, else unit masses placed from the geometry), ``auto``
    keeps it only when a nested test and a k-fold held-out comparison both favour it
    (``core.choice.selection``); None takes the model file's mode, else ``off``. ``gravity``:
    the gravity direction in the measurement frame (default the model's, else −z).
    ``prior``: tolerances (model length unit, rad) of how far the robot may be from the
    nominal model: the regularised (MAP) fit of ``core.fit.prior``; None: none.
    """

    method: Method = "free"
    weighting: Weighting = "whiten"
    sigma_position: Sigma = None
    sigma_orientation: Sigma = None
    max_iter: int = 60
    warm_start: bool = True  # constrained: start from the free solution on the relations
    xtol: float = 1e-11
    ftol: float | None = None  # default 1e-10; projection 1e-5 (see METHOD_FTOL)
    noise: str = "auto"
    noise_frame: str | None = None
    check_scale: bool = True
    compliance: str | None = None
    gravity: tuple[float, float, float] | None = None
    prior: tuple[float, float] | None = None  # MAP: (length tolerance, angle tolerance)


@dataclass(frozen=True)
class Result:
    """What an identification gives back."""

    model: Model
    method: Method
    weighting: Weighting
    samples_used: int
    parameters: int  # columns of the error basis
    rank: int  # numerical rank of the whitened Jacobian in that basis
    iterations: int
    converged: bool
    reason: str
    before: ResidualStats
    after: ResidualStats
    singular_values: Array  # of the whitened Jacobian with unit-norm columns
    constraint_violation: float
    basis_composed: bool  # constrained: False, the fit steps in the tangent basis (Tangent)
    cost_history: list[float] = field(default_factory=list)
    sigma_position: float = float("nan")  # the noise the residuals were whitened with
    sigma_orientation: float = float("nan")  # (RMS over axes and targets)
    noise: noise_model.Estimate | None = None  # how that noise came about
    check_targets: tuple[str, ...] = ()  # targets carried through, never measured
    rank_threshold: float = float("nan")  # singular values above it count in ``rank``
    position_only: bool = False  # fitted to target positions (3 rows a sample)
    compliance: Selection | None = None  # how the compliance term was chosen (auto)
    method_choice: MethodChoice | None = None  # what method auto compared and chose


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



def _check_options(opt: Options) -> None:
    """Every option value is one the fit knows, before any work: a bad one is a
    :class:`ConfigError` naming the option (the CLI and the node exit 2 with it)."""
    if opt.method not in METHOD_CHOICES:
        raise ConfigError(f"unknown method {opt.method!r}; expected one of "
                          f"{', '.join(METHOD_CHOICES)}")
    if opt.weighting not in WEIGHTINGS:
        raise ConfigError(f"unknown weighting {opt.weighting!r}; expected whiten or none")
    if opt.noise not in noise_model.NOISE_MODES:
        raise ConfigError(f"unknown noise {opt.noise!r}; expected one of "
                          f"{', '.join(noise_model.NOISE_MODES)}")
    if opt.compliance is not None and opt.compliance not in compliance_model.MODES:
        raise ConfigError(f"unknown compliance {opt.compliance!r}; expected one of "
                          f"{', '.join(compliance_model.MODES)}")
    if opt.noise_frame is not None and opt.noise_frame not in NOISE_FRAME_CHOICES:
        raise ConfigError(f"unknown noise frame {opt.noise_frame!r}; expected one of "
                          f"{', '.join(NOISE_FRAME_CHOICES)}")
    if opt.gravity is not None:  # checked here: compliance auto reads a failure as no term
        compliance_model.unit_gravity(opt.gravity)


@single_blas_thread
def identify(model: Model, samples: Samples, options: Options | None = None,
             weights: Array | None = None, start: Model | None = None, *,
             noise: noise_model.Noise | None = None) -> Result:
    """Calibrate ``model`` from ``samples`` (joint names must be the model's).

    ``weights`` (m,) scale each sample's whitened residual squared (robust fits).
    ``start``: a free fit of the same samples to warm-start the constrained method
    from (it is computed here when not given).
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
    opt = options or Options()
    _check_options(opt)
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    if opt.method == "auto":
        from poe_calibration.core.choice.method_choice import choose_method

        return choose_method(model, samples, opt, weights, noise)
    mode = opt.compliance or model.compliance_mode or "off"
    if mode == "auto":
        from poe_calibration.core.choice.selection import choose_compliance

        return choose_compliance(model, samples, opt, weights, noise)
    model = with_compliance(model, samples, mode, opt.gravity)
    _check_targets(model, samples)
    if samples.position_only and np.unique(samples.target_index).size < len(model.targets):
        return _with_check_targets(model, samples, opt, weights, start, noise)
    if opt.check_scale:
        sanity.check_scale(model, samples)
    iterations = [0]
    last: list[Point] = []  # where the latest fit ended

    def fit(nz: noise_model.Noise, warm: Point | None) -> tuple[Result, Array, Array, Point]:
        # the redundancy numbers take the fit's last Jacobian: at its final point or one
        # converged step before it, which changes them by nothing that matters
        result, point, jac = _fit(model, samples, opt, nz, weights, start,
                                  None if warm is None else warm.chain)
        iterations[0] += result.iterations
        last[:] = [point]
        return result, point.residual.reshape(len(samples), -1), jac, point

    if opt.weighting != "whiten":
        result = _fit(model, samples, opt, noise or stated_noise(model, samples), weights,
                      start, None)[0]
        return replace(result, sigma_position=float("nan"), sigma_orientation=float("nan"))
    frames, choice = _noise_frames(model, samples, opt, noise)
    nz = (replace(noise, frame=frames[0]) if noise is not None else
          stated_noise(model, samples, opt.sigma_position, opt.sigma_orientation, frames[0]))
    if opt.noise == "fixed":
        result, est = noise_model.fixed(fit, nz, samples, choice)
    else:
        result, est = noise_model.estimate(fit, nz, samples, choice)
    if len(frames) > 1:
        result, est = _other_frame(fit, samples, result, est, last[0])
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


def with_compliance(model: Model, samples: Samples, mode: str,
                    gravity: tuple[float, float, float] | None = None) -> Model:
    """The model to fit: without a compliance term (``off``), or with the model's term
    (else unit masses from the geometry, ``on``) cut to the terms these samples can tell
    from joint offsets (``compliance.active``); gravity given here replaces the term's."""
    if mode == "off":
        return replace(model, compliance=None)
    comp = model.compliance
    if comp is None:
        comp = compliance_model.from_geometry(
            model, None if gravity is None else np.asarray(gravity, dtype=float))
    elif gravity is not None:
        comp = replace(comp, gravity=compliance_model.unit_gravity(gravity), _memo=[])
    comp, _ = compliance_model.active(comp, samples.theta)
    if not comp.size:
        raise ConfigError("compliance on: no joint of this model carries a gravity torque "
                           "that varies over the samples (every loaded axis is parallel "
                           "to gravity, or the gravity direction is wrong)",
                           source="compliance")
    return replace(model, compliance=comp)


def _other_frame(fit: noise_model.Fit[Result], samples: Samples, result: Result,
                 est: noise_model.Estimate, point: Point) -> tuple[Result, noise_model.Estimate]:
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
        other, other_est = noise_model.fixed(fit, replace(est.noise, frame="tool"), samples,
                                             "")
    else:
        other, other_est = noise_model.estimate(fit, start, samples, "", warm=point)
    better = other_est.neg2_log_likelihood < est.neg2_log_likelihood
    win, lose = (other_est, est) if better else (est, other_est)
    sentence = (f"likelihood: {win.noise.frame} over {lose.noise.frame} (-2 log L "
                f"{win.neg2_log_likelihood:.6g} vs {lose.neg2_log_likelihood:.6g})")
    return (other, replace(other_est, frame_choice=sentence)) if better else (
        result, replace(est, frame_choice=sentence))


def _noise_frames(model: Model, samples: Samples, opt: Options,
                  noise: noise_model.Noise | None) -> tuple[tuple[str, ...], str]:
    """The noise frames to try, and why: given, the model's, or (auto) both."""
    if noise is not None and opt.noise_frame in (None, noise.frame):
        return (noise.frame,), "as the noise given"
    if opt.noise_frame in noise_model.NOISE_FRAMES:
        return (opt.noise_frame,), "given"
    stated = model.measurement.noise_frame if model.measurement is not None else None
    if opt.noise_frame is None and stated is not None:
        return (stated,), "the model's measurement.noise_frame"
    if samples.position_only:
        return ("measurement",), "target positions: the measurement frame"
    if samples.covariance is not None:
        return ("measurement",), "default for per-sample covariances"
    if opt.noise_frame == "auto" or opt.noise == "auto":
        return noise_model.NOISE_FRAMES, "likelihood"
    return ("measurement",), "default"


def _with_check_targets(model: Model, samples: Samples, opt: Options, weights: Array | None,
                        start: Model | None, noise: noise_model.Noise | None) -> Result:
    """Fit the measured targets only, then carry the others (``core.measurement.check_targets``)."""
    sub, measured, seen = check_targets.measured_only(model, samples)
    sub_start = None if start is None else check_targets.measured_only(start, samples)[0]
    sub_noise = None if noise is None else replace(
        noise, position=np.atleast_2d(noise.position)[seen]
        if np.atleast_2d(noise.position).shape[0] == len(model.targets) else noise.position)
    result = identify(sub, measured, opt, weights, sub_start, noise=sub_noise)
    carried = tuple(t.name for i, t in enumerate(model.targets) if i not in set(seen.tolist()))
    est = result.noise
    if est is not None:  # a check target's σ: the measured targets' (RMS), never estimated
        pos = np.full((len(model.targets), 3), est.noise.sigma_position)
        pos[seen] = np.atleast_2d(est.noise.position)
        est = replace(est, noise=replace(est.noise, position=pos))
    return replace(result, model=check_targets.carry(model, result.model, seen),
                   check_targets=carried, noise=est)


def _fit(model: Model, samples: Samples, opt: Options, noise: noise_model.Noise,
         weights: Array | None, start: Model | None,
         warm: Chain | None) -> tuple[Result, Point, Array]:
    """One identification with a given noise; ``warm``: a solution to start from (a
    refit with other noise), else the nominal model (constrained: its free solution)."""
    unprojected = chain = Chain.from_model(model)
    # the free method uses no relations
    rel = Relations.from_model(model) if opt.method != "free" else Relations.NONE
    if opt.method != "free":
        check_nominal(model, chain, rel)
        chain = project(chain, rel)  # the very chain when it satisfies them already
    nominal = chain  # the residuals "before" are the nominal model's (on the relations)
    masks = ratio_pitch_masks(model)
    iterations = 0
    prior = None if opt.prior is None else Prior.of(nominal, *opt.prior)
    problem = Problem(samples, opt.weighting, noise, opt.method, rel, masks, weights, prior)
    first = None  # the first point evaluated
    if opt.method == "constrained" and not rel.empty:
        problem.relation_rank = bases.relation_count(nominal, rel)
    if warm is not None:
        chain = warm
    elif opt.method == "constrained" and opt.warm_start and not rel.empty:
        chain, iterations, first = warm_start(problem, unprojected, opt, samples, model, start)
    run = levenberg_marquardt(problem, chain, opt, samples, model)
    first = first or run.start
    # the residuals before: of the first point when the fit started from the nominal model
    before = (problem.stats(first) if first is not None and first.chain is nominal
              else residual_stats(nominal, samples))
    chain, basis, sv = run.point.chain, run.basis, run.singular_values
    assert run.state is not None, "the Levenberg-Marquardt loop linearises at least once"
    point, jac = run.point, run.state.basis_jacobian()
    if opt.method == "projection":
        chain = project(chain, rel)
        point = problem.evaluate(chain)
        after = residual_stats(chain, samples)
    else:
        after = problem.stats(run.point)
    rank, threshold = numerical_rank(sv)
    if chain.compliance is not None and chain.compliance.size:
        chain = replace(chain, compliance=_with_sigma(chain.compliance, run.state))
    return Result(
        model=model.with_chain(chain), method=opt.method, weighting=opt.weighting,
        samples_used=len(samples), parameters=run.state.size,
        rank=rank, iterations=iterations + run.iterations,
        converged=run.converged, reason=run.reason, before=before,
        after=after,
        singular_values=sv,
        constraint_violation=violation(chain, rel) if opt.method != "free" else 0.0,
        basis_composed=basis.composed, cost_history=run.history,
        sigma_position=noise.sigma_position, sigma_orientation=noise.sigma_orientation,
        rank_threshold=threshold, position_only=samples.position_only), point, jac
