"""The POE model: joints, tool frame, reduction ratios, screw pitch, relations, targets.

Forward kinematics with reduction ratios (eq. 33):

    g(θ) = exp(ξ̂₁ r₁θ₁) ⋯ exp(ξ̂ₙ rₙθₙ) exp(Γ̂)

Every joint is one exponential factor. A helical joint whose pitch is calibrated is
decomposed as in eqs. (44)–(46): its factor keeps the rotational part ξ' (pitch removed)
and its translation h·rⱼθⱼ is carried by the prismatic joint named as its
``screw_axis`` (the ball-screw spline of a SCARA), whose factor coordinate becomes
rₐθₐ + h·rⱼθⱼ. All frames are the measurement frame; lengths are in the model's unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import ModelError

if TYPE_CHECKING:
    from poe_calibration.core.model.compliance import Compliance
    from poe_calibration.core.model.kinematics import Chain

Array = NDArray[np.float64]
# The paper's laser tracker (III.E): the noise a model without a measurement section is
# whitened with first, and the simulations' default
PAPER_SIGMA_POSITION_M = 2e-5  # m, per coordinate (0.02 mm)
PAPER_SIGMA_ORIENTATION = 2e-4  # rad, per axis
JointType = Literal["revolute", "prismatic", "helical"]
ConstraintKind = Literal["parallel", "perpendicular", "intersecting"]
JOINT_TYPES: tuple[str, ...] = ("revolute", "prismatic", "helical")
CONSTRAINT_KINDS: tuple[str, ...] = ("parallel", "perpendicular", "intersecting")
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3}  # metres per unit


@dataclass(frozen=True)
class Joint:
    """One joint at the zero configuration.

    ``twist`` is [v; ω] in the measurement frame: ω unit and v·ω = 0 for a revolute
    joint, ω = 0 and |v| = 1 for a prismatic one, ω unit and pitch h = v·ω for a helical
    one (eq. 44). ``ratio`` maps the reported coordinate θ to the joint's motion rθ
    (eq. 33). ``screw_axis`` (helical only) names the prismatic joint that carries the
    screw's translation (eq. 46), which makes the pitch identifiable.
    """

    name: str
    type: JointType
    twist: Array
    ratio: float = 1.0
    limits: tuple[float, float] | None = None
    screw_axis: str | None = None

    @property
    def pitch(self) -> float:
        """h = v·ω; zero for revolute and prismatic joints."""
        return float(self.twist[:3] @ self.twist[3:]) if self.type == "helical" else 0.0


@dataclass(frozen=True)
class Constraint:
    """A joint relation kept by the constrained and projection methods (III.A–D).

    ``parallel``/``perpendicular`` with k joints means every pair; ``intersecting``
    means all the axes pass through one common point.
    """

    kind: ConstraintKind
    joints: tuple[str, ...]


@dataclass(frozen=True)
class Target:
    """A retro-reflector (or marker) on the tool: its position in the tool frame, seen
    by a laser tracker or motion capture as a point, not a pose."""

    name: str
    position: Array  # (3,), model length unit


@dataclass(frozen=True)
class Measurement:
    """Measurement noise used to whiten the residual (standard deviations).

    ``sigma_position``/``sigma_orientation`` are one number each (the RMS over the axes
    when per-axis values are given in ``position_axes``/``orientation_axes``). The
    noise lives along the axes of ``noise_frame`` (``core.measurement.noise``): ``measurement`` (a
    tracker), ``tool`` (a wrist camera seeing a fixed board), or None when not stated.
    """

    sigma_position: float  # model length unit
    sigma_orientation: float  # rad
    noise_frame: str | None = None
    position_axes: tuple[float, float, float] | None = None  # per axis of the frame
    orientation_axes: tuple[float, float, float] | None = None

    def position_sigmas(self) -> NDArray[np.float64]:
        """σ per axis (3,), model length unit."""
        return np.array(self.position_axes or (self.sigma_position,) * 3, dtype=float)

    def orientation_sigmas(self) -> NDArray[np.float64]:
        """σ per axis (3,), rad."""
        return np.array(self.orientation_axes or (self.sigma_orientation,) * 3, dtype=float)

    def scaled(self, length: float) -> Measurement:
        """The same noise with lengths multiplied by ``length`` (a change of length unit):
        frame and orientation kept, position sigmas (per axis too) scaled."""
        axes = self.position_axes
        return replace(self, sigma_position=self.sigma_position * length,
                       position_axes=None if axes is None else
                       (axes[0] * length, axes[1] * length, axes[2] * length))


@dataclass(frozen=True)
class Model:
    """A serial robot's POE model: joints, tool, relations, what to calibrate."""

    name: str
    joints: tuple[Joint, ...]
    tool: Array  # (4, 4) tool frame at the zero configuration, exp(Γ̂)
    length_unit: str = "m"
    constraints: tuple[Constraint, ...] = ()
    calibrate_ratios: frozenset[str] = frozenset()
    measurement: Measurement | None = None
    targets: tuple[Target, ...] = ()  # tool-frame points for position-only measurement
    extra: dict[str, object] = field(default_factory=dict)  # kept verbatim in files
    # joint compliance under gravity (core.model.compliance): None for a geometric model
    compliance: Compliance | None = None
    compliance_mode: str | None = None  # the model file's auto/off/on, if it states one

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def metres_per_unit(self) -> float:
        return LENGTH_UNITS[self.length_unit]

    @property
    def joint_si_scale(self) -> NDArray[np.float64]:
        """(n,) SI per model unit of each joint coordinate θ: metres per length unit for
        prismatic joints, 1 for revolute and helical ones (rad on both sides)."""
        return np.array([self.metres_per_unit if j.type == "prismatic" else 1.0
                         for j in self.joints])

    def index(self, name: str, *, where: str = "") -> int:
        """Position of joint ``name``; a ModelError naming ``where`` if absent."""
        try:
            return self.joint_names.index(name)
        except ValueError as err:
            raise ModelError(f"unknown joint {name!r}; the model's joints are "
                             f"{', '.join(self.joint_names)}", source=where or None) from err

    def default_measurement(self) -> Measurement:
        """The model's measurement noise, or the paper's laser tracker's
        (``PAPER_SIGMA_POSITION_M``, ``PAPER_SIGMA_ORIENTATION``)."""
        if self.measurement is not None:
            return self.measurement
        return Measurement(PAPER_SIGMA_POSITION_M / self.metres_per_unit,
                           PAPER_SIGMA_ORIENTATION)

    def with_chain(self, chain: Chain) -> Model:
        """This model with the twists, tool, ratios and pitches of ``chain``."""
        joints = []
        for k, joint in enumerate(self.joints):
            twist = chain.twists[k].copy()
            if chain.screw_of[k] >= 0:  # back to the full screw twist form (eq. 44)
                twist[:3] += chain.pitch[k] * twist[3:]
            joints.append(replace(joint, twist=twist, ratio=float(chain.ratios[k])))
        targets = tuple(replace(t, position=chain.targets[i].copy())
                        for i, t in enumerate(self.targets))
        return replace(self, joints=tuple(joints), tool=chain.tool.copy(), targets=targets,
                       compliance=chain.compliance)


def counts(model: Model) -> tuple[int, int]:
    """(r, t): revolute-like (revolute and helical) and prismatic joint counts."""
    t = sum(j.type == "prismatic" for j in model.joints)
    return model.n - t, t


def identifiable_dimension(model: Model, *, points: bool = False) -> int:
    """4r + 2t + 6 geometric parameters for full poses, 4r + 2t + 3K for K measured
    targets (the tool frame is then absorbed by the targets), plus calibrated ratios
    and pitches."""
    r, t = counts(model)
    tool = 3 * len(model.targets) if points else 6
    return 4 * r + 2 * t + tool + len(model.calibrate_ratios) + len(pitch_joints(model))


def pitch_joints(model: Model) -> tuple[str, ...]:
    """Helical joints whose pitch is identified (decomposed with a screw axis)."""
    return tuple(j.name for j in model.joints if j.type == "helical" and j.screw_axis)


def random_theta(model: Model, m: int, rng: np.random.Generator) -> Array:
    """m joint vectors uniform within the joint limits (±π where none is given)."""
    lo = np.array([j.limits[0] if j.limits else -np.pi for j in model.joints])
    hi = np.array([j.limits[1] if j.limits else np.pi for j in model.joints])
    return lo + (hi - lo) * rng.random((m, model.n))
