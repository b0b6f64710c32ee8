"""Closed-form measurement-frame and tool-frame estimation before identification.

A nominal model is usually written in the robot's base frame, while the samples are in
the instrument's frame (a camera, a tracker, a board). With X the instrument←base
transform and Y a tool correction, the samples satisfy

    g_meas,k ≈ X · g_nom(θₖ) · Y                                      (∗)

so the model X · g_nom(θ) · Y is a good start for the Levenberg–Marquardt iterations of
eq. (5): identification is linearised at the model and needs errors small enough for
the spatial error log(g_meas g⁻¹) to be near-linear. (∗) is the AX = YB problem
(robot-world/hand-eye): with Fₖ = g_nom(θₖ), Gₖ = g_meas,k and W = X⁻¹,

    Fₖ Y = W Gₖ.

Rotations: R_F R_Y − R_W R_G = 0 is linear in vec(R_Y), vec(R_W) (Kronecker form,
(I ⊗ R_F) vec R_Y − (R_Gᵀ ⊗ I) vec R_W = 0); the null vector of the stacked system is
scaled, signed to det > 0 and projected onto SO(3) (the nearest rotation, by SVD).
Translations: R_F t_Y − t_W = R_W t_G − t_F, linear least squares. An optional
Gauss–Newton refinement (scipy least_squares on the whitened residual) then polishes X
and Y. After :func:`apply_frames` (ξₖ ← Ad_X ξₖ, Γ ← X Γ Y, eq. 1 with g_new(θ) =
X g_nom(θ) Y) every twist and the tool are in the instrument frame.

Target positions (a laser tracker's reflectors, x = g tₖ) carry no orientation: with
the nominal target offsets tₖ the nominal model predicts points pⱼ = g_nom(θⱼ) tₖ in
the base frame and the measured points satisfy xⱼ ≈ X pⱼ, a rigid point-set
registration solved in closed form (Kabsch, ``Rotation.align_vectors`` on the centred
points), then polished by least squares together with the measured targets' tool-frame
positions (targets no sample sees move with their rigid change,
``core.measurement.check_targets``). Y
stays the identity: a tool correction is a change of every target.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import InsufficientDataError, ModelError
from poe_calibration.core.measurement import sanity
from poe_calibration.core.measurement.check_targets import rigid_change
from poe_calibration.core.measurement.residuals import ResidualStats
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.compliance import DEFAULT_GRAVITY
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FramesEstimate:
    """The estimated frames and how well X · g_nom(θ) · Y fits the samples."""

    base: Array  # (4, 4) X: instrument ← model base
    tool: Array  # (4, 4) Y: applied on the right of the nominal tool
    before: ResidualStats  # nominal model as is
    after: ResidualStats  # X · g_nom · Y
    closed_form: ResidualStats  # the linear solution, before refinement
    refined: bool
    targets: Array | None = None  # (K, 3) target positions (tool frame), target positions


def _rotation(m: Array) -> Array:
    """The rotation nearest a 3×3 matrix (scaled to det > 0 first)."""
    m = np.asarray(m, dtype=float)
    det = np.linalg.det(m)
    if abs(det) < 1e-300:
        raise InsufficientDataError("the samples do not determine the frame rotations "
                                    "(degenerate rotation system)")
    u, _, vt = np.linalg.svd(m * np.sign(det))
    u[:, 2] *= np.sign(np.linalg.det(u @ vt))  # det +1: the nearest rotation
    return u @ vt


def closed_form(nominal: Array, measured: Array) -> tuple[Array, Array]:
    """X, Y of (∗) from nominal poses Fₖ and measured poses Gₖ, (m, 4, 4) each.

    The rotations solve R_F R_Y = R_W R_G in the least-squares sense: the null vector
    of the (9m × 18) stacked Kronecker system, from its thin SVD (linear in m: a full
    SVD would build a 9m × 9m factor, gigabytes at a few thousand samples)."""
    m = nominal.shape[0]
    rf, rg = nominal[:, :3, :3], measured[:, :3, :3]
    eye = np.eye(3)
    # column-major vec: vec(A R B) = (Bᵀ ⊗ A) vec(R); I ⊗ R_F and R_Gᵀ ⊗ I per sample
    left = np.einsum("ij,kab->kiajb", eye, rf).reshape(m, 9, 9)
    right = np.einsum("kji,ab->kiajb", rg, eye).reshape(m, 9, 9)
    rows = np.concatenate([left, -right], axis=2).reshape(9 * m, 18)
    _, s, vt = np.linalg.svd(rows, full_matrices=False)
    sol = vt[-1]
    if len(s) >= 18 and s[-2] < 1e-9 * s[0]:
        raise InsufficientDataError(
            "the samples' orientations do not determine the frame rotations (their "
            "rotations span too little): add samples moving more joints",
            needed=3, have=m)
    r_y = _rotation(sol[:9].reshape(3, 3, order="F"))
    r_w = _rotation(sol[9:].reshape(3, 3, order="F"))
    # translations: R_F t_Y − t_W = R_W t_G − t_F
    a = np.concatenate([rf, np.broadcast_to(-eye, rf.shape)], axis=2).reshape(3 * m, 6)
    b = (measured[:, :3, 3] @ r_w.T - nominal[:, :3, 3]).ravel()
    t, *_ = np.linalg.lstsq(a, b, rcond=None)
    y = np.eye(4)
    y[:3, :3], y[:3, 3] = r_y, t[:3]
    w = np.eye(4)
    w[:3, :3], w[:3, 3] = r_w, t[3:]
    return se3.inverse(w), y


def _residual(params: Array, nominal: Array, measured: Array, sigma_p: float,
              sigma_o: float) -> Array:
    """Whitened tool-position and orientation errors of X · g_nom · Y."""
    x, y = se3.exp(params[:6]), se3.exp(params[6:])
    model = x @ nominal @ y
    rot = measured[:, :3, :3] @ np.swapaxes(model[:, :3, :3], 1, 2)
    dp = measured[:, :3, 3] - model[:, :3, 3]
    rotvec = se3.log_rt(rot, np.zeros((len(rot), 3)))[:, 3:]
    return np.concatenate([dp / sigma_p, rotvec / sigma_o], axis=1).ravel()


def estimate_frames(model: Model, samples: Samples, *, refine: bool = True,
                    sigma_position: float | tuple[float, ...] | None = None,
                    sigma_orientation: float | tuple[float, ...] | None = None,
                    check_scale: bool = True) -> FramesEstimate:
    """X and Y of (∗) for ``model`` and ``samples`` (model length unit): full poses, or
    target positions (then X alone, by point-set registration).

    The closed form needs at least 3 samples with rotations about two non-parallel
    directions (targets: 3 predicted points not on one line). ``refine`` polishes it by
    nonlinear least squares on positions and orientations weighted by the sigmas
    (default: the model's measurement noise; one number each, the RMS of per-axis
    values). ``check_scale``: first refuse samples on another scale than the model
    (a unit mistake, ``core.measurement.sanity``).
    """
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    if len(samples) < 3:
        raise InsufficientDataError(f"{len(samples)} samples: the frames need at least 3",
                                    needed=3, have=len(samples))
    if check_scale:
        sanity.check_scale(model, samples, frames=False)
    if samples.position_only:
        return _point_frames(model, samples, refine)
    nominal = Chain.from_model(model).forward(samples.theta)
    measured = samples.poses
    x, y = closed_form(nominal, measured)
    before = ResidualStats.of(measured, nominal)
    closed = ResidualStats.of(measured, x @ nominal @ y)
    if refine:
        from scipy.optimize import least_squares

        meas = model.default_measurement()
        sp = _one(sigma_position) or meas.sigma_position
        so = _one(sigma_orientation) or meas.sigma_orientation
        x0 = np.concatenate([se3.log(x), se3.log(y)])
        fit = least_squares(_residual, x0, args=(nominal, measured, sp, so), method="lm",
                            xtol=1e-14, ftol=1e-14)
        x_r, y_r = se3.exp(fit.x[:6]), se3.exp(fit.x[6:])
        refined_stats = ResidualStats.of(measured, x_r @ nominal @ y_r)
        x, y = x_r, y_r
        after = refined_stats
    else:
        after = closed
    return FramesEstimate(base=x, tool=y, before=before, after=after, closed_form=closed,
                          refined=refine)


def _one(sigma: float | tuple[float, ...] | None) -> float | None:
    """One σ for the polish: the RMS of per-axis values."""
    return None if sigma is None else float(np.sqrt(np.mean(np.square(sigma))))


def register_points(measured: Array, predicted: Array) -> Array:
    """X (4, 4) minimising Σ |xⱼ − X pⱼ|² (Kabsch on the centred points)."""
    cx, cp = measured.mean(axis=0), predicted.mean(axis=0)
    spread = np.linalg.svd(predicted - cp, compute_uv=False)
    if spread.size < 2 or spread[1] <= 1e-9 * max(spread[0], 1e-300):
        raise InsufficientDataError(
            "the model puts the measured targets on one line: the frame's rotation is not "
            "determined; add samples moving more joints", needed=3, have=len(measured))
    from scipy.spatial.transform import Rotation

    rot = Rotation.align_vectors(measured - cx, predicted - cp)[0].as_matrix()
    x = np.eye(4)
    x[:3, :3], x[:3, 3] = rot, cx - rot @ cp
    return x


def _point_stats(measured: Array, predicted: Array) -> ResidualStats:
    d = measured - predicted
    return ResidualStats.of_squares(se3.dot(d, d), None)


def _point_frames(model: Model, samples: Samples, refine: bool) -> FramesEstimate:
    """X for target positions: registration of the measured to the predicted points."""
    if not model.targets:
        raise ModelError("the samples are target positions but the model has no targets "
                         "section (the tool-frame positions of the reflectors)")
    if samples.target_index.max(initial=0) >= len(model.targets):
        raise ModelError(f"marker {int(samples.target_index.max())} is not a target of the model "
                         f"(it has {len(model.targets)})")
    predicted = Chain.from_model(model).points(samples.theta, samples.target_index)[0]
    measured = samples.positions
    x = register_points(measured, predicted)
    closed = after = _point_stats(measured, predicted @ x[:3, :3].T + x[:3, 3])
    targets = None
    if refine:
        x, targets, after = _polish_points(model, samples, x)
    return FramesEstimate(base=x, tool=np.eye(4), before=_point_stats(measured, predicted),
                          after=after, closed_form=closed, refined=refine, targets=targets)


def _polish_points(model: Model, samples: Samples,
                   x: Array) -> tuple[Array, Array, ResidualStats]:
    """X and the measured targets' positions by least squares from the closed form."""
    from scipy.optimize import least_squares

    g = Chain.from_model(model).forward(samples.theta)
    nominal = np.array([t.position for t in model.targets], dtype=float)
    seen = np.unique(samples.target_index)
    slot = np.full(len(nominal), -1)
    slot[seen] = np.arange(seen.size)

    def predicted(q: Array) -> Array:  # X exp(q̂) · g (t + δt)
        t = nominal[samples.markers] + q[6:].reshape(-1, 3)[slot[samples.markers]]
        p = np.einsum("mij,mj->mi", g[:, :3, :3], t) + g[:, :3, 3]
        h = x @ se3.exp(q[:6])
        return p @ h[:3, :3].T + h[:3, 3]

    fit = least_squares(lambda q: (samples.positions - predicted(q)).ravel(),
                        np.zeros(6 + 3 * seen.size), method="lm", xtol=1e-14, ftol=1e-14)
    moved = nominal.copy()
    moved[seen] += fit.x[6:].reshape(-1, 3)
    if seen.size < len(nominal):  # check targets: the rigid part of the measured ones'
        rot, d = rigid_change(nominal[seen], moved[seen])
        unseen = np.setdiff1d(np.arange(len(nominal)), seen)
        moved[unseen] = nominal[unseen] @ rot.T + d
    return x @ se3.exp(fit.x[:6]), moved, _point_stats(samples.positions, predicted(fit.x))


def apply_frames(model: Model, est: FramesEstimate | tuple[Array, Array]) -> Model:
    """The model with g_new(θ) = X · g(θ) · Y: ξₖ ← Ad_X ξₖ, tool ← X · tool · Y, its
    compliance term moved with them (``core.model.compliance``) (and the targets'
    positions the estimate found, for target positions). A term placed later from the
    geometry takes gravity along X's turn of the base frame's −z
    (:func:`gravity_in_measurement_frame`)."""
    x, y = (est.base, est.tool) if isinstance(est, FramesEstimate) else est
    ad_x = se3.adjoint(x)
    joints = tuple(replace(j, twist=ad_x @ j.twist) for j in model.joints)
    comp = None if model.compliance is None else model.compliance.moved(x)
    out = replace(model, joints=joints, tool=x @ model.tool @ y, compliance=comp)
    if isinstance(est, FramesEstimate) and est.targets is not None:
        out = replace(out, targets=tuple(replace(t, position=est.targets[i].copy())
                                         for i, t in enumerate(model.targets)))
    return out


def gravity_in_measurement_frame(est: FramesEstimate) -> tuple[float, float, float]:
    """Gravity, −z of the robot's base frame (a levelled base), in the measurement frame
    the estimate found: the direction a compliance term placed from the geometry of the
    moved model needs."""
    g = est.base[:3, :3] @ np.array(DEFAULT_GRAVITY, dtype=float)
    return float(g[0]), float(g[1]), float(g[2])


# -- the result's frame against the nominal's base frame (exports) ------------------------

ALIGNMENT_POSES = 200  # seeded joint vectors within the limits the alignment is fitted on
BASE_SHIFT_LIMIT_M = 5e-3  # a result's base this far (m) from the nominal's is another frame
BASE_TURN_LIMIT_RAD = float(np.radians(0.3))  # … or turned this far


@dataclass(frozen=True)
class Alignment:
    """The rigid frames that best map a nominal model onto a calibrated one,
    g_cal(θ) ≈ X · g_nom(θ) · Y over seeded poses within the joint limits (∗).

    X is where the nominal's base frame lies in the calibrated model's frame (the
    measurement frame of a RESULT.yaml); ``residual`` the RMS tool-position error (model
    unit) no rigid change of frames explains: what the calibration itself changed."""

    base: Array  # (4, 4) X
    tool: Array  # (4, 4) Y
    residual: float
    poses: int

    def offset(self, applied: Array | None = None) -> tuple[float, float]:
        """(distance, angle in rad) of the nominal's base frame from the calibrated
        model's base after ``applied`` (T, a measurement ← base transform, taken out;
        default none): the shift and turn of T⁻¹ X."""
        rest = self.base if applied is None else se3.inverse(applied) @ self.base
        return float(np.linalg.norm(rest[:3, 3])), float(se3.rotation_angle(rest[:3, :3]))


def align_models(nominal: Model, calibrated: Model, *, poses: int = ALIGNMENT_POSES,
                 seed: int = 0) -> Alignment:
    """X, Y of (∗) for the geometry of two models with the same joints and length unit
    (compliance left out): :func:`closed_form` on their forward kinematics, exact for
    models that differ by frames alone (numpy only: writing a result loads no scipy)."""
    from poe_calibration.core.model.model import random_theta

    if (nominal.joint_names, nominal.length_unit) != (calibrated.joint_names,
                                                      calibrated.length_unit):
        raise ModelError(f"the nominal ({', '.join(nominal.joint_names)}; "
                         f"{nominal.length_unit}) and the calibrated model "
                         f"({', '.join(calibrated.joint_names)}; {calibrated.length_unit}) "
                         "differ in joints or length unit")
    theta = random_theta(calibrated, poses, np.random.default_rng(seed))
    f = Chain.from_model(replace(nominal, compliance=None)).forward(theta)
    g = Chain.from_model(replace(calibrated, compliance=None)).forward(theta)
    x, y = closed_form(f, g)
    dp = g[:, :3, 3] - (x @ f @ y)[:, :3, 3]
    return Alignment(x, y, float(np.sqrt(np.mean(se3.dot(dp, dp)))), poses)


def express_in(model: Model, base: Array) -> Model:
    """``model`` re-expressed in another frame: ``base`` (4, 4, model unit) is that frame
    in the model's current one (e.g. measurement ← base_link), so twists become
    Ad_{base⁻¹} ξₖ, the tool base⁻¹ · tool and the compliance term's gravity and masses
    move with them (targets are in the tool frame and stay). g_new(θ) = base⁻¹ g(θ)."""
    inv = se3.inverse(np.asarray(base, dtype=float))
    ad = se3.adjoint(inv)
    joints = tuple(replace(j, twist=ad @ j.twist) for j in model.joints)
    comp = None if model.compliance is None else model.compliance.moved(inv)
    return replace(model, joints=joints, tool=inv @ model.tool, compliance=comp)
