"""Measurement noise: how eq. (5)'s spatial error is whitened, in which frame the noise
lives, and its estimation from the residuals (variance components).

A sample's spatial error y = vee(log(g_meas g⁻¹)) = [v; ω] (eq. 5) is linear in the
measurement noise; its whitening is W = Σ^(-1/2) M with a frame map M that turns y into
the errors the instrument makes, whose covariance Σ is stated per axis:

- ``measurement`` (a laser tracker, motion capture, a fixed camera): g_meas =
  [exp(ŵ) R, p + e] with e, w along the measurement frame's axes. Then v = e + p̂ w,
  ω = w, so M = [[I, −p̂], [0, I]] recovers [e; w] (p: the measured position).
- ``tool`` (a wrist camera seeing a fixed board): the instrument rides on the tool and
  measures the measurement frame from there, g_meas⁻¹ = [exp(ŵ) Rᵀ, −Rᵀp + e] with e, w
  along the tool's axes (e: where the board's origin is seen, w: how it is turned).
  Then g_meas g⁻¹ = exp(−(R [e; w])^) to first order: y = −Ad_g [[I, t̂], [0, I]] [e; w]
  with t = −Rᵀp, which is −blockdiag(R, R) [e; w] (the lever arms cancel), so
  M = blockdiag(Rᵀ, Rᵀ) with the measured rotation R.

A target position (laser tracker, 3 rows) has y = δx and M = I (measurement frame); it
has no measured orientation, so its noise cannot be stated in the tool frame.

Σ is diagonal with a standard deviation per axis (``Noise``), or a per-sample covariance
read with the samples (``Samples.covariance``, in the noise frame) times a variance
factor. ``auto`` estimates the variance components from the residuals of the fit and
refits until they settle (Förstner's iteration): a component c (the position rows, the
orientation rows, or one target's rows) is rescaled by σ_c² ← σ_c² Σ_c ŵ²/Σ_c r with
ŵ the whitened residuals and r = 1 − hᵢᵢ their redundancy numbers (hᵢᵢ the diagonal of
the hat matrix J (JᵀJ)⁻¹ Jᵀ of the whitened Jacobian; summed over a component's rows,
n_c − tr(N⁻¹ N_c) with N = JᵀJ and N_c its rows' part). At convergence χ² = Σ ŵ² equals
the redundancy m·d − p: each component's residuals are as large as its stated noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, TypeVar, get_args

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import ConfigError, ModelError, PoeCalibrationError, SampleError
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
NoiseMode = Literal["auto", "fixed"]
NOISE_MODES: tuple[NoiseMode, ...] = get_args(NoiseMode)
NoiseFrame = Literal["measurement", "tool"]
NOISE_FRAMES: tuple[NoiseFrame, ...] = get_args(NoiseFrame)
MAX_REFITS = 30
REFIT_TOLERANCE = 1e-3  # relative change of every σ at which the refits stop
MIN_REDUNDANCY = 8.0  # a component with less is pooled (targets) or kept as stated
_FLOOR = 1e-9  # σ never below this fraction of the data's scale (noise-free data)
R = TypeVar("R")


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the measurement noise along the axes of ``frame``.

    ``position`` (3,) in the model's length unit, or (K, 3) one row per target for
    target positions; ``orientation`` (3,) rad (unused for target positions).
    ``factor`` multiplies the standard deviations of per-sample covariances (samples
    read with covariance columns), which then replace ``position``/``orientation``.
    """

    frame: str
    position: Array
    orientation: Array
    factor: float = 1.0

    @property
    def sigma_position(self) -> float:
        """One number for the position noise: the RMS over axes (and targets)."""
        return float(np.sqrt(np.mean(np.square(self.position))))

    @property
    def sigma_orientation(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.orientation))))

    def scaled(self, factor: float, *, covariance: bool = False) -> Noise:
        """Every σ times ``factor`` (the variance factor with per-sample covariances)."""
        if covariance:
            return replace(self, factor=self.factor * factor)
        return replace(self, position=self.position * factor,
                       orientation=self.orientation * factor)

    def to_dict(self, target_names: tuple[str, ...] = ()) -> dict[str, Any]:
        """Plain values for RESULT.yaml: per axis, per target when there are several."""
        out: dict[str, Any] = {"frame": self.frame}
        pos = np.atleast_2d(self.position)
        if pos.shape[0] > 1 or target_names:
            names = target_names or tuple(f"T{i}" for i in range(pos.shape[0]))
            out["sigma_position_per_target"] = {n: _plain(p) for n, p in zip(names, pos,
                                                                            strict=True)}
        else:
            out["sigma_position"] = _plain(pos[0])
        if not target_names:
            out["sigma_orientation"] = _plain(self.orientation)
        if self.factor != 1.0:
            out["covariance_factor"] = float(self.factor)
        return out


def _plain(x: Array) -> float | list[float]:
    """A number if every axis has the same σ, else the list per axis."""
    x = np.asarray(x, dtype=float)
    return float(x[0]) if np.allclose(x, x[0], rtol=1e-12, atol=0) else [float(v) for v in x]


def axes(value: float | tuple[float, ...] | Array, what: str,
         error: type[PoeCalibrationError] = ConfigError) -> Array:
    """A σ given as one number or one per axis, as (3,) positive numbers; else ``error``
    (a ConfigError for an option such as ``sigma_position``, a ModelError for the
    model's own)."""
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise error(f"{what} must be one positive number or three (x, y, z), got "
                    f"{np.asarray(value).tolist()}")
    return a


def initial(model: Model, samples: Samples, frame: str,
            position: float | tuple[float, ...] | None = None,
            orientation: float | tuple[float, ...] | None = None) -> Noise:
    """The stated noise: the overrides, else the model's measurement section (else the
    paper's 0.02 mm, 0.0002 rad), in ``frame``; one row per target for target positions."""
    check_frame(frame, samples)
    meas = model.default_measurement()
    pos = (axes(position, "sigma_position") if position is not None else
           axes(meas.position_sigmas(), "measurement.sigma_position", ModelError))
    ori = (axes(orientation, "sigma_orientation") if orientation is not None else
           axes(meas.orientation_sigmas(), "measurement.sigma_orientation", ModelError))
    if samples.position_only:
        pos = np.tile(pos, (max(len(model.targets), 1), 1))
    return Noise(frame, pos, ori)


def check_frame(frame: str, samples: Samples) -> None:
    """The noise frame (an option, else the model's) is one these samples can have."""
    if frame not in NOISE_FRAMES:
        raise ConfigError(f"unknown noise frame {frame!r}; expected one of "
                          f"{', '.join(NOISE_FRAMES)}")
    if frame == "tool" and samples.position_only:
        raise ConfigError("noise frame 'tool' needs full poses: a target position has no "
                          "measured orientation to turn the noise with; use 'measurement'")


def frame_map(samples: Samples, frame: str) -> Array:
    """M (m, d, d): the instrument's errors [e; w] (or δx) = M y, per sample."""
    m = len(samples)
    if samples.position_only:
        return np.broadcast_to(np.eye(3), (m, 3, 3))
    out = np.zeros((m, 6, 6))
    if frame == "tool":
        rt = np.swapaxes(samples.poses[:, :3, :3], 1, 2)
        out[:, :3, :3] = out[:, 3:, 3:] = rt
        return out
    out[:, :3, :3] = out[:, 3:, 3:] = np.eye(3)
    out[:, :3, 3:] = -se3.skew(samples.positions)
    return out


def row_sigmas(noise: Noise, samples: Samples) -> Array:
    """σ of every row (m, d) when no per-sample covariance is given."""
    if samples.position_only:
        return np.atleast_2d(noise.position)[samples.markers]
    return np.broadcast_to(np.concatenate([noise.position.reshape(-1)[:3], noise.orientation]),
                           (len(samples), 6))


def whitening(noise: Noise, samples: Samples) -> Array:
    """W (m, d, d) with WᵀW = Σᵢ⁻¹ in the spatial error's coordinates: Σ^(-1/2) M."""
    m_map = frame_map(samples, noise.frame)
    if samples.covariance is None:
        return m_map / row_sigmas(noise, samples)[:, :, None]
    chol = np.linalg.cholesky(samples.covariance)
    return np.linalg.solve(chol, m_map) / noise.factor


def log_det(noise: Noise, samples: Samples) -> float:
    """Σᵢ log det Σᵢ over the samples (the frame maps have determinant 1)."""
    if samples.covariance is not None:
        return float(np.sum(np.linalg.slogdet(samples.covariance)[1])
                     + 2 * samples.covariance.shape[1] * len(samples) * math.log(noise.factor))
    return float(2 * np.sum(np.log(row_sigmas(noise, samples))))


def component_index(noise: Noise, samples: Samples) -> tuple[NDArray[np.int_], int]:
    """The variance component of every row (m, d), and how many there are: position and
    orientation for poses, one per target for target positions, one factor with
    per-sample covariances."""
    m = len(samples)
    if samples.covariance is not None:
        d = samples.covariance.shape[1]
        return np.zeros((m, d), dtype=int), 1
    if not samples.position_only:
        return np.broadcast_to(np.repeat([0, 1], 3), (m, 6)), 2
    k = np.atleast_2d(noise.position).shape[0]
    return np.repeat(samples.target_index[:, None], 3, axis=1), k


def redundancies(jacobian: Array, comp: NDArray[np.int_], count: int) -> Array:
    """Σ rᵢ over the rows of each component (count,): rᵢ = 1 − hᵢᵢ is a row's share
    of its noise left in the residual, and Σ_c hᵢᵢ = tr(N⁻¹ N_c) with N = JᵀJ and N_c
    the normal matrix of component c's rows (the whitened Jacobian J, N·d × p)."""
    rows = comp.ravel()
    blocks = np.empty((count, jacobian.shape[1], jacobian.shape[1]))
    for c in range(count):
        jc = jacobian[rows == c] if count > 1 else jacobian
        blocks[c] = jc.T @ jc
    normal = blocks.sum(axis=0)
    scale = 1.0 / np.sqrt(np.maximum(normal.diagonal(), 1e-300))  # Jacobi: traces unchanged
    p = normal.shape[0]
    # one solve for every component's block (numpy's LU: scipy.linalg's Cholesky would
    # cost its import, longer than a whole calibration's other work: benchmarks/STARTUP.md)
    right = np.moveaxis(blocks * scale * scale[:, None], 0, 1).reshape(p, count * p)
    solved = np.linalg.solve(normal * scale * scale[:, None], right).reshape(p, count, p)
    n = np.bincount(rows, minlength=count).astype(float)
    return n - np.einsum("ici->c", solved)


def _pooled(samples: Samples, comp: NDArray[np.int_], count: int,
            red: Array) -> tuple[NDArray[np.int_], int, Array]:
    """Targets pooled into one component when one of them has too little redundancy."""
    if samples.position_only and count > 1 and np.any(red[red > 0] < MIN_REDUNDANCY):
        return np.zeros_like(comp), 1, np.array([red.sum()])
    return comp, count, red


def _floors(samples: Samples) -> tuple[float, float]:
    spread = float(np.sqrt(np.mean(np.var(samples.positions, axis=0)))) if len(samples) else 1.0
    return _FLOOR * max(spread, 1e-300), _FLOOR


def updated(noise: Noise, samples: Samples, residual: Array, jacobian: Array) -> Noise:
    """One Förstner step: every component's σ scaled by √(Σ ŵ² / Σ r) over its rows;
    a component with too little redundancy keeps its σ (targets: all are pooled)."""
    comp, count, den = _pooled(samples, *_index_and_redundancy(noise, samples, jacobian))
    num = np.bincount(comp.ravel(), weights=(residual ** 2).ravel(), minlength=count)
    scale = np.where(den >= MIN_REDUNDANCY, np.sqrt(num / np.maximum(den, 1e-300)), 1.0)
    floor_p, floor_o = _floors(samples)
    if samples.covariance is not None:
        return replace(noise, factor=max(noise.factor * float(scale[0]), 1e-300))
    if not samples.position_only:
        return replace(noise, position=np.maximum(noise.position * scale[0], floor_p),
                       orientation=np.maximum(noise.orientation * scale[1], floor_o))
    pos = np.atleast_2d(noise.position)
    per_target = scale[0] if count == 1 else scale[:, None]
    return replace(noise, position=np.maximum(pos * per_target, floor_p))


def _index_and_redundancy(noise: Noise, samples: Samples,
                          jacobian: Array) -> tuple[NDArray[np.int_], int, Array]:
    comp, count = component_index(noise, samples)
    return comp, count, redundancies(jacobian, comp, count)


def change(a: Noise, b: Noise) -> float:
    """Largest relative change of any σ between two noise models."""
    pa = np.concatenate([np.ravel(a.position), a.orientation, [a.factor]])
    pb = np.concatenate([np.ravel(b.position), b.orientation, [b.factor]])
    return float(np.max(np.abs(pb / pa - 1.0)))


@dataclass(frozen=True)
class Estimate:
    """How the noise a fit was whitened with came about (RESULT.yaml
    ``calibration.noise``)."""

    mode: str  # auto: estimated; fixed: as stated
    noise: Noise  # the final σ's
    refits: int  # fits made (1 for fixed)
    converged: bool  # the components settled (always True for fixed)
    chi2: float  # Σ ŵ² of the final fit
    dof: int  # rows − parameters
    frame_choice: str  # why this frame
    note: str = ""  # e.g. why auto fell back to the stated noise
    neg2_log_likelihood: float = float("nan")  # χ² + Σ log det Σᵢ, model units

    def to_dict(self, target_names: tuple[str, ...] = (), unit: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode, **self.noise.to_dict(target_names),
                               "frame_choice": self.frame_choice, "refits": self.refits,
                               "converged": self.converged, "chi2": self.chi2,
                               "dof": self.dof,
                               "chi2_per_dof": self.chi2 / self.dof if self.dof > 0 else None,
                               "unit": f"{unit}, rad" if unit else "model length unit, rad"}
        if self.note:
            out["note"] = self.note
        return out


Fit = Callable[[Noise, Any], tuple[R, Array, Array, Any]]


def fixed(fit: Fit[R], noise: Noise, samples: Samples, frame_choice: str,
          note: str = "") -> tuple[R, Estimate]:
    """One fit with the stated noise."""
    result, residual, jac, _ = fit(noise, None)
    return result, _estimate("fixed", noise, samples, 1, True, residual, jac, frame_choice,
                             note)


def _estimate(mode: str, noise: Noise, samples: Samples, refits: int, converged: bool,
              residual: Array, jac: Array, frame_choice: str, note: str = "") -> Estimate:
    chi2 = float(np.sum(residual ** 2))
    return Estimate(mode, noise, refits, converged, chi2, int(jac.shape[0] - jac.shape[1]),
                    frame_choice, note, chi2 + log_det(noise, samples))


def estimate(fit: Fit[R], start: Noise, samples: Samples, frame_choice: str, *,
             max_refits: int = MAX_REFITS, tol: float = REFIT_TOLERANCE,
             warm: Any = None) -> tuple[R, Estimate]:
    """Fit, re-estimate the variance components from the residuals, refit, until every σ
    changes by less than ``tol`` (relative) or ``max_refits`` fits were made.

    ``fit(noise, warm)`` returns (result, whitened residual (m, d), whitened Jacobian
    (m·d, p), warm): the result, what the components are estimated from, and a state
    the next fit may start from (``warm``: one for the first fit)."""
    noise = start
    result, residual, jac, warm = fit(noise, warm)
    dof = int(jac.shape[0] - jac.shape[1])
    _, count, _ = _pooled(samples, *_index_and_redundancy(noise, samples, jac))
    if dof < MIN_REDUNDANCY * count:
        return result, _estimate("fixed", noise, samples, 1, True, residual, jac,
                                 frame_choice, f"too few degrees of freedom ({dof}) to "
                                 f"estimate {count} variance components: the stated noise "
                                 "was used")
    converged, refits = False, 1
    while refits < max_refits:
        new = updated(noise, samples, residual, jac)
        if change(noise, new) < tol:  # settled: the last fit stands, with its noise
            converged = True
            break
        noise = new
        result, residual, jac, warm = fit(noise, warm)
        refits += 1
    return result, _estimate("auto", noise, samples, refits, converged, residual, jac,
                             frame_choice)


def profile(start: Noise, samples: Samples, errors: Array, frame: str) -> tuple[float, Noise]:
    """−2 log L of unwhitened spatial errors (m, d) under noise in ``frame`` with every
    variance component at its maximum-likelihood value for these errors (the shape of
    ``start`` kept within a component), and that noise: comparable between frames at
    one solution, to tell which frame the residuals favour before refitting in it."""
    nz = replace(start, frame=frame)
    z = np.einsum("mij,mj->mi", frame_map(samples, frame), errors)
    white = z / row_sigmas(nz, samples) if samples.covariance is None else np.einsum(
        "mij,mj->mi", whitening(nz, samples), errors)
    comp, count = component_index(nz, samples)
    n = np.bincount(comp.ravel(), minlength=count).astype(float)
    ratio = np.bincount(comp.ravel(), weights=(white ** 2).ravel(), minlength=count) / n
    ratio = np.maximum(ratio, 1e-300)
    if samples.covariance is not None:
        fitted = replace(nz, factor=nz.factor * math.sqrt(float(ratio[0])))
    elif not samples.position_only:
        fitted = replace(nz, position=nz.position * math.sqrt(ratio[0]),
                         orientation=nz.orientation * math.sqrt(ratio[1]))
    else:
        scale = np.sqrt(ratio) if count > 1 else np.full(1, math.sqrt(float(ratio[0])))
        fitted = replace(nz, position=np.atleast_2d(nz.position) * (
            scale[:, None] if count > 1 else scale[0]))
    return log_det(fitted, samples) + float(z.size), fitted


def validate_covariance(cov: Array, rows: NDArray[np.int_] | None = None,
                        source: str = "") -> Array:
    """Per-sample covariances (m, d, d): symmetric and positive definite, else a
    SampleError naming the row (``rows``: the file line of each sample)."""
    cov = np.asarray(cov, dtype=float)

    def where(i: int) -> str:
        if rows is not None:
            return f"{source}:{int(rows[i])}"
        return f"{source} sample {i}" if source else f"sample {i}"

    asym = np.abs(cov - np.swapaxes(cov, 1, 2)).max(axis=(1, 2)) if len(cov) else np.zeros(0)
    scale = np.abs(cov).max(axis=(1, 2)) if len(cov) else np.zeros(0)
    bad = np.flatnonzero(~np.isfinite(asym) | (asym > 1e-9 * scale))
    if bad.size:
        raise SampleError("covariance is not symmetric", source=where(bad[0]))
    eig = np.linalg.eigvalsh(cov) if len(cov) else np.zeros((0, 1))
    bad = np.flatnonzero(eig[:, 0] <= 1e-12 * np.maximum(eig[:, -1], 1e-300))
    if bad.size:
        raise SampleError(f"covariance is not positive definite (smallest eigenvalue "
                          f"{eig[bad[0], 0]:.3g})", source=where(bad[0]))
    return cov
