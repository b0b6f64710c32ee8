"""Denavit–Hartenberg tables ↔ POE models: the geometry, pure numpy.

Conventions (rows are (d, θ, a, α); a is ``r`` in some texts; lengths in the table's
unit, angles in rad):

- ``dh`` (standard, distal): Tᵢ = Rz(θᵢ + qᵢ) Tz(dᵢ) Tx(aᵢ) Rx(αᵢ); joint i moves about
  (revolute) or along (prismatic: dᵢ + qᵢ) the z axis of frame i−1.
- ``mdh`` (modified, Craig): Tᵢ = Rx(αᵢ₋₁) Tx(aᵢ₋₁) Rz(θᵢ + qᵢ) Tz(dᵢ); row i holds
  (dᵢ, θᵢ, aᵢ₋₁, αᵢ₋₁) and joint i moves about the z axis of frame i.

FK(q) = base · T₁(q₁) ⋯ Tₙ(qₙ) · tool. As a POE model (eq. 1) each twist is the joint's
unit z-axis twist carried to the base by the zero-configuration frame, ξᵢ = Ad_{Mᵢ} ẑ,
and the tool is FK(0); the row's θ (or d) offset becomes part of the zero (eq. 7).

Back from a (calibrated) model (:func:`model_to_dh`), frames are placed on the common
normals of consecutive axes: x along ±(zᵢ × zᵢ₊₁), the sign taken so that x points as
close as possible to the previous x (|θ| ≤ π/2; a may then be negative). Parallel
consecutive axes (|zᵢ × zᵢ₊₁| < PARALLEL_TOLERANCE) take the standard convention that the
common normal passes through the previous frame's origin (d = 0). A nearly-but-not
parallel pair keeps its exact common normal, which lies far away (d ≈ offset/|sin|: the
DH singularity that Hayati's parametrisation avoids). FK is reproduced to round-off
times |d|: ~1e-12 of the reach for pairs 1e-4 rad off parallel, ~1e-10 at 1e-6 rad,
worst ~1e-8 of the reach near PARALLEL_TOLERANCE (there, the parallel convention's
error is as large). A free-calibrated robot's nominally parallel pair is typically
1e-5…1e-3 rad off parallel. A prismatic
joint's axis line is free; it is put through the previous frame's origin. The base
frame lies on axis 1 nearest the measurement origin (x from the measurement x), the
last frame on axis n nearest the tool origin (x from the tool's x); ``base`` and
``tool`` carry the rest, so FK is reproduced exactly (to round-off).

The DH.yaml file format is :mod:`poe_calibration.io.dh`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.errors import ConfigError, ModelError
from poe_calibration.core.model.model import LENGTH_UNITS, Joint, JointType, Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
Convention = Literal["dh", "mdh"]
CONVENTIONS: tuple[str, ...] = ("dh", "mdh")
# |sin| between consecutive axis directions below which they count as parallel: where
# the FK error of the parallel convention (≈ |sin|·reach) meets the round-off of the
# exact common normal (≈ ε·reach/|sin|, its distance d growing as 1/|sin|)
PARALLEL_TOLERANCE = 1e-8
_Z_TWIST = np.array([0.0, 0, 0, 0, 0, 1])
_Z_SLIDE = np.array([0.0, 0, 1, 0, 0, 0])


@dataclass(frozen=True)
class DHTable:
    """A DH or modified-DH table with its base and tool transforms."""

    convention: Convention
    rows: Array  # (n, 4): d, theta, a, alpha
    joint_types: tuple[str, ...]
    base: Array  # (4, 4)
    tool: Array  # (4, 4)
    length_unit: str = "m"
    joint_names: tuple[str, ...] = ()
    limits: tuple[tuple[float, float] | None, ...] = ()
    name: str = "dh_model"

    def to_model(self) -> Model:
        return model_from_dh(self.rows, self.convention, joint_types=self.joint_types,
                             base=self.base, tool=self.tool, length_unit=self.length_unit,
                             joint_names=self.joint_names or None,
                             limits=self.limits or None, name=self.name)

    def forward(self, theta: ArrayLike) -> Array:
        """FK (m, 4, 4) straight from the table: base · ∏ Tᵢ(qᵢ) · tool."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        out = np.empty((theta.shape[0], 4, 4))
        for s, q in enumerate(theta):
            g = self.base.copy()
            for i, (d, th, a, al) in enumerate(self.rows):
                if self.joint_types[i] == "prismatic":
                    d = d + q[i]
                else:
                    th = th + q[i]
                g = g @ link_transform(self.convention, d, th, a, al)
            out[s] = g @ self.tool
        return out


def _rot(axis: str, angle: float) -> Array:
    from scipy.spatial.transform import Rotation

    g = np.eye(4)
    g[:3, :3] = Rotation.from_euler(axis, angle).as_matrix()
    return g


def _trans(axis: int, dist: float) -> Array:
    g = np.eye(4)
    g[axis, 3] = dist
    return g


def link_transform(convention: str, d: float, theta: float, a: float, alpha: float) -> Array:
    """One row's 4×4 transform, Rz Tz Tx Rx (dh) or Rx Tx Rz Tz (mdh)."""
    if convention == "dh":
        return _rot("z", theta) @ _trans(2, d) @ _trans(0, a) @ _rot("x", alpha)
    return _rot("x", alpha) @ _trans(0, a) @ _rot("z", theta) @ _trans(2, d)


def model_from_dh(rows: Sequence[Sequence[float]] | Array, convention: str = "dh", *,
                  joint_types: tuple[str, ...] | list[str] | None = None,
                  base: ArrayLike | None = None, tool: ArrayLike | None = None,
                  length_unit: str = "m", joint_names: tuple[str, ...] | list[str] | None = None,
                  limits: Any = None, name: str = "dh_model",
                  source: str = "<dh table>") -> Model:
    """The POE model (eq. 1) of a DH / MDH table (see the module docstring).

    ``rows`` is (n, 4): (d, θ offset, a, α). ``joint_types`` defaults to all revolute;
    ``base``/``tool`` to identity; lengths in ``length_unit`` (also the model's unit).
    ModelError names the row and column of a bad entry.
    """
    if convention not in CONVENTIONS:
        raise ModelError(f"convention: expected one of {', '.join(CONVENTIONS)}, got "
                         f"{convention!r}", source=source)
    if length_unit not in LENGTH_UNITS:
        raise ModelError(f"length_unit: expected one of {', '.join(LENGTH_UNITS)}, got "
                         f"{length_unit!r}", source=source)
    raw = list(rows)
    if not raw:
        raise ModelError("rows: expected at least one row (d, theta, a, alpha)", source=source)
    table = np.empty((len(raw), 4))
    for i, row in enumerate(raw):
        try:
            vals = [float(x) for x in row]
        except (TypeError, ValueError) as err:
            raise ModelError(f"row {i + 1}: expected 4 numbers (d, theta, a, alpha), got "
                             f"{row!r}", source=source) from err
        if len(vals) != 4:
            raise ModelError(f"row {i + 1}: expected 4 columns (d, theta, a, alpha), got "
                             f"{len(vals)}", source=source)
        for col, v in zip(("d", "theta", "a", "alpha"), vals, strict=True):
            if not math.isfinite(v):
                raise ModelError(f"row {i + 1} column {col}: expected a finite number, got "
                                 f"{v!r}", source=source)
        table[i] = vals
    n = table.shape[0]
    types = tuple(joint_types) if joint_types is not None else ("revolute",) * n
    if len(types) != n:
        raise ModelError(f"rows: {n} rows but {len(types)} joint types; expected one row per "
                         f"joint", source=source)
    for i, t in enumerate(types):
        if t not in ("revolute", "prismatic"):
            raise ModelError(f"row {i + 1}: joint type {t!r}; expected revolute or prismatic",
                             source=source)
    names = tuple(joint_names) if joint_names is not None else tuple(
        f"joint_{i + 1}" for i in range(n))
    if len(names) != n:
        raise ModelError(f"rows: {n} rows but {len(names)} joint names", source=source)
    lims = tuple(limits) if limits is not None else (None,) * n
    if len(lims) != n:
        raise ModelError(f"rows: {n} rows but {len(lims)} joint limits", source=source)
    g = se3.checked_rigid(np.eye(4) if base is None else base, "base", source)
    tool_g = se3.checked_rigid(np.eye(4) if tool is None else tool, "tool", source)
    joints = []
    for i, (d, th, a, al) in enumerate(table):
        if convention == "dh":
            axis_frame = g  # joint i moves about z of frame i−1
            g = g @ link_transform("dh", d, th, a, al)
        else:
            g = g @ link_transform("mdh", d, th, a, al)
            axis_frame = g  # Rz Tz commute: frame i's z is joint i's axis
        zt = _Z_SLIDE if types[i] == "prismatic" else _Z_TWIST
        twist = se3.adjoint(axis_frame) @ zt
        given = lims[i]
        lim = None if given is None else (float(given[0]), float(given[1]))
        # checked above: revolute or prismatic
        joint_type = cast(JointType, types[i])
        joints.append(Joint(name=names[i], type=joint_type, twist=twist, limits=lim))
    return Model(name=name, joints=tuple(joints), tool=g @ tool_g, length_unit=length_unit,
                 extra={"description": f"from a {convention.upper()} table ({source})"})


# ---------------------------------------------------------------- model → DH table


def _unit(x: Array) -> Array:
    return x / np.linalg.norm(x)


def _perp(x: Array, z: Array) -> Array | None:
    """The unit part of x perpendicular to unit z, None if x is (nearly) along z."""
    p = x - (x @ z) * z
    n = np.linalg.norm(p)
    return p / n if n > 1e-9 else None


def _first_perp(z: Array, *candidates: Array) -> Array:
    """The unit part perpendicular to unit z of the first candidate not along z, else of
    the x or y axis (z cannot lie along both)."""
    for x in (*candidates, np.array([1.0, 0, 0]), np.array([0.0, 1, 0])):
        p = _perp(x, z)
        if p is not None:
            return p
    raise AssertionError(f"no direction perpendicular to {z}")  # unreachable for unit z


def _normal(p1: Array, z1: Array, p2: Array, z2: Array, ref: Array,
            x_ref: Array) -> tuple[Array, Array, Array]:
    """Common normal of lines (p1, z1) → (p2, z2): its feet on each and its unit x.

    ``ref`` (a point of line 1) fixes the normal of parallel lines (through ref);
    ``x_ref`` picks the sign of x, and is x for coincident lines.
    """
    c = np.cross(z1, z2)
    s = np.linalg.norm(c)
    if s < PARALLEL_TOLERANCE:
        foot1 = ref
        foot2 = se3.foot_on_axis(p2, z2, ref)
        gap = foot2 - foot1
        x = _first_perp(z1, *((gap,) if np.linalg.norm(gap) > 1e-12 else ()), x_ref)
        foot2 = foot1 + (gap @ x) * x if np.linalg.norm(gap) > 1e-12 else foot1
    else:
        x = c / s
        # feet p1 + t1 z1, p2 + t2 z2 of the join ⟂ both; cross-product form (no 1 − b²
        # cancellation for nearly parallel lines)
        r = p2 - p1
        t1 = (np.cross(r, z2) @ c) / (s * s)
        t2 = (np.cross(r, z1) @ c) / (s * s)
        foot1, foot2 = p1 + t1 * z1, p2 + t2 * z2
    if x @ x_ref < 0:
        x = -x
    return foot1, foot2, x


def _frame(origin: Array, z: Array, x: Array) -> Array:
    x = _unit(x - (x @ z) * z)  # exact ⟂ z (a nearly-parallel pair taken as parallel)
    g = np.eye(4)
    g[:3, 0], g[:3, 2] = x, z
    g[:3, 1] = np.cross(z, x)
    g[:3, 3] = origin
    return g


def _row(convention: str, a_frame: Array, b_frame: Array) -> Array:
    """(d, θ, a, α) of the link transform a_frame⁻¹ b_frame of the given convention."""
    xa, za, oa = a_frame[:3, 0], a_frame[:3, 2], a_frame[:3, 3]
    xb, zb, ob = b_frame[:3, 0], b_frame[:3, 2], b_frame[:3, 3]
    delta = ob - oa
    if convention == "dh":  # Rz(θ) Tz(d) Tx(a) Rx(α): θ about za, α about xb
        theta = math.atan2(np.cross(xa, xb) @ za, xa @ xb)
        alpha = math.atan2(np.cross(za, zb) @ xb, za @ zb)
        return np.array([delta @ za, theta, delta @ xb, alpha])
    # Rx(α) Tx(a) Rz(θ) Tz(d): α about xa, θ about zb
    alpha = math.atan2(np.cross(za, zb) @ xa, za @ zb)
    theta = math.atan2(np.cross(xa, xb) @ zb, xa @ xb)
    return np.array([delta @ zb, theta, delta @ xa, alpha])


def model_to_dh(model: Model, convention: str = "dh") -> DHTable:
    """The DH / MDH table, base and tool of ``model`` (see the module docstring).

    Joint zeros stay the model's: the table's θ (or d) column is the zero offset, so
    ``table.forward(θ)`` equals the model's g(θ) (eq. 1). Ratios must be 1 and helical
    joints are refused (a DH table has neither).
    """
    if convention not in CONVENTIONS:
        raise ConfigError(f"convention: expected one of {', '.join(CONVENTIONS)}, got "
                          f"{convention!r}")
    for j in model.joints:
        if j.type == "helical":
            raise ModelError(f"joint {j.name!r}: a helical joint has no DH form")
        if j.ratio != 1.0:
            raise ModelError(f"joint {j.name!r}: a DH table cannot hold a reduction ratio "
                             f"({j.ratio!r})")
    prismatic = np.array([j.type == "prismatic" for j in model.joints])
    directions, points = se3.twist_axis(np.array([j.twist for j in model.joints]), prismatic)
    lines: list[tuple[Array | None, Array]] = [  # (a point on the axis or None, axis)
        (None if prismatic[k] else points[k], directions[k]) for k in range(model.n)]
    n = model.n
    tool = np.array(model.tool, dtype=float)

    def fix(k: int, through: Array) -> tuple[Array, Array]:
        p, z = lines[k]
        return (through if p is None else p), z

    # base frame: on axis 1 nearest the measurement origin, x from the measurement x
    p1, z1 = fix(0, np.zeros(3))
    o0 = se3.foot_on_axis(p1, z1, np.zeros(3))
    x0 = _first_perp(z1)
    frames = [_frame(o0, z1, x0)]
    axes = [(p1, z1)]  # (point, direction) of each axis placed so far
    if convention == "dh":
        # frame i (1..n−1): z along axis i+1, origin on it at the normal from axis i
        for i in range(1, n):
            prev = frames[-1]
            pa, za = axes[i - 1]
            pb, zb = fix(i, prev[:3, 3])
            axes.append((pb, zb))
            _, foot_b, x = _normal(pa, za, pb, zb, prev[:3, 3], prev[:3, 0])
            frames.append(_frame(foot_b, zb, x))
        # frame n: z along axis n, on it nearest the tool origin
        pa, za = axes[n - 1]
        on = se3.foot_on_axis(pa, za, tool[:3, 3])
    else:
        # frame i (1..n−1): z along axis i, origin on it at the normal to axis i+1
        foot = se3.foot_on_axis(p1, z1, o0)
        for i in range(n - 1):
            prev = frames[-1]
            pa, za = axes[i]
            pb, zb = fix(i + 1, foot)
            axes.append((pb, zb))
            foot_a, foot_b, x = _normal(pa, za, pb, zb, foot, prev[:3, 0])
            frames.append(_frame(foot_a, za, x))
            foot = foot_b
        pa, za = axes[n - 1]
        on = se3.foot_on_axis(pa, za, tool[:3, 3])
    prev_x = frames[-1][:3, 0]
    xn = _first_perp(za, tool[:3, 0], prev_x, tool[:3, 1])
    frames.append(_frame(on, za, xn))
    rows = np.array([_row(convention, frames[i], frames[i + 1]) for i in range(n)])
    base = frames[0]
    return DHTable(convention=cast(Convention, convention), rows=rows,  # checked above
                   joint_types=tuple(j.type for j in model.joints),
                   base=base, tool=se3.inverse(frames[-1]) @ tool,
                   length_unit=model.length_unit, joint_names=model.joint_names,
                   limits=tuple(j.limits for j in model.joints), name=model.name)
