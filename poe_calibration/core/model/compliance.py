"""Joint compliance under gravity: a joint-space term beside the geometric model.

The joints of a real arm twist under its own weight by an angle that changes with the
pose. The forward kinematics then takes the deflected joint values

    θ_eff,i = θ_i + δθ_i(θ),    δθ_i(θ) = Σ_k β_ik φ_ik(θ)

with fixed regressors φ (gravity torques about each joint's axis, evaluated at the
measured joints in the *nominal* chain, so that they never move during a fit) and
linear coefficients β. A point mass m on the link moved by joints 1…L, at
zero-configuration position c⁰, sits at c(θ) = C_L(θ) c⁰ with the cumulative products
C_L = exp(ξ̂₁q₁)⋯exp(ξ̂_L q_L) (eq. 1), and loads joint i ≤ L with

    τ_i = m (ĝ × ω_i(θ)) · (c(θ) − a_i(θ))

for the joint's axis direction ω_i(θ) = R_{C_{i−1}} ω_i⁰ and a point a_i(θ) = C_{i−1} a_i⁰
on it (ĝ: the unit gravity direction in the measurement frame). Two sources of masses:

- ``masses``: the links' masses and centres of mass (and a payload) are known; one
  term per loaded joint, φ_i = g Σ_j m_j (ĝ × ω_i)·(c_j − a_i) in N·m, whose coefficient
  is 1/K_i for the joint's stiffness K_i in N·m/rad;
- ``geometry``: nothing is known of the masses; unit point masses at the wrist centre
  (moved by every joint) and at the elbow (on the axis of the second loaded joint,
  moved by the joints before it): φ in m (a lever arm), β in rad/m, reported as
  coefficients, not stiffnesses.

A constant δθ is a joint offset, not identifiable beside the Adjoint errors (eq. 7), so
no regressor is constant over the samples (``active`` drops those that nearly are,
and those of joints whose axis stays parallel to gravity, which carry no torque).
Lengths in the regressors are metres whatever the model's unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import ConfigError
from poe_calibration.core.spatial import se3

if TYPE_CHECKING:
    from poe_calibration.core.model.kinematics import Chain
    from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
Source = Literal["masses", "geometry"]
MODES: tuple[str, ...] = ("auto", "off", "on")
SOURCES: tuple[str, ...] = ("masses", "geometry")
STANDARD_GRAVITY = 9.80665  # m/s²
DEFAULT_GRAVITY = (0.0, 0.0, -1.0)  # −z of the measurement frame (a levelled tracker)
PARALLEL_TOLERANCE = 0.05  # |ĝ × ω| below it (3°): the axis is parallel to gravity
MEMO = 4  # sample sets whose regressors a term keeps
MIN_VARIATION = 1e-6  # a regressor's spread below this fraction of the largest: dropped


@dataclass(frozen=True)
class PointMass:
    """A mass fixed to the link moved by joints 0…``link`` (0-based), at its
    zero-configuration ``position`` (measurement frame, model length unit)."""

    name: str
    link: int
    position: Array
    mass: float = 1.0  # kg; 1 for a unit point mass placed from the geometry


@dataclass(frozen=True)
class Term:
    """One coefficient: joint ``joint`` deflected by the gravity torque about its axis of
    the point masses ``masses`` (indices into ``Compliance.masses``)."""

    joint: int
    masses: tuple[int, ...]

    def label(self, joint_names: tuple[str, ...], masses: tuple[PointMass, ...]) -> str:
        return f"{joint_names[self.joint]}<-{'+'.join(masses[i].name for i in self.masses)}"


@dataclass(frozen=True)
class Compliance:
    """The compliance term of a model: what its regressors are made of and its
    coefficients β (with their σ once identified with ``--uncertainty`` or a fit)."""

    source: Source
    gravity: Array  # (3,) unit, measurement frame
    masses: tuple[PointMass, ...]
    terms: tuple[Term, ...]
    reference: Array  # (n, 6) the nominal twists the regressors are evaluated with
    ratios: Array  # (n,) their reduction ratios (eq. 33)
    metres_per_unit: float
    coefficients: Array  # (c,) β: rad/(N·m) for masses, rad/m for geometry
    sigma: Array | None = None  # (c,) standard deviations of β
    _memo: list[tuple[Array, Array]] = field(default_factory=list, compare=False, repr=False)

    @property
    def size(self) -> int:
        return len(self.terms)

    @property
    def joints(self) -> NDArray[np.int_]:
        return np.array([t.joint for t in self.terms], dtype=int)

    @property
    def unit(self) -> str:
        """Unit of the coefficients."""
        return "rad/(N m)" if self.source == "masses" else "rad/m"

    def labels(self, joint_names: tuple[str, ...]) -> list[str]:
        return [t.label(joint_names, self.masses) for t in self.terms]

    def with_coefficients(self, beta: Array, sigma: Array | None = None) -> Compliance:
        """The same term with other coefficients (the memo of regressors is shared)."""
        return replace(self, coefficients=np.asarray(beta, dtype=float), sigma=sigma,
                       _memo=self._memo)

    def regressors(self, theta: Array) -> Array:
        """φ (m, c) at joint values ``theta`` (m, n); those of the last few sample sets
        are kept, since a fit asks for the same ones at every step."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        for kept, phi in self._memo:
            if kept is theta:
                return phi
        for kept, phi in self._memo:
            if kept.shape == theta.shape and np.array_equal(kept, theta):
                return phi
        phi = gravity_torques(self, theta)
        self._memo[:] = [(theta, phi), *self._memo[:MEMO - 1]]
        return phi

    def deflection(self, theta: Array) -> Array:
        """δθ (m, n): each term's β φ added to its joint."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if not self.size:
            return np.zeros_like(theta)
        select = np.zeros((self.size, theta.shape[1]))
        select[np.arange(self.size), self.joints] = self.coefficients
        return self.regressors(theta) @ select

    def in_metres(self) -> Compliance:
        """The same term with every length in m (the positions of the masses and the
        reference twists' v of revolute joints); the coefficients are unit-free of it."""
        scale = self.metres_per_unit
        ref = self.reference.copy()
        ref[~_prismatic(ref), :3] *= scale
        return replace(self, reference=ref, metres_per_unit=1.0, _memo=[],
                       masses=tuple(replace(m, position=m.position * scale)
                                    for m in self.masses))

    def moved(self, x: Array) -> Compliance:
        """The term of a model moved by X into another frame (g ← X g, ξ ← Ad_X ξ):
        the masses' positions, the reference twists and the gravity direction with it,
        so that gravity stated in the robot's base frame stays that."""
        rot, shift = x[:3, :3], x[:3, 3]
        return replace(self, gravity=rot @ self.gravity, _memo=[],
                       reference=self.reference @ se3.adjoint(x).T,
                       masses=tuple(replace(m, position=rot @ m.position + shift)
                                    for m in self.masses))

    def stiffness_interval(self, z: float = 1.96) -> tuple[Array, Array]:
        """(low, high) of K = 1/β from β ± zσ (95 % for z = 1.96): high is inf where the
        interval of β reaches zero, both NaN where β ≤ 0 or σ is unknown."""
        beta = self.coefficients
        sigma = self.sigma if self.sigma is not None else np.full(self.size, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            low = np.where(beta > 0, 1 / (beta + z * sigma), np.nan)
            high = np.where(beta > z * sigma, 1 / (beta - z * sigma), np.inf)
        return low, np.where(np.isnan(low), np.nan, high)

    def stiffness(self) -> Array:
        """K = 1/β (N·m/rad) of a ``masses`` term (inf where β = 0)."""
        with np.errstate(divide="ignore"):
            return 1.0 / self.coefficients


def _prismatic(reference: Array) -> NDArray[np.bool_]:
    """Which reference twists (n, 6) are prismatic: ω = 0 where revolute ones have |ω| = 1."""
    return np.asarray(np.linalg.norm(reference[:, 3:], axis=1) < 0.5)


def _cumulative(reference: Array, ratios: Array, theta: Array) -> Array:
    """C₀ = I, C_k = C_{k−1} exp(ξ̂_k r_k θ_k) of the nominal chain (n+1, m, 4, 4)."""
    from poe_calibration.core.model.kinematics import Chain

    m, n = theta.shape
    chain = Chain(reference, np.eye(4), ratios, np.zeros(n), np.full(n, -1),
                  _prismatic(reference))
    factors = chain.factors(chain.coefficients(theta))
    out = np.empty((n + 1, m, 4, 4))
    out[0] = np.eye(4)
    for k in range(n):
        np.matmul(out[k], factors[k], out=out[k + 1])
    return out


def gravity_torques(comp: Compliance, theta: Array) -> Array:
    """φ (m, c): each term's gravity torque about its joint's axis in the nominal chain
    (N·m for ``masses``, m for unit masses of ``geometry``)."""
    c = _cumulative(comp.reference, comp.ratios, theta)
    omega0 = comp.reference[:, 3:]
    # each axis point nearest the origin; NaN on prismatic rows, which carry no term
    _, point0 = se3.twist_axis(comp.reference, _prismatic(comp.reference))
    scale = comp.metres_per_unit * (STANDARD_GRAVITY if comp.source == "masses" else 1.0)
    out = np.zeros((theta.shape[0], comp.size))
    for k, term in enumerate(comp.terms):
        i = term.joint
        rot = c[i][:, :3, :3]
        omega = rot @ omega0[i]
        lever_dir = se3.cross(np.broadcast_to(comp.gravity, omega.shape), omega)
        axis_point = rot @ point0[i] + c[i][:, :3, 3]
        for j in term.masses:
            pm = comp.masses[j]
            cj = c[pm.link + 1]
            pos = cj[:, :3, :3] @ pm.position + cj[:, :3, 3]
            out[:, k] += pm.mass * se3.dot(lever_dir, pos - axis_point)
    return out * scale


def unit_gravity(gravity: Array | tuple[float, ...] | list[float] | None,
                 where: str = "gravity") -> Array:
    """The unit gravity direction (default −z of the measurement frame); a bad one is a
    :class:`ConfigError` (an option; the model file's reader names its field)."""
    g = np.asarray(DEFAULT_GRAVITY if gravity is None else gravity, dtype=float)
    norm = float(np.linalg.norm(g)) if g.shape == (3,) else 0.0
    if not np.isfinite(norm) or norm < 1e-9:
        raise ConfigError(f"{where} must be a non-zero 3-vector [x, y, z], got "
                          f"{np.asarray(gravity).tolist()}", source=where)
    return g / norm


def _revolute(model: Model) -> list[int]:
    return [k for k, j in enumerate(model.joints) if j.type != "prismatic"]


def _loaded(model: Model, chain: Chain, point: Array, link: int) -> list[int]:
    """Revolute joints up to ``link`` whose zero-configuration axis does not pass
    through ``point``: those a mass there can load (gravity permitting)."""
    from poe_calibration.core.model.constraints import axis_misses

    joints = tuple(k for k in _revolute(model) if k <= link)
    misses = axis_misses(chain, joints, point)
    return [k for k, miss in zip(joints, misses, strict=True) if miss > 1e-6 * _reach(model)]


def _reach(model: Model) -> float:
    return float(max(np.linalg.norm(model.tool[:3, 3]), 1e-9))


def _wrist_centre(model: Model, chain: Chain) -> Array:
    """The common point of the last three revolute axes where they nearly meet (a
    spherical wrist), else the tool frame's origin."""
    from poe_calibration.core.model.constraints import axis_misses, common_point

    rev = _revolute(model)
    if len(rev) >= 5:
        last = tuple(rev[-3:])
        point = common_point(chain, last)
        if float(axis_misses(chain, last, point).max()) < 1e-3 * _reach(model):
            return np.asarray(point, dtype=float)
    return np.asarray(model.tool[:3, 3], dtype=float)


def _axis_gravity_free(model: Model, gravity: Array, k: int) -> bool:
    """A first joint whose axis is parallel to gravity: no joint before it can tilt it,
    so it carries no gravity torque at any pose."""
    omega = model.joints[k].twist[3:]
    return k == _revolute(model)[0] and float(np.linalg.norm(np.cross(gravity, omega))) < (
        PARALLEL_TOLERANCE)


def from_geometry(model: Model, gravity: Array | None = None) -> Compliance:
    """Unit point masses from the geometry alone: the wrist centre W (on the last link)
    loading every revolute joint it can, and the elbow E, on the axis of the second
    loaded joint, loading the first (the shoulder). On a 6-axis arm with a vertical
    first joint this gives δθ₂ = β₁ τ₂(W) + β₃ τ₂(E), δθ₃ = β₂ τ₃(W)."""
    from poe_calibration.core.model.kinematics import Chain

    g = unit_gravity(gravity)
    n = model.n
    chain = Chain.from_model(model)
    wrist = _wrist_centre(model, chain)
    masses = [PointMass("wrist", n - 1, wrist)]
    loaded = [k for k in _loaded(model, chain, wrist, n - 1)
              if not _axis_gravity_free(model, g, k)]
    terms = [Term(k, (0,)) for k in loaded]
    if len(loaded) >= 2:
        elbow_joint = loaded[1]
        _, elbow = se3.twist_axis(model.joints[elbow_joint].twist, False)
        masses.append(PointMass("elbow", elbow_joint - 1, elbow))
        terms.append(Term(loaded[0], (1,)))
    return _made(model, "geometry", g, tuple(masses), tuple(terms))


def from_masses(model: Model, links: list[PointMass], payload: PointMass | None = None,
                gravity: Array | None = None) -> Compliance:
    """Known masses: the links' (``link``: the joint that moves it last) and a payload;
    one stiffness per loaded revolute joint, loaded by every mass distal to it."""
    g = unit_gravity(gravity)
    masses = tuple(links) + ((payload,) if payload is not None else ())
    terms = []
    for k in _revolute(model):
        if _axis_gravity_free(model, g, k):
            continue
        distal = tuple(i for i, pm in enumerate(masses) if pm.link >= k)
        if distal:
            terms.append(Term(k, distal))
    return _made(model, "masses", g, masses, tuple(terms))


def _made(model: Model, source: Source, gravity: Array, masses: tuple[PointMass, ...],
          terms: tuple[Term, ...]) -> Compliance:
    return Compliance(source=source, gravity=gravity, masses=masses, terms=terms,
                      reference=np.array([j.twist for j in model.joints], dtype=float),
                      ratios=np.array([j.ratio for j in model.joints], dtype=float),
                      metres_per_unit=model.metres_per_unit,
                      coefficients=np.zeros(len(terms)))


def active(comp: Compliance, theta: Array) -> tuple[Compliance, list[str]]:
    """The terms the samples can tell from a joint offset: a regressor that is nearly
    constant over them (a joint parallel to gravity, a mass on the axis) is dropped,
    and so is one that another term already spans. Returns the kept term and why each
    other was dropped."""
    phi = comp.regressors(theta)
    centred = phi - phi.mean(axis=0)
    spread = np.sqrt(np.mean(centred ** 2, axis=0))
    big = float(spread.max(initial=0.0))
    keep: list[int] = []
    why: list[str] = []
    for k in range(comp.size):
        if spread[k] <= MIN_VARIATION * max(big, 1e-300):
            why.append(f"term {k} constant over the samples (a joint offset)")
            continue
        idx = [*(i for i in keep if comp.terms[i].joint == comp.terms[k].joint), k]
        cols = centred[:, idx] / spread[idx]
        sv = np.linalg.svd(cols, compute_uv=False)
        if sv[-1] <= 1e-6 * sv[0]:
            why.append(f"term {k} spanned by the others")
            continue
        keep.append(k)
    kept = replace(comp, terms=tuple(comp.terms[k] for k in keep),
                   coefficients=comp.coefficients[keep],
                   sigma=None if comp.sigma is None else comp.sigma[keep],
                   _memo=[(np.atleast_2d(np.asarray(theta, dtype=float)), phi[:, keep])])
    return kept, why


def subset(comp: Compliance, keep: list[int] | NDArray[np.int_]) -> Compliance:
    """The term with only the coefficients ``keep`` (indices into its terms), their
    values and σ kept: what is left when insignificant terms are dropped."""
    keep = [int(k) for k in keep]
    memo = [(theta, phi[:, keep]) for theta, phi in comp._memo]
    return replace(comp, terms=tuple(comp.terms[k] for k in keep),
                   coefficients=comp.coefficients[keep],
                   sigma=None if comp.sigma is None else comp.sigma[keep], _memo=memo)


def candidate(model: Model, theta: Array,
              gravity: tuple[float, float, float] | None = None) -> Model:
    """``model`` with the compliance term to fit: its own (else unit masses placed from
    the geometry, :func:`from_geometry`), cut to the terms the joint values ``theta``
    can tell from joint offsets (:func:`active`); ``gravity`` replaces the term's
    direction. ConfigError when no term is left."""
    comp = model.compliance
    if comp is None:
        comp = from_geometry(model, None if gravity is None else np.asarray(gravity, float))
    elif gravity is not None:
        comp = replace(comp, gravity=unit_gravity(gravity), _memo=[])
    comp, _ = active(comp, theta)
    if not comp.size:
        raise ConfigError("compliance on: no joint of this model carries a gravity torque "
                          "that varies over the samples (every loaded axis is parallel to "
                          "gravity, or the gravity direction is wrong)", source="compliance")
    return replace(model, compliance=comp)
