"""Forward kinematics of a POE model: the :class:`Chain` identification works on.

Forward kinematics with reduction ratios (eq. 33):

    g(θ) = exp(ξ̂₁ r₁θ₁) ⋯ exp(ξ̂ₙ rₙθₙ) exp(Γ̂)

Every joint is one exponential factor. A helical joint whose pitch is calibrated is
decomposed as in eqs. (44)–(46): its factor keeps the rotational part ξ' (pitch removed)
and its translation h·rⱼθⱼ is carried by the prismatic joint named as its
``screw_axis``, whose factor coordinate becomes rₐθₐ + h·rⱼθⱼ. The factors, their
Adjoints (eq. 2a) and the tool pose are batched over samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.spatial import se3

if TYPE_CHECKING:
    from poe_calibration.core.model.compliance import Compliance
    from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
_EYE4, _EYE6 = np.eye(4), np.eye(6)


@dataclass(frozen=True)
class Chain:
    """The numbers identification works on: one exponential factor per joint.

    ``twists`` (n, 6) are the factor twists (a decomposed helical joint's rotational
    part ξ'); ``screw_of[j]`` is the factor index carrying joint j's screw translation
    (−1 if none) and ``pitch[j]`` its pitch h. ``compliance``: the joint-space term
    θ_eff = θ + δθ(θ) under gravity (``core.model.compliance``), None for a geometric model.
    """

    twists: Array
    tool: Array
    ratios: Array
    pitch: Array
    screw_of: NDArray[np.int_]
    prismatic: NDArray[np.bool_]
    targets: Array = field(default_factory=lambda: np.zeros((0, 3)))  # (K, 3) tool frame
    compliance: Compliance | None = None

    @staticmethod
    def from_model(model: Model) -> Chain:
        n = model.n
        twists = np.array([j.twist for j in model.joints], dtype=float).reshape(n, 6)
        pitch = np.zeros(n)
        screw_of = np.full(n, -1, dtype=int)
        for k, joint in enumerate(model.joints):
            if joint.type == "helical" and joint.screw_axis is not None:
                pitch[k] = joint.pitch
                twists[k, :3] -= pitch[k] * twists[k, 3:]  # ξ' of eq. (44)
                screw_of[k] = model.index(joint.screw_axis)
        return Chain(twists=twists, tool=np.array(model.tool, dtype=float),
                     ratios=np.array([j.ratio for j in model.joints], dtype=float),
                     pitch=pitch, screw_of=screw_of,
                     prismatic=np.array([j.type == "prismatic" for j in model.joints]),
                     targets=np.array([t.position for t in model.targets],
                                      dtype=float).reshape(-1, 3),
                     compliance=model.compliance)

    @property
    def n(self) -> int:
        return int(self.twists.shape[0])

    def effective(self, theta: Array) -> Array:
        """The deflected joint values θ + δθ(θ) (m, n); θ itself for a geometric chain."""
        theta = np.asarray(theta, dtype=float)
        if self.compliance is None or not self.compliance.size:
            return theta
        return theta + self.compliance.deflection(theta)

    def coordinates(self, theta: Array) -> Array:
        """Factor coordinates q (m, n): rⱼθⱼ of the deflected joints, plus h·rⱼθⱼ on a
        screw axis (eq. 46)."""
        q = self.effective(np.atleast_2d(theta)) * self.ratios
        for j in np.flatnonzero(self.screw_of >= 0):
            q[:, self.screw_of[j]] += self.pitch[j] * q[:, j]
        return q

    @cached_property
    def _split(self) -> Array:
        """(2, n, 6): each factor twist as a zero-pitch rotation ξ₀ and a translation
        along its axis, h[ω; 0] (revolute, helical) or [v; 0] (prismatic, ξ₀ = 0); the
        two commute."""
        t = self.twists
        out = np.zeros((2, self.n, 6))
        np.multiply(se3.dot(t[:, 3:], t[:, :3])[:, None], t[:, 3:], out=out[1, :, :3])
        if self.prismatic.any():
            out[1, self.prismatic] = t[self.prismatic]
        np.subtract(t, out[1], out=out[0])
        return out

    @cached_property
    def _exp_series(self) -> Array:
        """(n, 4, 16): exp(ξ̂q) = I + sin q ξ̂₀ + (1 − cos q) ξ̂₀² + q (h[ω; 0])^, since
        ξ̂₀³ = −ξ̂₀ for a unit ω and ξ̂₀ times the translation is zero."""
        x0, tx = se3.hat(self._split)
        out = np.empty((self.n, 4, 16))
        out[:, 0], out[:, 1], out[:, 3] = _EYE4.ravel(), x0.reshape(-1, 16), tx.reshape(-1, 16)
        out[:, 2] = (x0 @ x0).reshape(-1, 16)
        return out

    @cached_property
    def _adjoint_series(self) -> Array:
        """(n, 6, 36): Ad_{exp(ξ̂q)} = (I + sin q ad₀ + (1 − cos q) ad₀²)(I + q ad_t) for
        the translation t = h[ω; 0] along the axis (ad₀³ = −ad₀, ad_t² = 0)."""
        a0, at = se3.ad(self._split)
        out = np.empty((self.n, 6, 6, 6))
        out[:, 0], out[:, 1], out[:, 3] = _EYE6, a0, at
        np.matmul(a0, a0, out=out[:, 2])
        np.matmul(out[:, 1:3], at[:, None], out=out[:, 4:6])
        return out.reshape(self.n, 6, 36)

    def coefficients(self, theta: Array, undeflected: Array | None = None) -> Array:
        """The functions of the factor coordinates q that the factors are linear in,
        [1, sin q, 1 − cos q, q, q sin q, q (1 − cos q)] (n, m, 6). They depend on the
        chain only through its ratios, pitches and compliance coefficients, so callers
        may keep them. ``undeflected``: those of the same ratios and pitches without the
        compliance term, of which only the deflected joints' rows are recomputed."""
        if undeflected is not None and self.compliance is not None and self.compliance.size:
            rows = self.deflected_rows
            out = undeflected.copy()
            out[rows] = _series(self.coordinates(np.atleast_2d(theta))[:, rows].T[..., None])
            return out
        return _series(self.coordinates(np.atleast_2d(theta)).T[..., None])

    @cached_property
    def deflected_rows(self) -> NDArray[np.int_]:
        """Factors whose coordinate the compliance term moves: its joints and their
        screw axes (eq. 46)."""
        assert self.compliance is not None
        joints = np.unique(self.compliance.joints)
        screws = self.screw_of[joints]
        return np.union1d(joints, screws[screws >= 0])

    def factors(self, coefficients: Array) -> Array:
        """exp(ξ̂ₖ qₖ) (n, m, 4, 4) for every factor and sample, from ``coefficients``:
        one product with the constant series matrices, exact for any angle."""
        out = coefficients[..., :4] @ self._exp_series
        return out.reshape(*out.shape[:2], 4, 4)

    def factor_adjoints(self, coefficients: Array) -> Array:
        """Ad_{exp(ξ̂ₖ qₖ)} (n, m, 6, 6), like ``factors``."""
        out = coefficients @ self._adjoint_series
        return out.reshape(*out.shape[:2], 6, 6)

    def cumulative_adjoints(self, theta: Array, coefficients: Array | None = None,
                            left: Array | None = None) -> Array:
        """Ad_{C₀} … Ad_{Cₙ} side by side per sample (m, 6, n+1, 6), the layout the
        Jacobian multiplies in one product; Ad_{Cₖ} = Ad_{Cₖ₋₁} Ad_{exp(ξ̂ₖqₖ)}. With
        ``left`` (m, 6, 6), every block is premultiplied by it (W Ad_{Cₖ})."""
        e = self.factor_adjoints(self.coefficients(theta) if coefficients is None
                                 else coefficients)
        ads = np.empty((e.shape[1], 6, self.n + 1, 6))
        ads[:, :, 0] = _EYE6 if left is None else left
        for k in range(self.n):
            np.matmul(ads[:, :, k], e[k], out=ads[:, :, k + 1])
        return ads

    @cached_property
    def _tool_series(self) -> Array:
        """``_exp_series`` with the tool frame folded into the last factor: the series of
        exp(ξ̂ₙqₙ) Γ, linear in the same coefficients."""
        out = self._exp_series.copy()
        out[-1] = (out[-1].reshape(4, 4, 4) @ self.tool).reshape(4, 16)
        return out

    def forward(self, theta: Array, coefficients: Array | None = None) -> Array:
        """Tool poses g(θ) (m, 4, 4), eq. (1)/(33)/(46), batched over samples."""
        c = self.coefficients(theta) if coefficients is None else coefficients
        e = c[..., :4] @ self._tool_series  # exp(ξ̂₁q₁), …, exp(ξ̂ₙqₙ) Γ
        return _product(e.reshape(*e.shape[:2], 4, 4))

    def updated(self, eta: Array, eta_tool: Array, offsets: Array,
                d_ratio: Array, d_pitch: Array, d_targets: Array | None = None,
                d_compliance: Array | None = None) -> Chain:
        """Apply an identification step exactly.

        Adjoint errors: ξₖ ← Ad_{exp(δηₖ)} ξₖ and Γ ← exp(δη_Γ) Γ. A joint offset δqₖ is
        replaced by its equivalent Adjoint errors exp(ξₖ δqₖ) on every later factor
        and the tool (eq. 7), so the model stays free of offsets. Several offsets are
        applied from the last joint back: each exponential is then of a twist no other
        offset has moved yet, and the product is that of the offsets themselves
        (from the first joint forward, a later joint's exponential would be of its
        unmoved twist, wrong by their commutator).
        """
        twists, tool = self.twists, self.tool
        # every exponential of the step in one batched call: offsets, δηₖ, δη_Γ
        if offsets.any():
            moved = np.flatnonzero(offsets)[::-1]
            exps = se3.exp(np.concatenate([twists[moved] * offsets[moved, None], eta,
                                           eta_tool[None]]))
            twists = twists.copy()
            for i, k in enumerate(moved):
                twists[k + 1:] = twists[k + 1:] @ se3.adjoint(exps[i]).T
                tool = exps[i] @ tool
            exps = exps[moved.size:]
        else:
            exps = se3.exp(np.concatenate([eta, eta_tool[None]]))
        ad_eta = se3.adjoint(exps[:self.n])  # (n, 6, 6)
        twists = normalise_twists((ad_eta @ twists[:, :, None])[:, :, 0], self.prismatic)
        tool = exps[-1] @ tool
        targets = self.targets if d_targets is None or not d_targets.size else (
            self.targets + d_targets)
        comp = self.compliance
        if comp is not None and d_compliance is not None and d_compliance.size:
            comp = comp.with_coefficients(comp.coefficients + d_compliance)
        # the constructor, not dataclasses.replace: this runs at every trial step
        return Chain(twists, tool, self.ratios + d_ratio if d_ratio.any() else self.ratios,
                     self.pitch + d_pitch if d_pitch.any() else self.pitch, self.screw_of,
                     self.prismatic, targets, comp)

    def points(self, theta: Array, markers: NDArray[np.int_],
               coefficients: Array | None = None) -> tuple[Array, Array]:
        """Measurement-frame positions (m, 3) of the targets seen at each sample, and
        the tool poses (m, 4, 4)."""
        g = self.forward(theta, coefficients)
        t = self.targets[markers]
        return np.einsum("mij,mj->mi", g[:, :3, :3], t) + g[:, :3, 3], g


def _series(qt: Array) -> Array:
    """[1, sin q, 1 − cos q, q, q sin q, q (1 − cos q)] along a last axis of q (…, 1)."""
    s, c1 = np.sin(qt), 1.0 - np.cos(qt)
    return np.concatenate([np.ones_like(qt), s, c1, qt, qt * s, qt * c1], axis=2)


def _product(e: Array) -> Array:
    """e[0] @ e[1] @ … @ e[k−1] of a stack (k, m, 4, 4). Neighbours are paired first in
    one batched product: at these sizes numpy's cost is per call, not per matrix."""
    if e.shape[0] >= 4:
        half = e.shape[0] // 2
        pairs = e[0:2 * half:2] @ e[1:2 * half:2]
        e = pairs if e.shape[0] % 2 == 0 else np.concatenate([pairs, e[-1:]])
    out = e[0]
    for f in e[1:]:
        out = out @ f
    return out


def normalise_twists(twists: Array, prismatic: NDArray[np.bool_]) -> Array:
    """Remove round-off drift: unit ω (unit v for prismatic joints)."""
    halves = twists.reshape(-1, 2, 3)
    norms = np.sqrt(se3.dot(halves, halves))  # |v|, |ω| per twist
    if not prismatic.any():
        return twists / norms[:, 1:]
    out = twists / np.where(prismatic, norms[:, 0], norms[:, 1])[:, None]
    out[prismatic, 3:] = 0.0
    return out
