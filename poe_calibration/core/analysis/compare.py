"""How a calibrated model differs from its nominal: per joint axis and tool frame.

Each joint's axis is a line (revolute, helical) or a direction (prismatic), read from
its twist by :func:`poe_calibration.core.spatial.se3.twist_axis`. The correction of a joint is
the angle between the two axes (tilt), the distance between the two lines (shift), and
the changes of its reduction ratio (eq. 33) and, for a helical joint, of its pitch
(eq. 44). All in the measurement frame, lengths in the model's unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.model.model import JointType, Model
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
PARALLEL = 1e-9  # |d₁ × d₂| below which two lines are taken as parallel


@dataclass(frozen=True)
class JointCorrection:
    """One joint's change from the nominal to the calibrated model."""

    joint: str
    type: JointType
    tilt_deg: float  # angle between the two axes, deg
    shift: float | None  # distance between the two axis lines; None for prismatic
    ratio_nominal: float
    ratio_change: float
    pitch_change: float | None  # length per rad; None unless helical


def axis_tilt(d1: ArrayLike, d2: ArrayLike) -> Array:
    """Angles (…,) in rad, within [0, π/2], between unit directions (…, 3), whichever
    way each points: atan2(|d₁ × d₂|, |d₁·d₂|), exact for the small tilts a
    calibration finds (an arccos of the dot product loses them)."""
    d1, d2 = np.asarray(d1, dtype=float), np.asarray(d2, dtype=float)
    normal = se3.cross(d1, d2)
    sin = np.sqrt(se3.dot(normal, normal))
    return np.arctan2(sin, np.abs(se3.dot(d1, d2)))


def line_distance(p1: ArrayLike, d1: ArrayLike, p2: ArrayLike, d2: ArrayLike) -> Array:
    """Distances (…,) between the lines pᵢ + t dᵢ (unit dᵢ, …, 3): along the common
    normal d₁ × d₂, or from p₂ to line 1 where the lines are parallel (|d₁ × d₂| below
    ``PARALLEL``), where the normal is undefined."""
    p1, d1, p2, d2 = (np.asarray(x, dtype=float) for x in (p1, d1, p2, d2))
    gap = p2 - p1
    normal = se3.cross(d1, d2)
    sin = np.sqrt(se3.dot(normal, normal))
    parallel = sin < PARALLEL
    along = se3.cross(gap, d1)
    skew = np.abs(se3.dot(gap, normal)) / np.where(parallel, 1.0, sin)
    return np.where(parallel, np.sqrt(se3.dot(along, along)), skew)


def joint_corrections(nominal: Model, calibrated: Model) -> list[JointCorrection]:
    """Per joint of two models of one robot: axis tilt (deg), axis shift (model units,
    revolute and helical joints), ratio change and, for helical joints, pitch change."""
    if nominal.n != calibrated.n:
        raise ValueError(f"the models have {nominal.n} and {calibrated.n} joints")
    prismatic = np.array([j.type == "prismatic" for j in nominal.joints])
    da, pa = se3.twist_axis(np.array([j.twist for j in nominal.joints]), prismatic)
    db, pb = se3.twist_axis(np.array([j.twist for j in calibrated.joints]), prismatic)
    tilt = np.degrees(axis_tilt(da, db))
    shift = line_distance(pa, da, pb, db)  # NaN for prismatic joints
    return [JointCorrection(
        joint=a.name, type=a.type, tilt_deg=float(tilt[k]),
        shift=None if prismatic[k] else float(shift[k]), ratio_nominal=a.ratio,
        ratio_change=b.ratio - a.ratio,
        pitch_change=(b.pitch - a.pitch) if a.type == "helical" else None)
        for k, (a, b) in enumerate(zip(nominal.joints, calibrated.joints, strict=True))]


def tool_change(nominal: Model, calibrated: Model) -> tuple[float, float]:
    """How far the tool frame moved (model units) and turned (deg) at the zero
    configuration, calibrated against nominal."""
    ta, tb = np.asarray(nominal.tool, dtype=float), np.asarray(calibrated.tool, dtype=float)
    shift = float(np.linalg.norm(tb[:3, 3] - ta[:3, 3]))
    return shift, math.degrees(float(se3.rotation_angle(ta[:3, :3].T @ tb[:3, :3])))
