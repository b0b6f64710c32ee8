"""Uncertainty of an identification: parameter covariance and predicted accuracy.

The identification (``identify``) minimises the whitened spatial error of eq. (5),
χ² = Σⱼ ‖Wⱼ yⱼ‖², over the parameters x of an error basis B (the free basis of
section II, 4r + 2t + 6 geometric columns, or the constrained basis composed from the
joint relations of section III). Linearised at the solution, y ≈ J x with the
whitened Jacobian J = W A B (6m, p). Standard least-squares theory then gives

- the covariance of x:  Σ = s² (JᵀJ)⁻¹ with s² = χ²/(6m − p), the residual variance
  per degree of freedom. With whitening, s² ≈ 1 means the stated measurement noise
  (σ_p, σ_o) is right; s² ≫ 1 means the noise is larger than stated or the model
  misses something (e.g. relations that do not hold, backlash, a wrong tool).
- the covariance of any derived quantity f(x) by first-order propagation, here the
  position of a tool-frame point at a pose θ: δp = v + ω × p = [I, −p̂] ξ for the
  spatial error twist ξ = [v; ω] = A(θ) B x, so Cov(p) = J_p Σ J_pᵀ with
  J_p = [I, −p̂] A(θ) B.

Whether the data support the joint relations (the paper's III.E comparison of the free
and constrained results) is decided by the calibration's one model choice
(``core.choice.heldout``), whose table every result carries.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.analysis.metrics import arm_of, tool_points
from poe_calibration.core.errors import InsufficientDataError, ModelError
from poe_calibration.core.fit.problem import linearised
from poe_calibration.core.fit.spec import Fit
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Measurement, Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Covariance:
    """Covariance of the identified parameters x (the error basis at the solution).

    Attributes:
        matrix: Σ = s² (JᵀJ)⁻¹ (p, p), in the units of the basis columns (model length
            unit for translations, rad for rotations, 1 for ratios).
        unscaled: (JᵀJ)⁻¹, the covariance if the stated σ's are exactly right.
        s2: χ²/(6m − p). Near 1 (within about ±3·sqrt(2/dof)) means the measurement
            noise the fit was whitened with is right and the model fits; far above 1
            means more noise than stated or unmodelled error; far below, less noise.
        chi2: final whitened cost χ² of the fit.
        dof: 6m − p.
        rank: numerical rank of J (p when every parameter is determined).
        method, weighting: of the fit.
        model: the fitted model the linearisation is taken at.
        sigma_position, sigma_orientation: the noise J was whitened with.
        position_only: fitted to target positions: the basis is the twists and the
            3K target coordinates (no tool columns).
    """

    matrix: Array
    unscaled: Array
    s2: float
    chi2: float
    dof: int
    rank: int
    method: str
    weighting: str
    model: Model
    sigma_position: float
    sigma_orientation: float
    position_only: bool = False

    @property
    def parameters(self) -> int:
        return int(self.matrix.shape[0])

    @property
    def std(self) -> Array:
        """Standard deviations of the parameters (p,)."""
        return np.sqrt(np.diag(self.matrix))

    def scaled(self, use_s2: bool = True) -> Array:
        """Σ with (default) or without the s² factor."""
        return self.matrix if use_s2 else self.unscaled

    def sentence(self) -> str:
        """What s² says about the stated noise, in one sentence."""
        band = 3.0 * np.sqrt(2.0 / max(self.dof, 1))
        if abs(self.s2 - 1.0) <= band:
            verdict = "consistent with 1: the stated measurement noise fits the residuals"
        elif self.s2 > 1.0:
            verdict = ("above 1: the residuals are larger than the stated noise "
                       "(noise under-stated, or error the model does not capture)")
        else:
            verdict = "below 1: the residuals are smaller than the stated noise (over-stated)"
        return (f"s² = χ²/(6m - p) = {self.chi2:.4g}/{self.dof} = {self.s2:.3f}, {verdict}; "
                f"the standard deviations are scaled by s = {np.sqrt(self.s2):.3f}.")


def _fit_model(result: Fit, sigma_position: float | None,
               sigma_orientation: float | None) -> Model:
    """The fitted model, carrying the noise the fit was whitened with."""
    meas = result.model.default_measurement()
    if sigma_position is None and sigma_orientation is None:
        return result.model
    return replace(result.model, measurement=Measurement(
        sigma_position or meas.sigma_position, sigma_orientation or meas.sigma_orientation))


def covariance(model: Model, samples: Samples, result: Fit, *,
               sigma_position: float | None = None,
               sigma_orientation: float | None = None) -> Covariance:
    """Covariance of ``result``'s parameters from the whitened residuals at the solution.

    Σ = s² (JᵀJ)⁻¹, J = W A B the whitened Jacobian of eqs. (3)/(8)/(36) in the fit's
    error basis at ``result.model``, s² = χ²/(6m − p) with χ² the final cost.

    ``sigma_position``/``sigma_orientation``: pass the values given to the fit if
    the fit overrode the model's measurement noise (the fit does not record them);
    χ² and J must be whitened alike.
    """
    if samples.joint_names != model.joint_names:
        raise ModelError(f"samples have joints {samples.joint_names}, the model "
                         f"{model.joint_names}")
    if len(samples) != result.samples_used:
        raise ModelError(f"the result was fitted to {result.samples_used} samples, "
                         f"got {len(samples)}")
    fitted = _fit_model(result, sigma_position, sigma_orientation)
    # whitened as the fit was: its noise (estimated or stated), unless overridden here
    noise = (result.noise.noise if result.noise is not None and sigma_position is None
             and sigma_orientation is None else None)
    jac, _ = linearised(fitted, samples, result.method, result.weighting, noise=noise)
    m6, p = jac.shape
    dof = m6 - p
    if dof <= 0:
        raise InsufficientDataError(
            f"{len(samples)} samples give {m6} equations for {p} parameters: no degrees of "
            "freedom are left to estimate the residual variance",
            needed=-(-(p + 1) // 6), have=len(samples))
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    keep = sv > 1e-7 * sv[0]
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]  # (JᵀJ)⁺, exact inverse at full rank
    chi2 = float(result.cost_history[-1]) if result.cost_history else float("nan")
    s2 = chi2 / dof
    meas = fitted.default_measurement()
    sp, so = ((noise.sigma_position, noise.sigma_orientation) if noise is not None
              else (meas.sigma_position, meas.sigma_orientation))
    return Covariance(matrix=s2 * inv, unscaled=inv, s2=s2, chi2=chi2, dof=dof,
                      rank=int(keep.sum()), method=result.method, weighting=result.weighting,
                      model=fitted, sigma_position=sp, sigma_orientation=so,
                      position_only=samples.position_only)


def position_jacobian(cov: Covariance, theta: Array, points: Array | None = None) -> Array:
    """J_p (g, k, 3, p): first-order change of tool-frame ``points`` (k, 3) at joints
    ``theta`` (g, n) per parameter of the fit's basis: [I, −p̂] A(θ) B.

    ``points`` default to the tool origin (k = 1). A fit to target positions
    (``cov.position_only``) determines its K targets, not a tool frame: J_p is then that
    of the targets (k = K), in the fit's own basis (twists and 3K target coordinates),
    and ``points`` must be None.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if cov.position_only:
        if points is not None:
            raise ModelError("a fit to target positions determines its targets, not tool "
                             "points: leave points out (the targets' accuracy is given)")
        k = len(cov.model.targets)
        rows = np.repeat(theta, k, axis=0)
        grid = Samples.of_points(cov.model.joint_names, rows, np.zeros((len(rows), 3)),
                                 np.tile(np.arange(k), len(theta)))
        a, _ = linearised(cov.model, grid, cov.method, "none")
        return a.reshape(len(theta), k, 3, -1)
    pts = np.zeros((1, 3)) if points is None else np.atleast_2d(np.asarray(points, float))
    g = Chain.from_model(cov.model).forward(theta)
    # the unwhitened spatial Jacobian in the same basis (basis depends only on the chain)
    grid = Samples(cov.model.joint_names, theta, g)
    a, _ = linearised(cov.model, grid, cov.method, "none")
    a = a.reshape(len(theta), 6, -1)
    world = np.einsum("gij,kj->gki", g[:, :3, :3], pts) + g[:, None, :3, 3]  # (g, k, 3)
    # δp = v + ω × p = [I, −p̂] [v; ω]
    return a[:, None, :3] - se3.skew(world) @ a[:, None, 3:]


def point_covariance(cov: Covariance, theta: Array, points: Array | None = None, *,
                     use_s2: bool = True) -> Array:
    """Cov (g, k, 3, 3) of tool-frame ``points`` at joints ``theta`` (model units²)."""
    jp = position_jacobian(cov, theta, points)
    return np.einsum("gkip,pq,gkjq->gkij", jp, cov.scaled(use_s2), jp)


def predicted_accuracy(model: Model, samples: Samples, result: Fit, theta_grid: Array,
                       *, points: Array | None = None, use_s2: bool = True,
                       sigma_position: float | None = None,
                       sigma_orientation: float | None = None) -> Array:
    """Predicted standard deviation of the calibrated tool position at each pose.

    For every row of ``theta_grid`` (g, n) (e.g. a sample of the workspace from
    ``random_theta``): sqrt(trace Cov(p)) = sqrt(E‖δp‖²), the RMS 3-D position error of
    the calibrated model due to measurement noise, in the model's length unit. Σ is
    propagated through J_p = [I, −p̂] A(θ) B (first order).

    Returns (g,) for the tool origin, or (g, k) for tool-frame ``points`` (k, 3); see
    :func:`predicted_four_point` for the four points of the paper's metric. For a fit
    to target positions, (g, K): each target's position (``position_jacobian``).
    """
    cov = covariance(model, samples, result, sigma_position=sigma_position,
                     sigma_orientation=sigma_orientation)
    c = point_covariance(cov, theta_grid, points, use_s2=use_s2)
    std = np.sqrt(np.clip(np.trace(c, axis1=2, axis2=3), 0.0, None))
    return std[:, 0] if points is None and not cov.position_only else std


def predicted_four_point(model: Model, samples: Samples, result: Fit, theta_grid: Array,
                         **kwargs: Any) -> Array:
    """(g, 4): predicted RMS position error of the four tool points of section III.E,
    (0, 0, 0), (100, 0, 0), (0, 100, 0), (0, 0, 100) mm, at each pose (model units).
    The largest of the four is the RMS counterpart of the paper's per-pose error."""
    return predicted_accuracy(model, samples, result, theta_grid,
                              points=tool_points(arm_of(model)), **kwargs)
